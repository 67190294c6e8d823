"""Bags as the TII dataset has them: the real drone_racing_msgs (bundled, unchanged), the
standard bag TII's create_std_bag.py writes (ROS 1-style ``geometry_msgs/PoseStamped``),
and one-line refusals for messages that cannot be decoded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gatepose.cli.main import main
from gatepose.errors import InputError
from gatepose.ros import bags
from gatepose.ros import msgs as M

from .test_bags import HashDetector

SPEC_MSGS = Path(__file__).resolve().parents[2].parent / "shared" / "spec" / "drone-racing-msgs" / "drone_racing_msgs" / "msg"
# the reconstruction gatepose bundled before the real package was public: a bag recorded
# with it does not decode with the real definitions
OLD_DRONE_STATE = "std_msgs/Header header\ngeometry_msgs/Pose pose\ngeometry_msgs/Twist twist\n"


def _store(extra: dict | None = None):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    if extra:
        store.register(extra)
    return store


def _spec_types() -> dict:
    """The real definitions parsed straight from the spec folder (not through gatepose)."""
    from rosbags.typesys import get_types_from_msg

    if not SPEC_MSGS.is_dir():
        pytest.skip(f"{SPEC_MSGS} absent (../shared not beside the repository)")
    types = {}
    for f in sorted(SPEC_MSGS.glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(), f"drone_racing_msgs/msg/{f.stem}"))
    return types


def _write_bag(path: Path, conns: dict, messages: list) -> Path:
    """A sqlite3 bag without embedded definitions (as Humble's recorder and rosbag2_py write
    them): ``conns`` topic -> type string as given, ``messages`` (topic, ns, CDR bytes)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    w = Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3)
    w.open()
    c = {t: w.add_connection(t, typ, msgdef="", rihs01="x") for t, typ in conns.items()}
    for topic, ns, raw in sorted(messages, key=lambda m: m[1]):
        w.write(c[topic], ns, raw)
    w.close()
    return path


def test_bundled_definitions_are_the_real_package_unchanged():
    if not SPEC_MSGS.is_dir():
        pytest.skip(f"{SPEC_MSGS} absent")
    spec = {f.name: f.read_bytes() for f in SPEC_MSGS.glob("*.msg")}
    ours = {f.name: f.read_bytes() for f in (M.MSG_DIR / "drone_racing_msgs").glob("*.msg")}
    assert ours == spec and len(ours) == 15


