"""Bags without ROS: export a simulated flight, replay it, compare with the direct pipeline."""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import pytest

from gatepose.containers import Detection
from gatepose.errors import InputError
from gatepose.ros import bags
from gatepose.ros import msgs as M

from gatepose.runtime.config import load_pipeline_config

from .conftest import TINY_ONNX


def _config(mapper="paper", refine="none"):
    return load_pipeline_config(**{"mapper.kind": mapper, "refine.mode": refine})

F32 = dict(rtol=1e-6, atol=1e-4)  # float32 round-trip of pixel / metre values


class HashDetector:
    """Deterministic fake detector: 0-2 quads drawn from a seed = CRC32 of the image bytes.

    Any change of the decoded pixels changes its output, so it checks that bag images
    decode exactly like the flight's JPEG files."""

    def detect(self, image_bgr):
        rng = np.random.default_rng(zlib.crc32(np.ascontiguousarray(image_bgr).tobytes()))
        out = []
        for _ in range(int(rng.integers(0, 3))):
            c = rng.uniform([220, 160], [300, 220])
            s = rng.uniform(40, 90)
            corners = c + np.array([[-s, -s], [s, -s], [s, s], [-s, s]]) + rng.normal(0, 3, (4, 2))
            out.append(Detection([*corners.min(0), *corners.max(0)], rng.uniform(0.3, 1),
                                 corners, rng.uniform(0.6, 1, 4)))
        return out


def _direct(flight_dir: Path, detector, mapper="paper", refine="none"):
    """The direct pipeline on the flight folder: FramePipeline over cv2.imread images."""
    import cv2

    from gatepose.dataset.tii import camera_for_flight, load_T_b_c, read_flight
    from gatepose.gate import GateModel
    from gatepose.mapping import make_mapper
    from gatepose.runtime.pipeline import FramePipeline

    flight = read_flight(flight_dir, read_labels=False)
    pipe = FramePipeline(detector, camera_for_flight(flight.name), GateModel(),
                         load_T_b_c(flight_name=flight.name), make_mapper(mapper), refine=refine)
    results = [pipe.process(cv2.imread(str(p)), flight.T_w_b[k]) for k, p in enumerate(flight.image_paths)]
    return flight, results, pipe.mapper.gates


def _compare(out: Path, flight, results, final_map):
    msgs = bags.read_bag_messages(out)
    by_topic: dict = {}
    for topic, t, m in msgs:
        by_topic.setdefault(topic, []).append((t, m))
    dets = by_topic[bags.TOPICS["detections"]]
    lists = by_topic[bags.TOPICS["gate_poses"]]
    overlays = by_topic[bags.TOPICS["image_markers"]]
    assert len(dets) == len(lists) == len(overlays) == len(results) == len(flight)
    for (_, im), res in zip(overlays, results):
        pts = np.array([[p.x, p.y] for p in im.points]).reshape(-1, 8, 2)
        assert im.type == 2 and len(pts) == len(res.detections)
        for quad, d in zip(pts, res.detections):  # LINE_LIST: tl-tr, tr-br, br-bl, bl-tl
            np.testing.assert_allclose(quad[0::2], d.corners_px, atol=1e-9)
            np.testing.assert_allclose(quad[1::2], np.roll(d.corners_px, -1, axis=0), atol=1e-9)
    n_checked = 0
    for k, ((t, dmsg), (_, lmsg), res) in enumerate(zip(dets, lists, results)):
        ns = int(flight.timestamps_us[k]) * 1000
        assert t == ns and M.stamp_ns(dmsg.header.stamp) == ns and dmsg.header.frame_id == "camera"
        assert lmsg.timestamp == flight.timestamps_us[k] and (lmsg.image_width, lmsg.image_height) == (640, 480)
        got_d, got_p = M.detections_from_msg(dmsg)
        items = M.gate_pose_list_from_msg(lmsg)
        assert len(got_d) == len(items) == len(res.detections)
        for gd, gp, it, d, p in zip(got_d, got_p, items, res.detections, res.poses):
            np.testing.assert_allclose(gd.box_xyxy, d.box_xyxy, rtol=0, atol=1e-9)
            np.testing.assert_allclose(gd.corners_px, d.corners_px, rtol=0, atol=1e-9)
            np.testing.assert_allclose(gd.corner_conf, d.corner_conf, rtol=0, atol=1e-9)
            assert gd.score == pytest.approx(d.score, abs=1e-12)
            np.testing.assert_allclose(it["corners_px"], d.corners_px.astype(np.float32), **F32)
            np.testing.assert_array_equal(it["corners_px_int"], np.rint(d.corners_px).astype(int))
            np.testing.assert_allclose(it["corner_conf"], d.corner_conf.astype(np.float32), **F32)
            assert gp.ok == p.ok == it["pose_valid"]
            if p.ok:
                np.testing.assert_allclose(gp.T_c_g, p.T_c_g, atol=1e-9)
                np.testing.assert_allclose(it["translation"], p.T_c_g[:3, 3].astype(np.float32), **F32)
                from gatepose.geometry import matrix_to_axis_angle

                np.testing.assert_allclose(it["rotation"], matrix_to_axis_angle(p.T_c_g[:3, :3]), atol=1e-6)
                assert it["reprojection_error_px"] == pytest.approx(p.reprojection_error_px, rel=1e-6)
            n_checked += 1
    # the map after the last image equals the direct pipeline's final map
    (_, last_pa), (_, last_gm), (_, last_mk) = (by_topic[bags.TOPICS[k]][-1] for k in ("map", "gate_map", "markers"))
    got = M.map_from_msgs(last_gm)
    assert len(got) == len(final_map) == len(last_pa.poses)
    for g, ref, pose in zip(got, final_map, last_pa.poses):
        np.testing.assert_allclose(g.T_w_g, ref.T_w_g, atol=1e-9)
        np.testing.assert_allclose(M.T_from_pose(pose), ref.T_w_g, atol=1e-9)
        assert g.hits == ref.hits
    assert len(last_mk.markers) == len(final_map) + 1 and last_mk.markers[0].action == 3
    assert len(by_topic[bags.TOPICS["map"]]) == len(flight)  # one map per image with a state
    return n_checked


