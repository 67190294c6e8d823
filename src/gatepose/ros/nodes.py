"""ROS 2 nodes (rclpy): ``gatepose-ros detector`` and ``gatepose-ros mapper``.

rclpy is not on PyPI: it comes with a ROS 2 install (Humble, Jazzy, ...) and is imported
only inside this module's functions, so ``import gatepose.ros.nodes`` works anywhere.
The nodes only convert messages (``msgs.py``) and call the ROS-free logic
(``logic.py``); the same code replays bags (``bags.py``).

- detector: subscribes ``sensor_msgs/Image`` (``image_topic``) and
  ``sensor_msgs/CompressedImage`` (``compressed_topic``); publishes
  ``vision_msgs/Detection2DArray`` (``detections_topic``, corners and PnP pose in the
  results, see :func:`gatepose.ros.msgs.detection_array_msg`) and, when the
  ``gatepose_msgs`` package is built, ``gatepose_msgs/GatePoseList``.
- mapper: subscribes the detections and a ``geometry_msgs/PoseStamped`` state estimate
  (``state_type``: any type :func:`gatepose.ros.msgs.state_from_msg` reads)
  ``T_w_b`` (time-synchronised, :class:`gatepose.ros.logic.SyncConfig`); publishes
  ``geometry_msgs/PoseArray``, ``visualization_msgs/MarkerArray`` and (when built)
  ``gatepose_msgs/GateMap``, in the world frame.
- ``gatepose-ros msgs-package DIR``: writes the ``gatepose_msgs`` colcon package
  (no ROS needed to write it).

Camera streams use best-effort, KEEP_LAST depth-1 QoS: a slow detector always gets the
newest image and never a backlog. Map topics are reliable + transient-local (late
subscribers such as RViz get the current map).
"""

from __future__ import annotations

import argparse
import array
import importlib
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from gatepose.mapping.paper import PaperMapperConfig
from gatepose.ros.topics import FRAMES, TOPICS
from gatepose.runtime.config import DetectorConfig, MapperConfig, RefinementConfig

__all__ = ["RclpyFactory", "DetectorNode", "MapperNode", "LocalizerNode", "write_msgs_package", "main",
           "DETECTOR_PARAMS", "MAPPER_PARAMS", "LOCALIZER_PARAMS"]

#: Detector node parameters and defaults (``--ros-args -p name:=value``).
DETECTOR_PARAMS = {
    "model": "",                       # ONNX / OpenVINO model file (required)
    "backend": "",                     # "" = by the model file, or ort / openvino
    "imgsz": 0,                        # 0 = the model's input size
    # the pipeline settings' defaults are those of gatepose.runtime.config
    "conf": DetectorConfig.conf,       # box score threshold
    "iou": DetectorConfig.iou,         # NMS IoU
    "threads": DetectorConfig.threads,
    "kpt_conf": DetectorConfig.kpt_conf,  # corner confidence counted visible for PnP
    "refine": RefinementConfig.mode,   # none | edge | crop | crop+edge
    "camera": "tii-ellipse-lemniscate",  # preset name or calibration JSON/NPZ file
    "calibration": "",                 # gatepose calibrate's file ("" = none): its camera wins
    "gate_side": 1.524,                # inner gate side (m), thesis
    "image_topic": TOPICS["image"],
    "compressed_topic": TOPICS["compressed_image"],
    "detections_topic": TOPICS["detections"],
    "gate_poses_topic": TOPICS["gate_poses"],
    "image_markers_topic": TOPICS["image_markers"],  # "" = do not publish the overlay
}
#: Mapper node parameters and defaults.
MAPPER_PARAMS = {
    "mapper": MapperConfig.kind,       # paper | track
    "alpha": PaperMapperConfig.alpha,  # paper mapper: weight of the map entry (thesis)
    "threshold_m": PaperMapperConfig.threshold_m,  # paper mapper: match threshold (thesis)
    "extrinsics": "",                  # drone_to_camera.json ("" = the built-in copy)
    "extrinsics_key": "ellipse",       # ellipse | lemniscate | trackRATM | piloted
    "calibration": "",                 # gatepose calibrate's file: its T_b_c and time offset win
    "sync": "interpolate",             # interpolate | nearest
    "sync_tolerance_ms": 20.0,
    "sync_max_wait_ms": 250.0,
    "gate_side": 1.524,
    "detections_topic": TOPICS["detections"],
    "state_topic": TOPICS["drone_pose"],
    "state_type": "geometry_msgs/msg/PoseStamped",  # or Odometry, PoseWithCovarianceStamped, ...
    "world_frame": FRAMES["world"],
    "map_topic": TOPICS["map"],
    "gate_map_topic": TOPICS["gate_map"],
    "markers_topic": TOPICS["markers"],
}

