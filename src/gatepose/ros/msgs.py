"""ROS 2 message definitions and conversions between gatepose containers and messages.

Two kinds of message objects meet here: rosbags' (pure Python, for bags) and rclpy's
(for live nodes). Both expose the same attribute names, so every conversion takes a
*factory* that builds messages by type name: :class:`RosbagsFactory` (here) or the
rclpy one in ``nodes.py``. Readers (``*_from_msg``) accept either kind.

Message definitions that rosbags' built-in stores lack are bundled as ``.msg`` text in
``ros/msg/<package>/``: ``vision_msgs`` (4.x, as in Humble/Jazzy), ``gatepose_msgs``
(ours: the onboard stack's gate-pose list plus sub-pixel values, and the map with hits)
and TII's public ``drone_racing_msgs`` (unchanged, MIT: ``DroneState``, ``SensorImu``,
``GatePoses``, ...; the types of the dataset's ``ros2bag_<flight>/``). Other packages
can be registered from a folder of ``.msg`` files (:func:`types_from_msg_dir`);
definitions embedded in a bag take precedence (:func:`build_typestore`). Type names are
accepted as ``pkg/msg/Name`` and ROS 1-style ``pkg/Name`` (:func:`normalize_msgtype`;
TII's ``create_std_bag.py`` writes ``geometry_msgs/PoseStamped``).

Frames and units (``docs/ros2.md``): stamps are ``builtin_interfaces/Time`` from
integer nanoseconds; poses are ``T_a_b`` (4, 4) -> ``geometry_msgs/Pose`` of ``b`` in
``a``; pixels are OpenCV's; the camera frame is the optical frame (x right, y down,
z forward).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence

import numpy as np

from gatepose.containers import Detection, GatePose, MapGate
from gatepose.errors import InputError
from gatepose.gate import CORNER_NAMES as _GATE_CORNER_NAMES
from gatepose.geometry import (matrix_to_axis_angle, matrix_to_quat_wxyz, quat_wxyz_to_matrix, se3,
                               axis_angle_to_matrix)
from gatepose.ros.typestore import (BUNDLED_PACKAGES, DISTROS, MSG_DIR, _rosbags,  # noqa: F401 (re-exported)
                                    build_typestore, bundled_types, normalize_msgtype, types_from_msg_dir)

__all__ = [
    "MSG_DIR", "BUNDLED_PACKAGES", "DISTROS", "TYPES", "CORNER_NAMES",
    "types_from_msg_dir", "bundled_types", "build_typestore", "MessageFactory", "RosbagsFactory",
    "stamp_msg", "stamp_ns", "header_msg", "pose_msg", "T_from_pose", "transform_msg",
    "image_msg", "compressed_image_msg", "image_from_msg", "camera_info_msg", "imu_msg",
    "detection_array_msg", "gate_pose_list_msg", "pose_array_msg", "gate_map_msg",
    "marker_array_msg", "image_marker_msg", "detections_from_msg", "gate_pose_list_from_msg", "map_from_msgs",
    "state_from_msg", "states_from_msg", "pose_stamped_msg", "tf_msg", "normalize_msgtype",
    "drone_state_msg", "gate_poses_from_msg",
]

#: The message types gatepose reads and writes.
TYPES = {
    "image": "sensor_msgs/msg/Image",
    "compressed_image": "sensor_msgs/msg/CompressedImage",
    "camera_info": "sensor_msgs/msg/CameraInfo",
    "imu": "sensor_msgs/msg/Imu",
    "pose_stamped": "geometry_msgs/msg/PoseStamped",
    "pose_array": "geometry_msgs/msg/PoseArray",
    "tf": "tf2_msgs/msg/TFMessage",
    "detections": "vision_msgs/msg/Detection2DArray",
    "gate_poses": "gatepose_msgs/msg/GatePoseList",
    "gate_map": "gatepose_msgs/msg/GateMap",
    "markers": "visualization_msgs/msg/MarkerArray",
    "image_markers": "visualization_msgs/msg/ImageMarker",
}

#: Class ids of the four corner hypotheses in a Detection2D (after the gate's own).
CORNER_NAMES = _GATE_CORNER_NAMES
GATE_CLASS = "gate"


# --------------------------------------------------------------------------- factories
class MessageFactory(Protocol):
    """Builds message objects by full type name (``pkg/msg/Name``)."""

    def new(self, typename: str, **fields: Any) -> Any: ...

    def seq(self, values: Any, dtype: str) -> Any: ...


@dataclass
class RosbagsFactory:
    """Builds rosbags message objects; fields left out get ROS defaults (0, "", [], zeros)."""

    typestore: Any
    _fields: dict = field(default_factory=dict, repr=False)

    def _default(self, desc: tuple) -> Any:
        from rosbags.typesys.base import Nodetype

        kind, sub = desc
        if kind == Nodetype.BASE:
            name = sub[0]
            return "" if name == "string" else False if name == "bool" else (
                0.0 if name.startswith("float") else 0)
        if kind == Nodetype.NAME:
            return self.new(sub)
        if kind == Nodetype.ARRAY:
            (ek, es), n = sub
            if ek == Nodetype.BASE:
                return "" if es[0] == "string" else np.zeros(n, dtype=_np_dtype(es[0]))
            return [self._default((ek, es)) for _ in range(n)]
        # sequence
        (ek, es), _ = sub
        if ek == Nodetype.BASE and es[0] != "string":
            return np.zeros(0, dtype=_np_dtype(es[0]))
        return []

    def new(self, typename: str, **fields: Any) -> Any:
        cls = self.typestore.types[typename]
        if typename not in self._fields:
            self._fields[typename] = self.typestore.fielddefs[typename][1]
        values = {}
        for name, desc in self._fields[typename]:
            values[name] = fields.pop(name) if name in fields else self._default(desc)
        if fields:
            raise TypeError(f"{typename} has no fields {sorted(fields)}")
        return cls(**values)

    def seq(self, values: Any, dtype: str) -> Any:
        if isinstance(values, (bytes, bytearray, memoryview)):
            return np.frombuffer(values, dtype=np.uint8).copy()
        return np.asarray(values, dtype=dtype)


def _np_dtype(ros_type: str) -> str:
    return {"bool": "bool", "byte": "uint8", "char": "uint8", "octet": "uint8"}.get(ros_type, ros_type)


# --------------------------------------------------------------------------- basics
def stamp_msg(f: MessageFactory, ns: int) -> Any:
    """``builtin_interfaces/Time`` from integer nanoseconds."""
    ns = int(ns)
    return f.new("builtin_interfaces/msg/Time", sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_ns(stamp: Any) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_msg(f: MessageFactory, ns: int, frame_id: str) -> Any:
    return f.new("std_msgs/msg/Header", stamp=stamp_msg(f, ns), frame_id=frame_id)


def pose_msg(f: MessageFactory, T_a_b: np.ndarray) -> Any:
    """``geometry_msgs/Pose`` of frame b in frame a from ``T_a_b`` (4, 4)."""
    T = np.asarray(T_a_b, dtype=float)
    w, x, y, z = matrix_to_quat_wxyz(T[:3, :3])
    px, py, pz = T[:3, 3]
    return f.new("geometry_msgs/msg/Pose",
                 position=f.new("geometry_msgs/msg/Point", x=float(px), y=float(py), z=float(pz)),
                 orientation=f.new("geometry_msgs/msg/Quaternion", x=float(x), y=float(y),
                                   z=float(z), w=float(w)))


def T_from_pose(pose: Any) -> np.ndarray:
    """``T_a_b`` (4, 4) from a ``geometry_msgs/Pose`` (or ``Transform``) of b in a."""
    if hasattr(pose, "position"):
        p, q = pose.position, pose.orientation
    else:
        p, q = pose.translation, pose.rotation
    quat = np.array([q.w, q.x, q.y, q.z], dtype=float)
    n = np.linalg.norm(quat)
    if not np.isfinite(n) or n < 1e-9:
        return np.full((4, 4), np.nan)
    return se3(quat_wxyz_to_matrix(quat / n), [p.x, p.y, p.z])


def transform_msg(f: MessageFactory, T_a_b: np.ndarray) -> Any:
    """``geometry_msgs/Transform`` of frame b in frame a from ``T_a_b`` (4, 4)."""
    pose = pose_msg(f, T_a_b)
    p = pose.position
    return f.new("geometry_msgs/msg/Transform",
                 translation=f.new("geometry_msgs/msg/Vector3", x=p.x, y=p.y, z=p.z),
                 rotation=pose.orientation)


def pose_stamped_msg(f: MessageFactory, ns: int, frame_id: str, T_a_b: np.ndarray) -> Any:
    return f.new("geometry_msgs/msg/PoseStamped", header=header_msg(f, ns, frame_id),
                 pose=pose_msg(f, T_a_b))


def tf_msg(f: MessageFactory, ns: int, transforms: Sequence[tuple[str, str, np.ndarray]]) -> Any:
    """``tf2_msgs/TFMessage`` from ``(parent, child, T_parent_child (4, 4))`` triples."""
    items = [f.new("geometry_msgs/msg/TransformStamped", header=header_msg(f, ns, parent),
                   child_frame_id=child, transform=transform_msg(f, T))
             for parent, child, T in transforms]
    return f.new("tf2_msgs/msg/TFMessage", transforms=items)


# --------------------------------------------------------------------------- sensors
def image_msg(f: MessageFactory, image_bgr: np.ndarray, ns: int, frame_id: str) -> Any:
    """``sensor_msgs/Image`` (bgr8 or mono8) from an (H, W, 3) or (H, W) uint8 image."""
    img = np.ascontiguousarray(image_bgr, dtype=np.uint8)
    if img.ndim == 2:
        enc, step = "mono8", img.shape[1]
    elif img.ndim == 3 and img.shape[2] == 3:
        enc, step = "bgr8", img.shape[1] * 3
    else:
        raise ValueError(f"image must be (H, W, 3) or (H, W) uint8, got {img.shape}")
    return f.new("sensor_msgs/msg/Image", header=header_msg(f, ns, frame_id),
                 height=int(img.shape[0]), width=int(img.shape[1]), encoding=enc,
                 is_bigendian=0, step=int(step), data=f.seq(img.tobytes(), "uint8"))


def compressed_image_msg(f: MessageFactory, data: bytes, ns: int, frame_id: str,
                         fmt: str = "jpeg") -> Any:
    """``sensor_msgs/CompressedImage`` carrying encoded bytes unchanged (e.g. the JPEG file)."""
    return f.new("sensor_msgs/msg/CompressedImage", header=header_msg(f, ns, frame_id),
                 format=fmt, data=f.seq(bytes(data), "uint8"))


def image_from_msg(msg: Any) -> np.ndarray:
    """BGR image (H, W, 3) uint8 from a ``sensor_msgs/Image`` or ``CompressedImage``.

    Raw encodings bgr8, rgb8, bgra8, rgba8 and mono8 are supported; compressed images
    are decoded with OpenCV (the same decoder ``cv2.imread`` uses for JPEG files).
    """
    import cv2

    data = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data,
                         dtype=np.uint8)
    if hasattr(msg, "encoding"):
        h, w, enc = int(msg.height), int(msg.width), str(msg.encoding).lower()
        ch = {"bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3}.get(enc)
        if ch is None:
            raise InputError(f"unsupported image encoding '{msg.encoding}' "
                             "(bgr8, rgb8, bgra8, rgba8, mono8)")
        step = int(msg.step) or w * ch
        if h < 1 or w < 1 or step < w * ch or data.size < h * step:
            raise InputError(f"image of {data.size} bytes is too short for {w}x{h} {msg.encoding} "
                             f"(step {step})")
        img = data[: h * step].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
        if enc in ("rgb8",):
            return np.ascontiguousarray(img[..., ::-1])
        if ch == 4:
            return cv2.cvtColor(img, cv2.COLOR_RGBA2BGR if enc == "rgba8" else cv2.COLOR_BGRA2BGR)
        if ch == 1:
            return cv2.cvtColor(img[..., 0], cv2.COLOR_GRAY2BGR)
        return np.ascontiguousarray(img)
    from gatepose.runtime.stream import decode_jpeg

    try:  # empty, truncated (libjpeg would half-decode it) or not an image: InputError
        return decode_jpeg(data)
    except InputError as e:
        raise InputError(f"cannot decode compressed image (format '{getattr(msg, 'format', '')}'): {e}") from None


def camera_info_msg(f: MessageFactory, camera: Any, ns: int, frame_id: str) -> Any:
    """``sensor_msgs/CameraInfo`` (plumb_bob) of a :class:`gatepose.camera.Camera`."""
    K = np.asarray(camera.K, dtype=float)
    P = np.zeros((3, 4))
    P[:, :3] = K
    return f.new("sensor_msgs/msg/CameraInfo", header=header_msg(f, ns, frame_id),
                 height=int(camera.height), width=int(camera.width),
                 distortion_model="plumb_bob", d=f.seq(np.asarray(camera.dist, float), "float64"),
                 k=K.reshape(9).copy(), r=np.eye(3).reshape(9), p=P.reshape(12))


def imu_msg(f: MessageFactory, ns: int, frame_id: str, accel: np.ndarray, gyro: np.ndarray) -> Any:
    """``sensor_msgs/Imu`` with acceleration (3,) m/s^2 and angular rate (3,) rad/s.

    The orientation is not measured by the flight controller's IMU: its covariance[0]
    is -1 (REP 145: "no orientation estimate").
    """
    cov_none = np.zeros(9)
    cov_none[0] = -1.0
    a, g = np.asarray(accel, float), np.asarray(gyro, float)
    v3 = lambda v: f.new("geometry_msgs/msg/Vector3", x=float(v[0]), y=float(v[1]), z=float(v[2]))  # noqa: E731
    return f.new("sensor_msgs/msg/Imu", header=header_msg(f, ns, frame_id),
                 orientation=f.new("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0),
                 orientation_covariance=cov_none, angular_velocity=v3(g),
                 angular_velocity_covariance=np.zeros(9), linear_acceleration=v3(a),
                 linear_acceleration_covariance=np.zeros(9))


# --------------------------------------------------------------------------- detections
def _hyp(f: MessageFactory, class_id: str, score: float, pose: Any, cov0: float = 0.0) -> Any:
    cov = np.zeros(36)
    cov[0] = cov0
    return f.new("vision_msgs/msg/ObjectHypothesisWithPose",
                 hypothesis=f.new("vision_msgs/msg/ObjectHypothesis", class_id=class_id,
                                  score=float(score)),
                 pose=f.new("geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=cov))


def detection_array_msg(f: MessageFactory, ns: int, frame_id: str,
                        detections: Sequence[Detection], poses: Sequence[GatePose]) -> Any:
    """``vision_msgs/Detection2DArray`` with each gate's corners and PnP pose.

    Per detection (``Detection2D``): ``bbox`` = the box (centre, size, px); ``id`` = its
    index in the image; ``results[0]`` = class ``"gate"`` with the box score and the gate
    pose ``T_c_g`` in the camera frame (covariance[0] = -1 when PnP rejected it, then the
    pose is the identity); ``results[1..4]`` = the corners ``"tl", "tr", "br", "bl"``:
    score = the corner's visibility confidence, pose.position.(x, y) = the corner in
    pixels (z = 0, identity orientation, covariance[0] = -1: not a 3D pose).
    """
    if len(poses) != len(detections):
        raise ValueError("one pose per detection is needed")
    out = []
    ident = np.eye(4)
    for i, (det, gp) in enumerate(zip(detections, poses)):
        x1, y1, x2, y2 = (float(v) for v in det.box_xyxy)
        results = [_hyp(f, GATE_CLASS, det.score, pose_msg(f, gp.T_c_g if gp.ok else ident),
                        0.0 if gp.ok else -1.0)]
        for name, (u, v), c in zip(CORNER_NAMES, det.corners_px, det.corner_conf):
            p = f.new("geometry_msgs/msg/Pose",
                      position=f.new("geometry_msgs/msg/Point", x=float(u), y=float(v), z=0.0),
                      orientation=f.new("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0))
            results.append(_hyp(f, name, float(c), p, -1.0))
        bbox = f.new("vision_msgs/msg/BoundingBox2D",
                     center=f.new("vision_msgs/msg/Pose2D",
                                  position=f.new("vision_msgs/msg/Point2D", x=(x1 + x2) / 2,
                                                 y=(y1 + y2) / 2), theta=0.0),
                     size_x=x2 - x1, size_y=y2 - y1)
        out.append(f.new("vision_msgs/msg/Detection2D", header=header_msg(f, ns, frame_id),
                         results=results, bbox=bbox, id=str(i)))
    return f.new("vision_msgs/msg/Detection2DArray", header=header_msg(f, ns, frame_id),
                 detections=out)


def detections_from_msg(msg: Any) -> tuple[list[Detection], list[GatePose]]:
    """Inverse of :func:`detection_array_msg`: the detections and their camera-frame poses."""
    dets, poses = [], []
    for d in msg.detections:
        gate = next((r for r in d.results if r.hypothesis.class_id == GATE_CLASS), None)
        corners = {r.hypothesis.class_id: r for r in d.results if r.hypothesis.class_id in CORNER_NAMES}
        if gate is None or len(corners) != 4:
            raise InputError(f"Detection2D '{d.id}' lacks the 'gate' and corner hypotheses "
                             "gatepose writes (tl, tr, br, bl)")
        cx, cy = d.bbox.center.position.x, d.bbox.center.position.y
        w, h = d.bbox.size_x, d.bbox.size_y
        corners_px = [[corners[n].pose.pose.position.x, corners[n].pose.pose.position.y]
                      for n in CORNER_NAMES]
        conf = [corners[n].hypothesis.score for n in CORNER_NAMES]
        dets.append(Detection([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2],
                              gate.hypothesis.score, corners_px, conf))
        if float(gate.pose.covariance[0]) < 0:
            poses.append(GatePose.rejected("rejected by the detector node"))
        else:
            poses.append(GatePose(T_from_pose(gate.pose.pose)))
    return dets, poses


def gate_pose_list_msg(f: MessageFactory, ns: int, frame_id: str, detections: Sequence[Detection],
                       poses: Sequence[GatePose], image_size: tuple[int, int]) -> Any:
    """``gatepose_msgs/GatePoseList``: the onboard stack's gate-pose list for one image.

    ``image_size`` is (width, height). Rotation is the axis-angle of ``R_c_g``, translation
    ``t_c_g`` (float32, camera frame); rejected poses carry zeros and ``pose_valid`` false.
    """
    gates = []
    for det, gp in zip(detections, poses):
        c = np.rint(det.corners_px).astype(np.int32)
        x1, y1, x2, y2 = (float(v) for v in det.box_xyxy)
        rot = matrix_to_axis_angle(gp.T_c_g[:3, :3]) if gp.ok else np.zeros(3)
        trans = gp.T_c_g[:3, 3] if gp.ok else np.zeros(3)
        gates.append(f.new(
            "gatepose_msgs/msg/GatePose", top_left=c[0], top_right=c[1], bottom_right=c[2], bottom_left=c[3],
            rotation=np.asarray(rot, np.float32), translation=np.asarray(trans, np.float32),
            center_x=(x1 + x2) / 2, center_y=(y1 + y2) / 2, width=x2 - x1, height=y2 - y1, label=GATE_CLASS,
            score=float(det.score), corners=np.asarray(det.corners_px, np.float32).reshape(8),
            corner_confidence=np.asarray(det.corner_conf, np.float32), pose_valid=bool(gp.ok),
            reprojection_error=float(gp.reprojection_error_px)))
    return f.new(TYPES["gate_poses"], header=header_msg(f, ns, frame_id), timestamp=int(ns) // 1000,
                 image_width=int(image_size[0]), image_height=int(image_size[1]), gates=gates)


def gate_pose_list_from_msg(msg: Any) -> list[dict]:
    """The gates of a ``gatepose_msgs/GatePoseList`` as dicts.

    Keys: ``corners_px`` (4, 2) sub-pixel, ``corners_px_int`` (4, 2) the int32 pairs,
    ``T_c_g`` (4, 4) from rotation/translation (float32 values), ``rotation``,
    ``translation``, ``box_cxcywh`` (4,), ``label``, ``score``, ``corner_conf`` (4,),
    ``pose_valid``, ``reprojection_error_px``.
    """
    out = []
    for g in msg.gates:
        ints = np.array([g.top_left, g.top_right, g.bottom_right, g.bottom_left], dtype=float)
        out.append({"corners_px_int": ints.astype(int),
                    "rotation": np.asarray(g.rotation, np.float32),
                    "translation": np.asarray(g.translation, np.float32),
                    "T_c_g": se3(axis_angle_to_matrix(np.asarray(g.rotation, float)),
                                 np.asarray(g.translation, float)),
                    "box_cxcywh": np.array([g.center_x, g.center_y, g.width, g.height], float),
                    "label": str(g.label), "corners_px": np.asarray(g.corners, float).reshape(4, 2),
                    "corner_conf": np.asarray(g.corner_confidence, float), "score": float(g.score),
                    "pose_valid": bool(g.pose_valid), "reprojection_error_px": float(g.reprojection_error)})
    return out


def gate_poses_from_msg(msg: Any) -> tuple[int, float, np.ndarray]:
    """``(timestamp µs, inner size m, T_w_g (G, 4, 4))`` of a ``drone_racing_msgs/GatePoses``."""
    T = np.stack([T_from_pose(p) for p in msg.poses]) if len(msg.poses) else np.zeros((0, 4, 4))
    return int(msg.timestamp), float(msg.size), T


def drone_state_msg(f: MessageFactory, timestamp_us: int, T_w_b: np.ndarray, velocity_w: np.ndarray,
                    omega: np.ndarray) -> Any:
    """``drone_racing_msgs/DroneState``: stamp (µs), pose ``T_w_b`` (4, 4), twist (3,) + (3,)."""
    v3 = lambda v: f.new("geometry_msgs/msg/Vector3", x=float(v[0]), y=float(v[1]), z=float(v[2]))  # noqa: E731
    return f.new("drone_racing_msgs/msg/DroneState", timestamp=int(timestamp_us), pose=pose_msg(f, T_w_b),
                 velocity=f.new("geometry_msgs/msg/Twist", linear=v3(velocity_w), angular=v3(omega)))


# --------------------------------------------------------------------------- map
def pose_array_msg(f: MessageFactory, ns: int, frame_id: str, gates: Sequence[MapGate]) -> Any:
    """``geometry_msgs/PoseArray``: each map gate's ``T_w_g`` in the world frame."""
    return f.new("geometry_msgs/msg/PoseArray", header=header_msg(f, ns, frame_id),
                 poses=[pose_msg(f, g.T_w_g) for g in gates])