@pytest.mark.parametrize("compressed,storage,mapper,refine", [(False, "mcap", "paper", "none"),
                                                              (True, "sqlite3", "track", "edge")])
def test_export_then_process_equals_direct_pipeline_fake_detector(gate_flight, tmp_path, compressed, storage,
                                                                  mapper, refine):
    bag = tmp_path / "flight_bag"
    config = bags.ExportConfig(storage=storage, compressed=compressed)
    res = bags.export_bag(gate_flight, bag, config, progress=False)
    assert (bag / "metadata.yaml").exists()
    assert res.n_images == 40 and res.topics[bags.TOPICS["drone_pose"]] == 40
    out = tmp_path / "out.mcap"
    pr = bags.process_bag(bag, HashDetector(), out, _config(mapper, refine), progress=False)
    assert out.is_file() and pr.n_images == 40 and pr.n_unsynced == 0
    flight, results, final_map = _direct(gate_flight, HashDetector(), mapper, refine)
    assert _compare(out, flight, results, final_map) == pr.n_detections > 10
    assert pr.n_poses_ok == sum(len(r.accepted) for r in results)


def test_export_then_process_equals_direct_pipeline_tiny_model(gate_flight, tmp_path):
    from gatepose.runtime.detector import GateDetector

    bag = tmp_path / "flight.mcap"
    bags.export_bag(gate_flight, bag, progress=False)
    out = tmp_path / "processed.mcap"
    pr = bags.process_bag(bag, TINY_ONNX, out, load_pipeline_config("thesis", **{"detector.conf": 0.1}),
                          progress=False)
    detector = GateDetector(TINY_ONNX, conf=0.1)
    flight, results, final_map = _direct(gate_flight, detector)
    n = _compare(out, flight, results, final_map)
    assert n == pr.n_detections and n > 0, "the tiny model found no gate: nothing was compared"
    assert pr.n_poses_ok > 0 and len(final_map) > 0


