"""Foxglove's Python MCAP reader (``mcap-ros2-support``) decodes every message of every
topic of ``gatepose bag export`` and ``gatepose bag process`` outputs, from the schemas
the files embed (no ROS, no gatepose definitions)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from gatepose.cli.main import main
from gatepose.ros import bags

pytest.importorskip("mcap_ros2", reason="the test extra's mcap-ros2-support is not installed")


def _decode_all(path: Path) -> tuple[Counter, dict]:
    """(messages per topic, schema name per topic) decoded by mcap-ros2-support."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts: Counter = Counter()
    schemas, first = {}, {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            schemas[channel.topic] = schema.name
            first.setdefault(channel.topic, msg)
    return counts, {"schemas": schemas, "first": first}


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    from tests.factories import make_flight_dir

    return make_flight_dir(tmp_path_factory.mktemp("fox"), n_frames=8, with_images=True)


@pytest.mark.parametrize("compressed", [False, True])
def test_bag_export_decodes_in_foxglove(flight, tmp_path, compressed, capsys):
    out = tmp_path / "export.mcap"
    assert main(["bag", "export", str(flight), "--out", str(out), *(["--compressed"] if compressed else [])]) == 0
    capsys.readouterr()
    with bags.open_bag(out) as (reader, _):
        ours = {t: n for t, (_, n) in bags.bag_topics(reader).items()}
    counts, info = _decode_all(out)
    assert dict(counts) == ours and len(ours) >= 9  # image, camera_info, imu, drone + 4 gate poses, tf, tf_static
    assert info["schemas"][bags.TOPICS["drone_pose"]] == "geometry_msgs/msg/PoseStamped"
    img = info["first"][bags.TOPICS["compressed_image" if compressed else "image"]]
    assert (img.format == "jpeg") if compressed else (img.width, img.height, img.encoding) == (640, 480, "bgr8")


def test_bag_directory_export_and_process_decode_in_foxglove(flight, tmp_path):
    from tests.ros.test_bags import HashDetector

    bag_dir = tmp_path / "exported"
    bags.export_bag(flight, bag_dir, progress=False)
    (inner,) = bag_dir.glob("*.mcap")
    assert inner.name == "exported.mcap"
    counts, _ = _decode_all(inner)
    assert counts[bags.TOPICS["image"]] == 8
    out = tmp_path / "processed.mcap"
    res = bags.process_bag(bag_dir, HashDetector(), out, options=bags.BagOptions(copy_inputs=True), progress=False)
    counts, info = _decode_all(out)
    assert dict(counts) == res.topics and counts[bags.TOPICS["detections"]] == 8
    assert info["schemas"][bags.TOPICS["gate_poses"]] == "gatepose_msgs/msg/GatePoseList"
    gp = info["first"][bags.TOPICS["gate_map"]]
    assert len(gp.poses) == len(gp.hits)
    q = gp.poses[0].orientation if gp.poses else None
    assert q is None or np.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0)