#: Localizer node parameters and defaults.
LOCALIZER_PARAMS = {
    "map": "",                         # gate map JSON: a `gatepose map` result or a track file (required)
    "camera": "tii-ellipse-lemniscate",
    "extrinsics": "",                  # drone_to_camera.json ("" = the built-in copy)
    "extrinsics_key": "ellipse",
    "gate_side": 1.524,
    "camera_delay_ms": 5.0,            # exposure before the image stamp, on the IMU clock
    "imu_topic": TOPICS["imu"],
    "detections_topic": TOPICS["detections"],
    "start_topic": TOPICS["drone_pose"],  # the first pose received initialises the filter
    "start_type": "geometry_msgs/msg/PoseStamped",
    "pose_topic": "/gatepose/pose",
    "world_frame": FRAMES["world"],
}

_TYPECODES = {"uint8": "B", "int8": "b", "uint16": "H", "int16": "h", "uint32": "I", "int32": "i",
              "uint64": "Q", "int64": "q", "float32": "f", "float64": "d"}


class RclpyFactory:
    """Builds rclpy message objects by full type name (``pkg/msg/Name``).

    Needs the packages' Python modules (``vision_msgs.msg`` etc.) from the ROS install;
    :meth:`available` says whether a type can be built.
    """

    def __init__(self) -> None:
        self._cls: dict[str, Any] = {}

    def cls(self, typename: str) -> Any:
        if typename not in self._cls:
            pkg, _, name = typename.split("/")
            self._cls[typename] = getattr(importlib.import_module(f"{pkg}.msg"), name)
        return self._cls[typename]

    def available(self, typename: str) -> bool:
        try:
            self.cls(typename)
            return True
        except (ImportError, AttributeError):
            return False

    def new(self, typename: str, **fields: Any) -> Any:
        return self.cls(typename)(**fields)

    def seq(self, values: Any, dtype: str) -> Any:
        # rclpy stores unbounded primitive sequences as array.array (fast, no per-item checks)
        if isinstance(values, (bytes, bytearray, memoryview)):
            return array.array("B", bytes(values))
        return array.array(_TYPECODES[dtype], np.asarray(values, dtype=dtype).tobytes())


def _rclpy():
    try:
        import rclpy  # noqa: F401
    except ImportError:
        from gatepose.errors import MissingDependencyError

        raise MissingDependencyError(
            "the ROS 2 nodes need rclpy from a ROS 2 install (Humble/Jazzy): "
            "`source /opt/ros/<distro>/setup.bash`, then run gatepose-ros again") from None
    import rclpy

    return rclpy


def sensor_qos():
    """Best effort, KEEP_LAST, depth 1, volatile: camera streams without backlog."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)


def map_qos():
    """Reliable, KEEP_LAST depth 1, transient local: late subscribers get the current map."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _params(node: Any, defaults: dict) -> dict:
    for name, value in defaults.items():
        node.declare_parameter(name, value)
    return {name: node.get_parameter(name).value for name in defaults}


def _load_camera(spec: str):
    from gatepose.camera import PRESETS, Camera, CameraError
    from gatepose.errors import ConfigError

    try:
        return Camera.preset(spec) if spec in PRESETS else Camera.from_file(spec)
    except CameraError as e:
        raise ConfigError(f"parameter 'camera': {e}") from None


def _calibration(p: dict):
    """The node's ``calibration`` parameter read (ConfigError naming it)."""
    from gatepose.calibration.result import read_calibration
    from gatepose.errors import ConfigError, InputError

    try:
        return read_calibration(p["calibration"])
    except InputError as e:
        raise ConfigError(f"parameter 'calibration': {e}") from None


