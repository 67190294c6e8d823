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
