"""The committed Foxglove layout is the one gatepose.ros.foxglove builds from the topic table."""

from __future__ import annotations

import json
from pathlib import Path

from gatepose.ros.foxglove import bag_process_layout, layout_json
from gatepose.ros.topics import TOPICS

FILE = Path(__file__).resolve().parents[2] / "configs" / "foxglove" / "gatepose-bag-process.json"


def _leaves(node):
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def test_committed_layout_is_the_generated_one():
    assert FILE.read_text() == layout_json()  # regenerate: python -m gatepose.ros.foxglove FILE


def test_every_panel_is_placed_and_every_topic_is_one_bag_process_writes_or_copies():
    lay = bag_process_layout()
    assert sorted(_leaves(lay["layout"])) == sorted(lay["configById"])
    text = json.dumps(lay["configById"])
    named = {t for t in TOPICS.values() if f'"{t}"' in text}
    assert {TOPICS[k] for k in ("markers", "map", "image_markers", "gate_poses", "gate_map", "image")} <= named
    image = lay["configById"]["Image!gatepose-camera"]["imageMode"]
    assert image["annotations"] == {TOPICS["image_markers"]: {"visible": True}}
    assert bag_process_layout(compressed=True)["configById"]["Image!gatepose-camera"]["imageMode"][
        "imageTopic"] == TOPICS["compressed_image"]