def test_real_drone_racing_msgs_bag_decodes_and_bag_process_refuses_it_in_one_line(tmp_path, capsys):
    store = _store(_spec_types())
    f = M.RosbagsFactory(store)
    T = np.eye(4)
    T[:3, 3] = [1.0, -2.0, 0.7]
    msgs = []
    for k in range(3):
        ts_us = 1_691_756_159_816_137 + 2000 * k
        state = f.new("drone_racing_msgs/msg/DroneState", timestamp=ts_us, pose=M.pose_msg(f, T))
        imu = f.new("drone_racing_msgs/msg/SensorImu", timestamp=ts_us, accel_z=9.5, gyro_x=0.25)
        gates = f.new("drone_racing_msgs/msg/GatePoses", timestamp=ts_us, size=1.524, poses=[M.pose_msg(f, T)] * 4)
        msgs += [("/perception/drone_state", ts_us * 1000, store.serialize_cdr(state, state.__msgtype__)),
                 ("/sensors/imu", ts_us * 1000, store.serialize_cdr(imu, imu.__msgtype__)),
                 ("/perception/gate_poses", ts_us * 1000, store.serialize_cdr(gates, gates.__msgtype__))]
    bag = _write_bag(tmp_path / "ros2bag_flight-01a-ellipse",
                     {"/perception/drone_state": "drone_racing_msgs/msg/DroneState",
                      "/sensors/imu": "drone_racing_msgs/msg/SensorImu",
                      "/perception/gate_poses": "drone_racing_msgs/GatePoses"}, msgs)
    got = bags.read_bag_messages(bag)  # bundled definitions only, no --msg-dir
    states = [m for t, _, m in got if t == "/perception/drone_state"]
    stamp, T_w_b = M.state_from_msg(states[1])
    assert stamp == (1_691_756_159_816_137 + 2000) * 1000
    np.testing.assert_allclose(T_w_b, T, atol=1e-12)
    imu = [m for t, _, m in got if t == "/sensors/imu"][0]
    assert imu.accel_z == pytest.approx(9.5) and imu.gyro_x == pytest.approx(0.25)
    ts_us, size, T_g = M.gate_poses_from_msg([m for t, _, m in got if t == "/perception/gate_poses"][0])
    assert size == pytest.approx(1.524) and T_g.shape == (4, 4, 4)
    # it holds no images: bag process says so in one line, exit 2, nothing written
    out = tmp_path / "o.mcap"
    assert main(["bag", "process", str(bag), "--model", "m.onnx", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no image topic" in err and "drone_racing_msgs/msg/DroneState" in err
    assert not out.exists()


def _std_bag(flight_dir: Path, path: Path, pose_type: str = "geometry_msgs/PoseStamped") -> Path:
    """What TII's create_std_bag.py writes: sensor_msgs/Imu, bgr8 sensor_msgs/Image stamped
    from the file name's timestamp, and a pose topic with a ROS 1-style type string."""
    import cv2

    from gatepose.dataset.tii import read_flight

    fl = read_flight(flight_dir, read_labels=False)
    store = _store()
    f = M.RosbagsFactory(store)
    msgs = []
    for k, p in enumerate(fl.image_paths):
        ns = int(fl.timestamps_us[k]) * 1000  # create_std_bag: the name's timestamp, the row's
        msgs.append(("/camera/image", ns, store.serialize_cdr(M.image_msg(f, cv2.imread(str(p)), ns, ""),
                                                              "sensor_msgs/msg/Image")))
        msgs.append(("/sensors/imu", ns, store.serialize_cdr(M.imu_msg(f, ns, "", np.zeros(3), np.zeros(3)),
                                                             "sensor_msgs/msg/Imu")))
        if fl.valid[k]:
            msgs.append(("/perception/drone_state", ns, store.serialize_cdr(
                M.pose_stamped_msg(f, ns, "", fl.T_w_b[k]), "geometry_msgs/msg/PoseStamped")))
    return _write_bag(path, {"/sensors/imu": "sensor_msgs/msg/Imu", "/camera/image": "sensor_msgs/msg/Image",
                             "/perception/drone_state": pose_type}, msgs)


def test_create_std_bag_style_bag_is_processed_like_our_export(gate_flight, tmp_path):
    std = _std_bag(gate_flight, tmp_path / "imu_cam_bag")
    with bags.open_bag(std) as (reader, _):
        assert bags.bag_topics(reader)["/perception/drone_state"][0] == "geometry_msgs/msg/PoseStamped"
    from gatepose.dataset.tii import camera_for_flight

    opt = bags.BagOptions(camera=camera_for_flight("flight-01a-ellipse"), extrinsics_key="ellipse", copy_inputs=True)
    a = bags.process_bag(std, HashDetector(), tmp_path / "a.mcap", options=opt, progress=False)
    ours = tmp_path / "ours.mcap"
    bags.export_bag(gate_flight, ours, progress=False)
    b = bags.process_bag(ours, HashDetector(), tmp_path / "b.mcap", progress=False)
    assert a.image_topic == "/camera/image" and a.pose_topic == "/perception/drone_state"
    assert a.n_images == b.n_images == 40 and a.n_map_updates == b.n_map_updates > 0
    assert [g.hits for g in a.final_map] == [g.hits for g in b.final_map]
    for g, h in zip(a.final_map, b.final_map):
        np.testing.assert_allclose(g.T_w_g, h.T_w_g, atol=1e-9)
    # the copied pose topic carries its standard name in the output (Foxglove needs pkg/msg/Name)
    with bags.open_bag(tmp_path / "a.mcap") as (reader, _):
        assert {c.topic: c.msgtype for c in reader.connections}["/perception/drone_state"] == \
            "geometry_msgs/msg/PoseStamped"


def test_undecodable_and_unknown_messages_are_one_line_exit_2(gate_flight, tmp_path, capsys):
    from rosbags.typesys import get_types_from_msg

    old = _store(get_types_from_msg(OLD_DRONE_STATE, "drone_racing_msgs/msg/DroneState"))
    f = M.RosbagsFactory(old)
    msg = f.new("drone_racing_msgs/msg/DroneState", header=M.header_msg(f, 5_000, "world"), pose=M.pose_msg(f, np.eye(4)))
    raw = old.serialize_cdr(msg, "drone_racing_msgs/msg/DroneState")
    bag = _write_bag(tmp_path / "old", {"/drone_state": "drone_racing_msgs/msg/DroneState",
                                        "/custom": "foo_msgs/Bar"}, [("/drone_state", 5_000, raw), ("/custom", 6_000, b"\0")])
    with pytest.raises(InputError, match=r"topic /drone_state: cannot decode drone_racing_msgs/msg/DroneState .*--msg-dir"):
        bags.read_bag_messages(bag, ["/drone_state"])
    with pytest.raises(InputError, match=r"topic /custom: unknown message type foo_msgs/msg/Bar .*--msg-dir"):
        bags.read_bag_messages(bag, ["/custom"])
    # with the definitions it was recorded with (--msg-dir) it decodes
    pkg = tmp_path / "mine" / "drone_racing_msgs" / "msg"
    pkg.mkdir(parents=True)
    (pkg / "DroneState.msg").write_text(OLD_DRONE_STATE)
    ((_, _, got),) = bags.read_bag_messages(bag, ["/drone_state"], msg_dirs=[pkg.parent])
    assert M.state_from_msg(got)[0] == 5_000
    # bag process on an image bag whose pose topic does not decode: one line, exit 2
    std = _std_bag(gate_flight, tmp_path / "std")
    from rosbags.rosbag2 import Reader

    mixed = tmp_path / "mixed"
    with Reader(std) as r:
        conns = {c.topic: c for c in r.connections if c.topic == "/camera/image"}
        images = [(c.topic, t, bytes(raw)) for c, t, raw in r.messages(connections=list(conns.values()))][:3]
    _write_bag(mixed, {"/camera/image": "sensor_msgs/msg/Image", "/drone_state": "drone_racing_msgs/msg/DroneState"},
               images + [("/drone_state", images[0][1], raw)])
    for extra, needle in (([], "cannot decode drone_racing_msgs/msg/DroneState"),
                          (["--pose-topic", "/drone_state", "--msg-dir", str(tmp_path / "nope")], "message folder not found")):
        rc = main(["bag", "process", str(mixed), "--model", "m.onnx", "--out", str(tmp_path / "o.mcap"),
                   "--extrinsics-key", "ellipse", "--camera", "tii-ellipse-lemniscate", *extra])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and needle in err and "Traceback" not in err, err
    assert not (tmp_path / "o.mcap").exists()


def test_exported_bag_directory_file_has_its_final_name(gate_flight, tmp_path):
    for storage, ext in (("sqlite3", ".db3"), ("mcap", ".mcap")):
        out = tmp_path / f"bag_{storage}"
        bags.export_bag(gate_flight, out, bags.ExportConfig(storage=storage), progress=False)
        files = sorted(p.name for p in out.iterdir())
        assert files == sorted(["metadata.yaml", f"bag_{storage}{ext}"]), files
        assert f"bag_{storage}{ext}" in (out / "metadata.yaml").read_text()
        assert not list(tmp_path.glob(".*tmp*"))
        assert len(bags.read_bag_messages(out, [bags.TOPICS["drone_pose"]])) == 40