class DetectorNode:
    """The detector node: images -> Detection2DArray (+ GatePoseList). See module docstring."""

    def __init__(self, node: Any):
        from gatepose.errors import ConfigError
        from gatepose.ros import msgs as M
        from gatepose.ros.logic import DetectorLogic, gate_model_from_side

        self.node, self.M = node, M
        p = _params(node, DETECTOR_PARAMS)
        if not p["model"]:
            raise ConfigError("parameter 'model' (ONNX/OpenVINO file) is required: -p model:=/path/model.onnx")
        camera = _calibration(p).camera if p["calibration"] else _load_camera(p["camera"])
        self.logic = DetectorLogic.from_model(
            p["model"], camera, backend=p["backend"] or None,
            imgsz=int(p["imgsz"]) or None, conf=float(p["conf"]), iou=float(p["iou"]),
            threads=int(p["threads"]), gate_model=gate_model_from_side(float(p["gate_side"])),
            refine=p["refine"], kpt_conf=float(p["kpt_conf"]))
        self.f = RclpyFactory()
        for t in (M.TYPES["image"], M.TYPES["compressed_image"], M.TYPES["detections"]):
            self.f.cls(t)  # fail early when vision_msgs is not installed
        self.pub_det = node.create_publisher(self.f.cls(M.TYPES["detections"]), p["detections_topic"],
                                             sensor_qos())
        self.pub_img_markers = None
        if p["image_markers_topic"]:
            self.pub_img_markers = node.create_publisher(self.f.cls(M.TYPES["image_markers"]),
                                                         p["image_markers_topic"], sensor_qos())
        self.pub_list = None
        if self.f.available(M.TYPES["gate_poses"]):
            self.pub_list = node.create_publisher(self.f.cls(M.TYPES["gate_poses"]),
                                                  p["gate_poses_topic"], sensor_qos())
        else:
            node.get_logger().warning("gatepose_msgs is not built: no GatePoseList topic "
                                      "(gatepose-ros msgs-package DIR, then colcon build)")
        node.create_subscription(self.f.cls(M.TYPES["image"]), p["image_topic"], self.on_image,
                                 sensor_qos())
        node.create_subscription(self.f.cls(M.TYPES["compressed_image"]), p["compressed_topic"],
                                 self.on_image, sensor_qos())
        node.get_logger().info(f"gatepose detector: {p['model']} on {p['image_topic']} / "
                               f"{p['compressed_topic']} -> {p['detections_topic']}")

    def on_image(self, msg: Any) -> None:
        from gatepose.errors import GateposeError

        M = self.M
        try:
            stamp = M.stamp_ns(msg.header.stamp)
            frame = self.logic.process(M.image_from_msg(msg), stamp)
        except GateposeError as e:
            self.node.get_logger().error(str(e), throttle_duration_sec=5.0)
            return
        fid = msg.header.frame_id or "camera"
        self.pub_det.publish(M.detection_array_msg(self.f, stamp, fid, frame.detections, frame.poses))
        if self.pub_img_markers is not None:
            self.pub_img_markers.publish(M.image_marker_msg(self.f, stamp, fid, frame.detections))
        if self.pub_list is not None:
            self.pub_list.publish(M.gate_pose_list_msg(self.f, stamp, fid, frame.detections,
                                                       frame.poses, frame.image_size))