def test_exported_bag_content(gate_flight, tmp_path):
    from gatepose.dataset.tii import load_T_b_c, read_flight

    bag = tmp_path / "b.mcap"
    bags.export_bag(gate_flight, bag, bags.ExportConfig(compressed=True), progress=False)
    flight = read_flight(gate_flight, read_labels=False)
    msgs = bags.read_bag_messages(bag, [bags.TOPICS["compressed_image"], bags.TOPICS["drone_pose"],
                                        bags.TOPICS["imu"], bags.TOPICS["tf"], bags.TOPICS["tf_static"],
                                        bags.TOPICS["camera_info"], "/gates/gate2/pose"])
    imgs = [m for t, _, m in msgs if t == bags.TOPICS["compressed_image"]]
    assert bytes(imgs[3].data) == Path(flight.image_paths[3]).read_bytes() and imgs[3].format == "jpeg"
    poses = [m for t, _, m in msgs if t == bags.TOPICS["drone_pose"]]
    for k in (0, 17, 39):
        np.testing.assert_allclose(M.T_from_pose(poses[k].pose), flight.T_w_b[k], atol=1e-12)
        assert poses[k].header.frame_id == "world"
    imu = [m for t, _, m in msgs if t == bags.TOPICS["imu"]]
    row = flight.table.iloc[5]
    assert imu[5].linear_acceleration.x == row["accel_x"] and imu[5].angular_velocity.z == row["gyro_z"]
    tf = [m for t, _, m in msgs if t == bags.TOPICS["tf"]][7]
    (wb, bc) = tf.transforms
    assert (wb.header.frame_id, wb.child_frame_id, bc.header.frame_id, bc.child_frame_id) == (
        "world", "base_link", "base_link", "camera")
    np.testing.assert_allclose(M.T_from_pose(bc.transform), load_T_b_c(flight_name=flight.name), atol=1e-12)
    np.testing.assert_allclose(M.T_from_pose(wb.transform), flight.T_w_b[7], atol=1e-12)
    (static,) = [m for t, _, m in msgs if t == bags.TOPICS["tf_static"]]
    assert [tr.child_frame_id for tr in static.transforms] == ["camera", "gate1", "gate2", "gate3", "gate4"]
    g2 = [m for t, _, m in msgs if t == "/gates/gate2/pose"][0]
    np.testing.assert_allclose(M.T_from_pose(g2.pose), flight.T_w_g_rigid[0, 1], atol=1e-12)
    info = [m for t, _, m in msgs if t == bags.TOPICS["camera_info"]][0]
    from gatepose.dataset.tii import camera_for_flight

    cam = camera_for_flight(flight.name)
    np.testing.assert_allclose(np.asarray(info.k).reshape(3, 3), cam.K)
    np.testing.assert_allclose(info.d, cam.dist)


def test_dropout_rows_have_no_drone_pose(tmp_path):
    from tests.factories import make_flight_dir

    from .conftest import draw_flight_gates

    fd = make_flight_dir(tmp_path, n_frames=8, with_images=True, nan_rows=[3])
    draw_flight_gates(fd)
    bag = tmp_path / "d.mcap"
    res = bags.export_bag(fd, bag, progress=False)
    assert res.topics[bags.TOPICS["drone_pose"]] == 7 and res.topics[bags.TOPICS["image"]] == 8
    tf = [m for _, _, m in bags.read_bag_messages(bag, [bags.TOPICS["tf"]])]
    assert [len(m.transforms) for m in tf] == [2, 2, 2, 1, 2, 2, 2, 2]
    out = tmp_path / "o.mcap"
    pr = bags.process_bag(bag, HashDetector(), out, _config(), progress=False, options=bags.BagOptions(
        sync=__import__("gatepose.ros.logic", fromlist=["SyncConfig"]).SyncConfig(mode="nearest", tolerance_s=0.001)))
    assert pr.n_images == 8 and pr.n_unsynced == 1 and pr.n_map_updates == 7
    # reference: the direct pipeline leaving out the dropout row, as `gatepose map` does
    import cv2

    from gatepose.dataset.tii import camera_for_flight, load_T_b_c, read_flight
    from gatepose.gate import GateModel
    from gatepose.mapping.paper import PaperMapper
    from gatepose.runtime.pipeline import FramePipeline

    flight = read_flight(fd, read_labels=False)
    pipe = FramePipeline(HashDetector(), camera_for_flight(flight.name), GateModel(),
                         load_T_b_c(flight_name=flight.name), PaperMapper())
    for k, p in enumerate(flight.image_paths):
        if flight.valid[k]:
            pipe.process(cv2.imread(str(p)), flight.T_w_b[k])
    assert [g.hits for g in pr.final_map] == [g.hits for g in pipe.mapper.gates] and len(pr.final_map) > 0
    for g, h in zip(pr.final_map, pipe.mapper.gates):
        np.testing.assert_allclose(g.T_w_g, h.T_w_g, atol=1e-9)


