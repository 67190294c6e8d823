"""The rclpy layer: what runs without ROS here, and live node tests where ROS 2 is installed."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import numpy as np
import pytest

from gatepose.ros import msgs as M
from gatepose.ros import nodes

HAVE_RCLPY = importlib.util.find_spec("rclpy") is not None
NO_ROS = "rclpy not importable: ROS 2 (Humble/Jazzy) is not installed or not sourced here"


def test_importing_nodes_does_not_import_rclpy():
    code = "import sys, gatepose.ros.nodes, gatepose.ros.bags, gatepose.ros.logic; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_msgs_package_is_parsable_and_complete(tmp_path):
    root = nodes.write_msgs_package(tmp_path)
    names = sorted(p.name for p in (root / "msg").glob("*.msg"))
    assert names == ["GateMap.msg", "GatePose.msg", "GatePoseList.msg"]
    cmake = (root / "CMakeLists.txt").read_text()
    assert all(f'"msg/{n}"' in cmake for n in names) and "rosidl_generate_interfaces" in cmake
    assert "<name>gatepose_msgs</name>" in (root / "package.xml").read_text()
    # the written package registers with rosbags exactly as the bundled definitions
    types = M.types_from_msg_dir(root)
    assert types == M.types_from_msg_dir(M.MSG_DIR / "gatepose_msgs", package="gatepose_msgs")
    fields = dict(types["gatepose_msgs/msg/GatePose"][1])
    assert set(fields) >= {"top_left", "top_right", "bottom_right", "bottom_left", "rotation",
                           "translation", "center_x", "center_y", "width", "height", "label"}


def test_main_without_ros(tmp_path, capsys):
    assert nodes.main(["msgs-package", str(tmp_path)]) == 0
    assert (tmp_path / "gatepose_msgs" / "package.xml").exists()
    if not HAVE_RCLPY:
        assert nodes.main(["detector", "--ros-args", "-p", "model:=x.onnx"]) == 4
        assert "rclpy" in capsys.readouterr().err
    assert nodes.main([]) == 2


def test_rclpy_factory_sequences():
    f = nodes.RclpyFactory()
    a = f.seq(b"\x01\x02\xff", "uint8")
    assert a.typecode == "B" and list(a) == [1, 2, 255]
    h = f.seq([3, 4], "uint32")
    assert h.typecode == "I" and list(h) == [3, 4]
    d = f.seq(np.array([0.5, -1.0]), "float64")
    assert d.typecode == "d" and list(d) == [0.5, -1.0]
    assert not f.available("no_such_pkg/msg/Nothing")


@pytest.mark.ros
@pytest.mark.skipif(not HAVE_RCLPY, reason=NO_ROS)
def test_live_mapper_node_publishes_map():  # pragma: no cover - needs ROS 2
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from gatepose.containers import Detection, GatePose
    from gatepose.geometry import se3

    rclpy.init()
    try:
        node = rclpy.create_node("gatepose_mapper_test")
        mapper = nodes.MapperNode(node)
        f = mapper.f
        got = []
        probe = rclpy.create_node("probe")
        probe.create_subscription(f.cls(M.TYPES["pose_array"]), "/gatepose/map", got.append, nodes.map_qos())
        pub_s = probe.create_publisher(f.cls(M.TYPES["pose_stamped"]), "/drone/pose", nodes.sensor_qos())
        pub_d = probe.create_publisher(f.cls(M.TYPES["detections"]), "/gatepose/detections", nodes.sensor_qos())
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        ex.add_node(probe)
        T_c_g = se3(np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]]), [0, 0, 5.0])
        det = Detection([0, 0, 10, 10], 0.9, np.zeros((4, 2)), np.ones(4))
        for _ in range(50):
            pub_s.publish(M.pose_stamped_msg(f, 1_000, "world", np.eye(4)))
            pub_d.publish(M.detection_array_msg(f, 1_000, "camera", [det], [GatePose(T_c_g)]))
            ex.spin_once(timeout_sec=0.05)
            if got:
                break
        assert got and len(got[-1].poses) == 1
    finally:
        rclpy.shutdown()


# --------------------------------------------------------------------------- wiring, no ROS
class _Param:
    def __init__(self, value):
        self.value = value


class _Logger:
    def __init__(self):
        self.lines = []

    def info(self, msg, **kw):
        self.lines.append(("info", msg))

    def warning(self, msg, **kw):
        self.lines.append(("warning", msg))

    def error(self, msg, **kw):
        self.lines.append(("error", msg))


class FakeNode:
    """The slice of rclpy.node.Node the gatepose nodes use; records pubs and subs."""

    def __init__(self, overrides):
        self.overrides, self.params, self.pubs, self.subs = dict(overrides), {}, {}, {}
        self.logger = _Logger()

    def declare_parameter(self, name, value):
        self.params[name] = self.overrides.get(name, value)

    def get_parameter(self, name):
        return _Param(self.params[name])

    def create_publisher(self, cls, topic, qos):
        sent = []
        self.pubs[topic] = (cls, qos, sent)
        return type("Pub", (), {"publish": lambda self_, m: sent.append(m)})()

    def create_subscription(self, cls, topic, cb, qos):
        self.subs[topic] = (cls, cb, qos)

    def get_logger(self):
        return self.logger


@pytest.fixture
def fake_ros(monkeypatch):
    """Message modules backed by rosbags classes, and a minimal rclpy.qos, in sys.modules."""
    import types

    if HAVE_RCLPY:
        pytest.skip("real rclpy present: the live tests cover the nodes")
    store = M.build_typestore()
    f = M.RosbagsFactory(store)
    pkgs: dict = {}
    for typename in store.types:
        pkg, _, name = typename.split("/")
        if pkg == "gatepose_msgs" and name == "GateMap":
            continue  # as if only partly built: the node must skip that publisher
        mod = pkgs.setdefault(pkg, types.ModuleType(f"{pkg}.msg"))
        setattr(mod, name, type(name, (), {"__new__": staticmethod(
            lambda cls, _t=typename, **kw: f.new(_t, **kw)), "typename": typename}))
    for pkg, mod in pkgs.items():
        monkeypatch.setitem(sys.modules, f"{pkg}.msg", mod)
        monkeypatch.setitem(sys.modules, pkg, types.ModuleType(pkg))
    qos = types.ModuleType("rclpy.qos")
    enum = lambda *names: types.SimpleNamespace(**{n: n for n in names})  # noqa: E731
    qos.HistoryPolicy = enum("KEEP_LAST")
    qos.ReliabilityPolicy = enum("BEST_EFFORT", "RELIABLE")
    qos.DurabilityPolicy = enum("VOLATILE", "TRANSIENT_LOCAL")
    qos.QoSProfile = lambda **kw: dict(kw)
    monkeypatch.setitem(sys.modules, "rclpy", types.ModuleType("rclpy"))
    monkeypatch.setitem(sys.modules, "rclpy.qos", qos)
    return f


def test_nodes_wiring_with_fake_ros(fake_ros, monkeypatch):
    """Detector node -> mapper node through their callbacks equals the logic classes."""
    from gatepose import geometry as geo
    from gatepose.camera import Camera
    from gatepose.containers import Detection
    from gatepose.dataset.tii import load_T_b_c
    from gatepose.gate import GateModel
    from gatepose.mapping.paper import PaperMapper
    from gatepose.ros.logic import DetectorLogic

    cam = Camera.preset("tii-ellipse-lemniscate")
    R_c_g0 = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    T_c_g = geo.se3(R_c_g0, [0.2, -0.1, 6.0])

    class Proj:
        def detect(self, image):
            px, ok = cam.project(geo.transform_points(T_c_g, GateModel().inner_corners()))
            return [Detection([*px.min(0), *px.max(0)], 0.7, px, np.full(4, 0.9))]

    monkeypatch.setattr(DetectorLogic, "from_model",
                        classmethod(lambda cls, model, camera, **kw: cls(Proj(), camera, **{
                            k: v for k, v in kw.items() if k in ("gate_model", "refine", "kpt_conf")})))
    dnode = FakeNode({"model": "any.onnx", "refine": "none"})  # the thesis pipeline, as the reference
    det = nodes.DetectorNode(dnode)
    assert dnode.subs["/camera/image_raw"][2]["depth"] == 1
    assert dnode.subs["/camera/image_raw"][2]["reliability"] == "BEST_EFFORT"
    assert "/camera/image_raw/compressed" in dnode.subs and "/gatepose/gate_poses" in dnode.pubs
    f = fake_ros
    img = M.image_msg(f, np.zeros((480, 640, 3), np.uint8), 2_000_000_000, "camera")
    det.on_image(img)
    (dmsg,) = dnode.pubs["/gatepose/detections"][2]
    (lmsg,) = dnode.pubs["/gatepose/gate_poses"][2]
    (imsg,) = dnode.pubs["/gatepose/image_markers"][2]
    assert len(imsg.points) == 8 and imsg.header.frame_id == "camera"
    dets, poses = M.detections_from_msg(dmsg)
    assert poses[0].ok and geo.gate_pose_distance(poses[0].T_c_g, T_c_g)[0] < 1e-6
    assert lmsg.timestamp == 2_000_000 and len(lmsg.gates) == 1
    det.on_image(M.image_msg(f, np.zeros((240, 320, 3), np.uint8), 1, "camera"))  # wrong size
    assert dnode.logger.lines[-1][0] == "error" and len(dnode.pubs["/gatepose/detections"][2]) == 1

    mnode = FakeNode({"extrinsics_key": "lemniscate", "mapper": "paper"})
    mp = nodes.MapperNode(mnode)
    assert "/gatepose/gate_map" not in mnode.pubs  # GateMap "not built": skipped
    assert mnode.pubs["/gatepose/map"][1]["durability"] == "TRANSIENT_LOCAL"
    T_w_b = geo.se3(geo.rpy_to_matrix([0, 0.3, 1.0]), [1.0, 2.0, 1.5])
    mp.on_detections(dmsg)  # before its state: waits
    assert mnode.pubs["/gatepose/map"][2] == []
    mp.on_state(M.pose_stamped_msg(f, 2_000_000_000, "world", T_w_b))
    (pa,) = mnode.pubs["/gatepose/map"][2]
    (mk,) = mnode.pubs["/gatepose/map_markers"][2]
    ref = PaperMapper()
    ref.update(T_w_b @ load_T_b_c(key="lemniscate"), poses)
    (g,) = ref.gates
    np.testing.assert_allclose(M.T_from_pose(pa.poses[0]), g.T_w_g, atol=1e-9)
    assert pa.header.frame_id == "world" and len(mk.markers) == 2 and len(mk.markers[1].points) == 5


def test_node_topics_are_the_bag_topics():
    from gatepose.ros import bags, nodes
    from gatepose.ros.topics import FRAMES, TOPICS

    assert bags.TOPICS is TOPICS and bags.FRAMES is FRAMES
    d, m = nodes.DETECTOR_PARAMS, nodes.MAPPER_PARAMS
    assert (d["image_topic"], d["detections_topic"], d["gate_poses_topic"]) == (
        TOPICS["image"], TOPICS["detections"], TOPICS["gate_poses"])
    assert (m["state_topic"], m["map_topic"], m["markers_topic"], m["world_frame"]) == (
        TOPICS["drone_pose"], TOPICS["map"], TOPICS["markers"], FRAMES["world"])