class MapperNode:
    """The mapper node: detections + PoseStamped state -> map (PoseArray, MarkerArray, GateMap)."""

    def __init__(self, node: Any):
        from gatepose.dataset.tii import load_T_b_c
        from gatepose.ros import msgs as M
        from gatepose.ros.logic import FrameDetections, MapperLogic, SyncConfig, gate_model_from_side

        self.node, self.M, self.FrameDetections = node, M, FrameDetections
        p = _params(node, MAPPER_PARAMS)
        self.p = p
        cal = _calibration(p) if p["calibration"] else None
        T_b_c = cal.T_b_c if cal else load_T_b_c(p["extrinsics"] or None, key=p["extrinsics_key"])
        kwargs = {"alpha": float(p["alpha"]), "threshold_m": float(p["threshold_m"])} \
            if p["mapper"] == "paper" else {}
        sync = SyncConfig(mode=p["sync"], tolerance_s=float(p["sync_tolerance_ms"]) / 1000.0,
                          max_wait_s=float(p["sync_max_wait_ms"]) / 1000.0,
                          time_offset_s=cal.time_offset_s if cal else 0.0)
        self.logic = MapperLogic.from_kind(p["mapper"], T_b_c, sync, **kwargs)
        self.corners_g = gate_model_from_side(float(p["gate_side"])).inner_corners()
        self.f = RclpyFactory()
        self.pub_map = node.create_publisher(self.f.cls(M.TYPES["pose_array"]), p["map_topic"], map_qos())
        self.pub_markers = node.create_publisher(self.f.cls(M.TYPES["markers"]), p["markers_topic"],
                                                 map_qos())
        self.pub_gate_map = None
        if self.f.available(M.TYPES["gate_map"]):
            self.pub_gate_map = node.create_publisher(self.f.cls(M.TYPES["gate_map"]),
                                                      p["gate_map_topic"], map_qos())
        node.create_subscription(self.f.cls(M.TYPES["detections"]), p["detections_topic"],
                                 self.on_detections, sensor_qos())
        # the state stream is small and every sample helps interpolation: keep a few
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        node.create_subscription(self.f.cls(p["state_type"]), p["state_topic"], self.on_state,
                                 QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT))
        node.get_logger().info(f"gatepose mapper ({p['mapper']}): {p['detections_topic']} + "
                               f"{p['state_topic']} -> {p['map_topic']}")

    def on_state(self, msg: Any) -> None:
        stamp, T_w_b = self.M.state_from_msg(msg)
        if stamp is None:  # a state type without header: receive time
            stamp = self.node.get_clock().now().nanoseconds
        self.publish(self.logic.add_state(stamp, T_w_b))

    def on_detections(self, msg: Any) -> None:
        M = self.M
        dets, poses = M.detections_from_msg(msg)
        frame = self.FrameDetections(M.stamp_ns(msg.header.stamp), dets, poses)
        self.publish(self.logic.add_detections(frame))

    def publish(self, updates: Sequence[Any]) -> None:
        if not updates:
            return
        M, f, W = self.M, self.f, self.p["world_frame"]
        u = updates[-1]  # only the newest map matters to subscribers
        gates = list(u.gates)
        self.pub_map.publish(M.pose_array_msg(f, u.stamp_ns, W, gates))
        self.pub_markers.publish(M.marker_array_msg(f, u.stamp_ns, W, gates, self.corners_g))
        if self.pub_gate_map is not None:
            self.pub_gate_map.publish(M.gate_map_msg(f, u.stamp_ns, W, gates))


class LocalizerNode:
    """The localizer node: IMU + detections on a known map -> PoseStamped (body in the world)."""

    def __init__(self, node: Any):
        from dataclasses import replace

        from gatepose.dataset.tii import load_T_b_c
        from gatepose.errors import ConfigError
        from gatepose.localization.gatemap import load_gate_map
        from gatepose.localization.localizer import LocalizerConfig
        from gatepose.ros import msgs as M
        from gatepose.ros.logic import FrameDetections, LocalizerLogic, gate_model_from_side

        self.node, self.M, self.FrameDetections = node, M, FrameDetections
        p = _params(node, LOCALIZER_PARAMS)
        self.p = p
        if not p["map"]:
            raise ConfigError("parameter 'map' (gate map JSON) is required: -p map:=/path/map_track.json")
        cfg = replace(LocalizerConfig(), camera_delay_s=float(p["camera_delay_ms"]) / 1000.0)
        self.logic = LocalizerLogic(load_gate_map(p["map"]), _load_camera(p["camera"]),
                                    load_T_b_c(p["extrinsics"] or None, key=p["extrinsics_key"]),
                                    gate_model_from_side(float(p["gate_side"])), cfg)
        self.f = RclpyFactory()
        self.pub = node.create_publisher(self.f.cls(M.TYPES["pose_stamped"]), p["pose_topic"], sensor_qos())
        node.create_subscription(self.f.cls("sensor_msgs/msg/Imu"), p["imu_topic"], self.on_imu, sensor_qos())
        node.create_subscription(self.f.cls(M.TYPES["detections"]), p["detections_topic"], self.on_detections,
                                 sensor_qos())
        node.create_subscription(self.f.cls(p["start_type"]), p["start_topic"], self.on_start, sensor_qos())
        node.get_logger().info(f"gatepose localizer: {p['imu_topic']} + {p['detections_topic']} on "
                               f"{p['map']} -> {p['pose_topic']}")

    def on_start(self, msg: Any) -> None:
        if not self.logic.started:
            stamp, T_w_b = self.M.state_from_msg(msg)
            self.logic.set_start(stamp if stamp is not None else self.node.get_clock().now().nanoseconds, T_w_b)

    def on_imu(self, msg: Any) -> None:
        a, w = msg.linear_acceleration, msg.angular_velocity
        self.logic.add_imu(self.M.stamp_ns(msg.header.stamp), np.array([a.x, a.y, a.z]), np.array([w.x, w.y, w.z]))

    def on_detections(self, msg: Any) -> None:
        M = self.M
        dets, poses = M.detections_from_msg(msg)
        out = self.logic.add_detections(self.FrameDetections(M.stamp_ns(msg.header.stamp), dets, poses))
        if out is not None:
            self.pub.publish(M.pose_stamped_msg(self.f, out.stamp_ns, self.p["world_frame"], out.T_w_b))