def gate_map_msg(f: MessageFactory, ns: int, frame_id: str, gates: Sequence[MapGate]) -> Any:
    """``gatepose_msgs/GateMap``: the map gates' poses with their hit counts."""
    return f.new(TYPES["gate_map"], header=header_msg(f, ns, frame_id),
                 poses=[pose_msg(f, g.T_w_g) for g in gates],
                 hits=f.seq([int(g.hits) for g in gates], "uint32"))


def map_from_msgs(poses_msg: Any, hits: Sequence[int] | None = None) -> list[MapGate]:
    """Map gates from a ``PoseArray`` or ``GateMap`` (hits from the message when it has them)."""
    if hits is None:
        hits = list(np.asarray(getattr(poses_msg, "hits", np.zeros(len(poses_msg.poses))), int))
    return [MapGate(T_from_pose(p), int(h)) for p, h in zip(poses_msg.poses, hits)]


def marker_array_msg(f: MessageFactory, ns: int, frame_id: str, gates: Sequence[MapGate],
                     corners_g: np.ndarray, line_width_m: float = 0.05,
                     rgba: tuple = (1.0, 0.45, 0.0, 1.0)) -> Any:
    """``visualization_msgs/MarkerArray``: a DELETEALL, then one square (LINE_STRIP) per gate.

    ``corners_g`` (4, 3) are the inner corners in the gate frame (``GateModel.inner_corners()``);
    the squares' points are in the world frame (marker pose = identity), namespace
    ``gates``, id = the gate's index in the map; its text says the hits.
    """
    from gatepose.geometry import transform_points

    color = f.new("std_msgs/msg/ColorRGBA", r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]),
                  a=float(rgba[3]))
    hdr = header_msg(f, ns, frame_id)
    markers = [f.new("visualization_msgs/msg/Marker", header=hdr, ns="gates", id=0, action=3,
                     pose=pose_msg(f, np.eye(4)))]
    for i, g in enumerate(gates):
        pts = transform_points(g.T_w_g, np.asarray(corners_g, float))
        pts = np.vstack([pts, pts[:1]])
        markers.append(f.new(
            "visualization_msgs/msg/Marker", header=hdr, ns="gates", id=i, type=4, action=0,
            pose=pose_msg(f, np.eye(4)),
            scale=f.new("geometry_msgs/msg/Vector3", x=float(line_width_m), y=0.0, z=0.0),
            color=color, text=f"gate {i}: {g.hits} hits",
            points=[f.new("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2]))
                    for p in pts]))
    return f.new("visualization_msgs/msg/MarkerArray", markers=markers)


def image_marker_msg(f: MessageFactory, ns: int, frame_id: str, detections: Sequence[Detection],
                     rgba: tuple = (0.1, 1.0, 0.2, 1.0), width_px: float = 2.0) -> Any:
    """``visualization_msgs/ImageMarker`` (LINE_LIST, pixels): each detection's corner quad
    tl-tr-br-bl, for image-panel overlays (Foxglove, rqt) synchronised by the image stamp."""
    pts = []
    for d in detections:
        c = np.asarray(d.corners_px, float)
        for a, b in ((0, 1), (1, 2), (2, 3), (3, 0)):
            pts += [f.new("geometry_msgs/msg/Point", x=float(c[a, 0]), y=float(c[a, 1]), z=0.0),
                    f.new("geometry_msgs/msg/Point", x=float(c[b, 0]), y=float(c[b, 1]), z=0.0)]
    color = f.new("std_msgs/msg/ColorRGBA", r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]),
                  a=float(rgba[3]))
    return f.new("visualization_msgs/msg/ImageMarker", header=header_msg(f, ns, frame_id),
                 ns="gates", id=0, type=2, action=0, scale=float(width_px), outline_color=color,
                 points=pts)


