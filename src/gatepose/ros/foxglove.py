"""A Foxglove Studio layout for the output of ``gatepose bag process`` (topics from
:mod:`gatepose.ros.topics`): a 3D panel in the world frame (the map's gate squares, the
map poses, the drone pose, ``/tf``), the camera image with the detections' corner quads
as annotations, and the gate-pose list and the gate map as raw messages.

The committed file ``configs/foxglove/gatepose-bag-process.json`` is this layout; write it
again with ``python -m gatepose.ros.foxglove configs/foxglove/gatepose-bag-process.json``.
In Foxglove: open the ``.mcap``, then Layouts -> Import from file.
"""

from __future__ import annotations

import json
import sys

from gatepose.ros.topics import FRAMES, TOPICS

__all__ = ["bag_process_layout", "layout_json"]


def bag_process_layout(compressed: bool = False) -> dict:
    """The layout (Foxglove's JSON structure) as a dict; ``compressed``: the image panel
    shows ``/camera/image_raw/compressed`` instead of the raw image."""
    image = TOPICS["compressed_image" if compressed else "image"]
    three_d = {
        "followMode": "follow-none", "followTf": FRAMES["world"],
        "cameraState": {"distance": 22, "perspective": True, "phi": 50, "thetaOffset": 30,
                        "target": [0, 0, 0], "targetOffset": [0, 0, 0], "targetOrientation": [0, 0, 0, 1],
                        "fovy": 45, "near": 0.1, "far": 500},
        "scene": {}, "transforms": {}, "layers": {"grid": {"layerId": "foxglove.Grid", "visible": True,
                                                             "frameId": FRAMES["world"], "size": 30}},
        "topics": {TOPICS["markers"]: {"visible": True}, TOPICS["map"]: {"visible": True},
                   TOPICS["drone_pose"]: {"visible": True}, TOPICS["tf"]: {"visible": True}},
    }
    panels = {
        "3D!gatepose-map": three_d,
        "Image!gatepose-camera": {"imageMode": {"imageTopic": image, "calibrationTopic": TOPICS["camera_info"],
                                                "annotations": {TOPICS["image_markers"]: {"visible": True}}}},
        "RawMessages!gatepose-poses": {"topicPath": TOPICS["gate_poses"], "diffEnabled": False,
                                       "diffMethod": "custom", "diffTopicPath": "", "showFullMessageForDiff": False},
        "RawMessages!gatepose-gatemap": {"topicPath": TOPICS["gate_map"], "diffEnabled": False,
                                         "diffMethod": "custom", "diffTopicPath": "",
                                         "showFullMessageForDiff": False},
    }
    return {
        "configById": panels, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1},
        "layout": {"direction": "row", "splitPercentage": 66,
                   "first": {"direction": "column", "splitPercentage": 55,
                             "first": "3D!gatepose-map", "second": "Image!gatepose-camera"},
                   "second": {"direction": "column", "splitPercentage": 50,
                              "first": "RawMessages!gatepose-poses", "second": "RawMessages!gatepose-gatemap"}},
    }


def layout_json(compressed: bool = False) -> str:
    """:func:`bag_process_layout` as the text of a layout file."""
    return json.dumps(bag_process_layout(compressed), indent=2) + "\n"


if __name__ == "__main__":  # python -m gatepose.ros.foxglove OUT.json
    from gatepose.atomic import atomic_write_text

    atomic_write_text(sys.argv[1], layout_json())