# --------------------------------------------------------------------------- msgs package
_PACKAGE_XML = """<?xml version="1.0"?>
<package format="3">
  <name>gatepose_msgs</name>
  <version>0.1.0</version>
  <description>Messages of gatepose: the gate-pose list of one image and the gate map.</description>
  <maintainer email="gatepose@example.org">gatepose developers</maintainer>
  <license>AGPL-3.0-or-later</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export><build_type>ament_cmake</build_type></export>
</package>
"""
_CMAKE = """cmake_minimum_required(VERSION 3.8)
project(gatepose_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
rosidl_generate_interfaces(${{PROJECT_NAME}}
{files}
  DEPENDENCIES std_msgs geometry_msgs
)
ament_package()
"""


def write_msgs_package(out_dir: str | Path) -> Path:
    """Write the ``gatepose_msgs`` colcon package (package.xml, CMakeLists.txt, msg/) to
    ``out_dir/gatepose_msgs``; returns that folder. Build it with ``colcon build``."""
    from gatepose.ros.msgs import MSG_DIR

    root = Path(out_dir) / "gatepose_msgs"
    (root / "msg").mkdir(parents=True, exist_ok=True)
    files = sorted((MSG_DIR / "gatepose_msgs").glob("*.msg"))
    for f in files:
        (root / "msg" / f.name).write_text(f.read_text(encoding="utf-8"), encoding="utf-8")
    (root / "package.xml").write_text(_PACKAGE_XML, encoding="utf-8")
    (root / "CMakeLists.txt").write_text(
        _CMAKE.format(files="\n".join(f'  "msg/{f.name}"' for f in files)), encoding="utf-8")
    return root


# --------------------------------------------------------------------------- entry point
def _spin(kind: str, ros_args: list[str]) -> int:
    rclpy = _rclpy()
    rclpy.init(args=["gatepose-ros", *ros_args])
    node = rclpy.create_node(f"gatepose_{kind}")
    try:
        holder = {"detector": DetectorNode, "mapper": MapperNode, "localizer": LocalizerNode}[kind](node)  # noqa: F841
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``gatepose-ros detector|mapper|localizer [--ros-args ...]`` or ``gatepose-ros msgs-package DIR``."""
    from gatepose.errors import GateposeError

    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros_args = argv[:i], argv[i:]
    parser = argparse.ArgumentParser(
        prog="gatepose-ros",
        description="gatepose ROS 2 nodes (needs a sourced ROS 2 install). Parameters: "
                    "--ros-args -p name:=value (see docs/ros2.md).")
    sub = parser.add_subparsers(dest="cmd", metavar="COMMAND")
    sub.add_parser("detector", help="images -> Detection2DArray + GatePoseList")
    sub.add_parser("mapper", help="detections + PoseStamped state -> map")
    sub.add_parser("localizer", help="IMU + detections on a known gate map -> PoseStamped")
    mp = sub.add_parser("msgs-package", help="write the gatepose_msgs colcon package")
    mp.add_argument("out_dir", metavar="DIR")
    args = parser.parse_args(argv)
    if args.cmd is None:
        parser.print_help()
        return 2
    try:
        if args.cmd == "msgs-package":
            print(write_msgs_package(args.out_dir))
            return 0
        return _spin(args.cmd, ros_args)
    except GateposeError as e:
        print(f"gatepose-ros {args.cmd}: error: {e}", file=sys.stderr)
        return e.exit_code


if __name__ == "__main__":
    sys.exit(main())