# --------------------------------------------------------------------------- state
def state_from_msg(msg: Any) -> tuple[int | None, np.ndarray]:
    """``(stamp_ns or None, T_w_b (4, 4))`` from a state-estimate message.

    Accepts ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``,
    ``TransformStamped``, ``nav_msgs/Odometry`` and any message with a ``pose`` field
    holding a ``geometry_msgs/Pose`` (e.g. ``drone_racing_msgs/DroneState``); the stamp
    comes from ``header.stamp`` when the message has a header, else from a
    ``drone_racing_msgs``-style ``timestamp`` (µs).
    """
    if hasattr(msg, "header"):
        stamp = stamp_ns(msg.header.stamp)
    else:
        stamp = int(msg.timestamp) * 1000 if hasattr(msg, "timestamp") else None
    node = msg
    for _ in range(3):
        if hasattr(node, "position") and hasattr(node, "orientation"):
            return stamp, T_from_pose(node)
        if hasattr(node, "translation") and hasattr(node, "rotation"):
            return stamp, T_from_pose(node)
        if hasattr(node, "pose"):
            node = node.pose
        elif hasattr(node, "transform"):
            node = node.transform
        else:
            break
    raise InputError(f"message type {getattr(msg, '__msgtype__', type(msg).__name__)} carries no "
                     "geometry_msgs/Pose (need PoseStamped, Odometry, TransformStamped or a 'pose' field)")


def states_from_msg(msg: Any, child_frame: str = "base_link") -> list[tuple[int | None, np.ndarray]]:
    """Like :func:`state_from_msg`, also for ``tf2_msgs/TFMessage``: every transform whose
    ``child_frame_id`` is ``child_frame`` (the body), each with its own stamp."""
    if hasattr(msg, "transforms"):
        return [(stamp_ns(tr.header.stamp), T_from_pose(tr.transform)) for tr in msg.transforms
                if tr.child_frame_id == child_frame]
    return [state_from_msg(msg)]