def test_missing_topic_lists_the_bags_topics(gate_flight, tmp_path):
    bag = tmp_path / "b.mcap"
    bags.export_bag(gate_flight, bag, progress=False)
    out = tmp_path / "o.mcap"
    with pytest.raises(InputError) as e:
        bags.process_bag(bag, HashDetector(), out, options=bags.BagOptions(image_topic="/cam0/image"), progress=False)
    msg = str(e.value)
    assert "no topic '/cam0/image'" in msg
    for t in ("/camera/image_raw (sensor_msgs/msg/Image, 40 msgs)", "/drone/pose", "/tf_static", "/imu"):
        assert t in msg
    with pytest.raises(InputError, match="no topic '/vicon/drone'.*the bag has: .*/gates/gate1/pose"):
        bags.process_bag(bag, HashDetector(), out, options=bags.BagOptions(pose_topic="/vicon/drone"), progress=False)
    with pytest.raises(InputError, match="not an image"):
        bags.process_bag(bag, HashDetector(), out, options=bags.BagOptions(image_topic="/imu"), progress=False)
    assert not out.exists() and list(tmp_path.glob(".o.mcap*")) == []


def test_interrupted_processing_leaves_no_output(gate_flight, tmp_path):
    bag = tmp_path / "b.mcap"
    bags.export_bag(gate_flight, bag, progress=False)

    class Interrupting(HashDetector):
        n = 0

        def detect(self, image_bgr):
            Interrupting.n += 1
            if Interrupting.n == 5:
                raise KeyboardInterrupt
            return super().detect(image_bgr)

    out = tmp_path / "o.mcap"
    with pytest.raises(KeyboardInterrupt):
        bags.process_bag(bag, Interrupting(), out, progress=False)
    assert list(tmp_path.iterdir()) == [bag]
    # an existing output survives a failed run untouched
    out.write_bytes(b"old")
    Interrupting.n = 0
    with pytest.raises(KeyboardInterrupt):
        bags.process_bag(bag, Interrupting(), out, options=bags.BagOptions(overwrite=True), progress=False)
    assert out.read_bytes() == b"old"
    with pytest.raises(InputError, match="exists already"):
        bags.process_bag(bag, HashDetector(), out, progress=False)


def test_500hz_state_stream_is_interpolated_to_the_images(tmp_path):
    """States from the 500 Hz CSV (as a recorder sees MoCap): every image finds its state by
    interpolation and the map matches the camera-row pipeline to within 1 mm."""
    from tests.factories import make_flight_dir

    from .conftest import draw_flight_gates

    fd = make_flight_dir(tmp_path, n_frames=40, with_images=True, write_500hz=True, laps=0.1)
    draw_flight_gates(fd)
    bag = tmp_path / "hz.mcap"
    res = bags.export_bag(fd, bag, bags.ExportConfig(state_rate="500hz"), progress=False)
    assert res.topics[bags.TOPICS["drone_pose"]] > 4 * res.topics[bags.TOPICS["image"]] == 160
    stamps = [t for _, t, _ in bags.read_bag_messages(bag)]
    assert stamps == sorted(stamps)
    out = tmp_path / "o.mcap"
    pr = bags.process_bag(bag, HashDetector(), out, _config(), progress=False)
    assert pr.n_map_updates == 40 and pr.n_unsynced == 0
    _, results, final_map = _direct(fd, HashDetector())
    assert pr.n_detections == sum(len(r.detections) for r in results) > 10
    assert len(pr.final_map) == len(final_map) > 0
    for g, h in zip(pr.final_map, final_map):
        assert g.hits == h.hits
        np.testing.assert_allclose(g.T_w_g[:3, 3], h.T_w_g[:3, 3], atol=1e-3)
        np.testing.assert_allclose(g.T_w_g[:3, :3], h.T_w_g[:3, :3], atol=1e-3)
    from gatepose.errors import ConfigError

    with pytest.raises(ConfigError, match="state_rate"):
        bags.export_bag(fd, tmp_path / "x.mcap", bags.ExportConfig(state_rate="1khz"), progress=False)


def test_copy_inputs_makes_a_complete_scene(gate_flight, tmp_path):
    bag = tmp_path / "b"
    bags.export_bag(gate_flight, bag, bags.ExportConfig(compressed=True), progress=False)
    out = tmp_path / "o.mcap"
    bags.process_bag(bag, HashDetector(), out, options=bags.BagOptions(copy_inputs=True, max_frames=5), progress=False)
    with bags.open_bag(out) as (reader, _):
        topics = bags.bag_topics(reader)
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    src = dict(bags.read_bag_messages(bag, [bags.TOPICS["tf_static"]])[0][2].__dict__)
    assert topics[bags.TOPICS["compressed_image"]] == ("sensor_msgs/msg/CompressedImage", 40)
    assert topics[bags.TOPICS["detections"]][1] == 5  # max_images: 5 processed, all copied
    for t in ("drone_pose", "tf", "tf_static", "camera_info"):
        assert bags.TOPICS[t] in topics
    assert qos[bags.TOPICS["tf_static"]][0].durability.name == "TRANSIENT_LOCAL"
    (got,) = [m for _, _, m in bags.read_bag_messages(out, [bags.TOPICS["tf_static"]])]
    assert [t.child_frame_id for t in got.transforms] == [t.child_frame_id for t in src["transforms"]]


def test_pose_from_tf_equals_pose_topic_and_wrong_pose_type_fails_early(gate_flight, tmp_path):
    bag = tmp_path / "b.mcap"
    bags.export_bag(gate_flight, bag, progress=False)
    a = bags.process_bag(bag, HashDetector(), tmp_path / "a.mcap", progress=False)
    b = bags.process_bag(bag, HashDetector(), tmp_path / "b_tf.mcap", options=bags.BagOptions(pose_topic="/tf"),
                         progress=False)
    assert b.pose_topic == "/tf" and b.n_map_updates == a.n_map_updates == 40
    assert [g.hits for g in a.final_map] == [g.hits for g in b.final_map]
    for g, h in zip(a.final_map, b.final_map):
        np.testing.assert_allclose(g.T_w_g, h.T_w_g, atol=1e-12)
    with pytest.raises(InputError, match="carries no geometry_msgs/Pose"):
        bags.process_bag(bag, HashDetector(), tmp_path / "c.mcap", options=bags.BagOptions(pose_topic="/imu"),
                         progress=False)
    assert not (tmp_path / "c.mcap").exists()


def test_a_corrupt_image_in_the_bag_is_skipped_and_counted(gate_flight, tmp_path, caplog):
    """A truncated and a garbage JPEG in a compressed bag: the replay goes on, skips and
    counts them (one warning each); the other 38 frames are processed."""
    import shutil

    flight = tmp_path / gate_flight.name
    shutil.copytree(gate_flight, flight)
    jpgs = sorted((flight / f"camera_{flight.name}").glob("*.jpg"))
    data = jpgs[3].read_bytes()
    jpgs[3].write_bytes(data[: len(data) // 3])
    jpgs[7].write_bytes(b"garbage")
    bag = tmp_path / "b.mcap"
    bags.export_bag(flight, bag, bags.ExportConfig(compressed=True), progress=False)
    with caplog.at_level("WARNING", logger="gatepose.ros.bags"):
        pr = bags.process_bag(bag, HashDetector(), tmp_path / "o.mcap", progress=False)
    assert pr.n_bad_images == 2 and pr.n_images == 38
    assert pr.to_dict()["n_bad_images"] == 2 and "2 undecodable images skipped" in pr.summary()
    warned = [r.getMessage() for r in caplog.records if "frame skipped" in r.getMessage()]
    assert len(warned) == 2 and "truncated JPEG" in warned[0] and "cannot decode" in warned[1]


def test_image_from_msg_errors_are_input_errors():
    class Raw:
        data, height, width, step, encoding = b"\x00" * 10, 4, 4, 12, "bgr8"

    class Compressed:
        data, format = b"\xff\xd8\xff\xe0 cut", "jpeg"

    with pytest.raises(InputError, match="too short for 4x4 bgr8"):
        M.image_from_msg(Raw())
    with pytest.raises(InputError, match="format 'jpeg'.*truncated JPEG"):
        M.image_from_msg(Compressed())
