"""ROS 2 bags without ROS (rosbags): export a TII flight, replay a bag through gatepose.

- :func:`export_bag`: a flight folder (TII format) -> a standard ROS 2 bag (MCAP or
  sqlite3): images (``sensor_msgs/Image`` bgr8 or the JPEG files unchanged as
  ``CompressedImage``), ``CameraInfo``, ``Imu`` from the CSV's accel/gyro columns,
  ``PoseStamped`` for the drone and each gate, ``/tf`` (world -> base_link and
  base_link -> camera) and ``/tf_static`` (base_link -> camera, world -> gate{i}).
- :func:`process_bag`: a bag (directory, ``.mcap`` or ``.db3``) -> the same detector,
  PnP and mapper as the direct pipeline (``logic.py``), written with the message
  definitions embedded to an MCAP file (or bag directory) that Foxglove and
  ``ros2 bag play`` open.
- :func:`read_bag_messages`: deserialised messages of some topics (tests, tools).

Output is atomic: everything is written under a temporary name next to the target
and renamed at the end, so an interrupted run leaves no partial bag.

Topics, types and frames: :data:`~gatepose.ros.topics.TOPICS`, :data:`~gatepose.ros.topics.FRAMES` and ``docs/ros2.md``.
"""

from __future__ import annotations

import logging
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from gatepose.errors import ConfigError, InputError
from gatepose.ros import msgs as M
from gatepose.ros.bag_write import STORAGE_FORMATS, BagOut as _Out, atomic_bag as _atomic_bag, qos_profiles as _qos
from gatepose.ros.topics import FRAMES, TOPICS

__all__ = ["TOPICS", "FRAMES", "STORAGE_FORMATS", "ExportBagResult", "ProcessBagResult", "BagOptions",
           "ExportConfig", "export_bag", "process_bag", "read_bag_messages", "bag_topics", "open_bag", "decode"]

log = logging.getLogger(__name__)

_IMAGE_TYPES = (M.TYPES["image"], M.TYPES["compressed_image"])
_POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped",
               "nav_msgs/msg/Odometry", "geometry_msgs/msg/TransformStamped", "drone_racing_msgs/msg/DroneState")


def _tqdm(total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="img", disable=not enabled, leave=False)


# --------------------------------------------------------------------------- export
@dataclass
class ExportBagResult:
    """What :func:`export_bag` wrote: the bag, its storage format and messages per topic."""

    flight: str
    out: Path
    storage: str
    compressed: bool
    n_rows: int
    n_images: int
    topics: dict = field(default_factory=dict)
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"flight": self.flight, "out": str(self.out), "storage": self.storage,
                "compressed": self.compressed, "n_rows": self.n_rows, "n_images": self.n_images,
                "topics": dict(self.topics), "seconds": round(self.seconds, 3)}

    def summary(self) -> str:
        lines = [f"{self.out}: {self.storage} bag of {self.flight}, {self.n_rows} rows, "
                 f"{self.n_images} images ({'CompressedImage' if self.compressed else 'Image'}) "
                 f"in {self.seconds:.1f} s"]
        lines += [f"  {t:32s} {n:6d}" for t, n in sorted(self.topics.items())]
        return "\n".join(lines)


@dataclass(frozen=True)
class ExportConfig:
    """How :func:`export_bag` writes a flight.

    Attributes:
        storage: ``"mcap"`` or ``"sqlite3"`` (ignored for a ``.mcap``/``.db3`` name).
        compressed: images as ``CompressedImage`` (the JPEG bytes unchanged) instead of
            decoded ``Image`` bgr8.
        state_rate: ``"cam"``: IMU, drone/gate poses and ``/tf`` at the camera rows
            (``*_cam_ts_sync.csv``); ``"500hz"``: from ``*_500hz_freq_sync.csv``, as a
            recorder would see the state stream (images stay at camera rate).
        camera: a :class:`gatepose.camera.Camera` (default: the flight's preset).
        T_b_c: (4, 4) camera in body; default from ``extrinsics`` /
            ``extrinsics_key`` / the flight name (:func:`gatepose.dataset.tii.load_T_b_c`).
        distro: ROS 2 distro whose standard message definitions are embedded.
        time_offset_s: a calibration's camera-MoCap offset (frame t shows the MoCap state at
            ``t + time_offset_s``): the images and their CameraInfo are stamped at
            ``t + time_offset_s``, on the state's clock, so that a reader pairing stamps pairs
            them right. Such a bag needs no offset any more (``bag process`` without one).
    """

    storage: str = "mcap"
    compressed: bool = False
    state_rate: str = "cam"
    camera: Any = None
    T_b_c: Any = None
    extrinsics: str | Path | None = None
    extrinsics_key: str | None = None
    distro: str = "humble"
    time_offset_s: float = 0.0


def export_bag(flight_dir: str | Path, out: str | Path, config: ExportConfig | None = None, *,
               overwrite: bool = False, progress: bool = True) -> ExportBagResult:
    """Write a TII flight folder as a ROS 2 bag.

    Args:
        flight_dir: the flight folder (``.../flight-01a-ellipse``).
        out: bag path: a directory (``config.storage`` picks MCAP or sqlite3), or a single
            ``.mcap`` / ``.db3`` file.
        config: storage, image type, state rate, calibration (:class:`ExportConfig`; None:
            the defaults).
        overwrite: replace an existing output; progress: draw a tqdm bar.

    Rows with a MoCap dropout (``Flight.valid`` False) get no drone pose and no
    world -> base_link transform; rows without an image file get no image. Stamps: the
    CSV's ``timestamp`` (µs) as header stamp and bag time (ns), the images' shifted by
    ``config.time_offset_s``; messages are written in time order.
    """
    import cv2

    from gatepose.dataset.tii import camera_for_flight, gate_poses, load_T_b_c, read_flight

    c = config or ExportConfig()
    storage, compressed, state_rate, T_b_c = c.storage, c.compressed, c.state_rate, c.T_b_c
    t_start = time.perf_counter()
    if state_rate not in ("cam", "500hz"):
        raise ConfigError(f"state_rate must be 'cam' or '500hz', got '{state_rate}'")
    if not (np.isfinite(c.time_offset_s) and abs(c.time_offset_s) <= 1.0):
        raise ConfigError(f"time_offset_s must be a finite offset within 1 s, got {c.time_offset_s}")
    off_ns = int(round(c.time_offset_s * 1e9))
    flight = read_flight(flight_dir, read_labels=False)
    state = flight if state_rate == "cam" else read_flight(flight_dir, csv="500hz", read_labels=False)
    cam = c.camera if c.camera is not None else camera_for_flight(flight.name)
    if T_b_c is None:
        T_b_c = load_T_b_c(c.extrinsics, flight_name=flight.name, key=c.extrinsics_key)
    T_b_c = np.asarray(T_b_c, float)
    ts = M.build_typestore(c.distro)
    f = M.RosbagsFactory(ts)
    table = state.table
    imu_cols = [f"accel_{a}" for a in "xyz"] + [f"gyro_{a}" for a in "xyz"]
    has_imu = table is not None and all(c in table.columns for c in imu_cols)
    imu = table[imu_cols].to_numpy(float) if has_imu else None
    try:
        static_gates = gate_poses(flight, "rigid-body")
    except Exception:  # no valid gate rows: no static gate frames
        static_gates = np.zeros((0, 4, 4))
    W, B, C = FRAMES["world"], FRAMES["body"], FRAMES["camera"]
    img_topic = TOPICS["compressed_image"] if compressed else TOPICS["image"]
    gate_topics = {int(g): TOPICS["gate_pose"].format(i=int(g)) for g in state.gate_ids}
    # one time-ordered stream of (ns, 0 = state row / 1 = image row, row)
    events = sorted([(int(t) * 1000, 0, k) for k, t in enumerate(state.timestamps_us)]
                    + [(int(t) * 1000 + off_ns, 1, k) for k, t in enumerate(flight.timestamps_us)])
    n_img = 0
    with _atomic_bag(Path(out), storage, overwrite) as writer:
        o = _Out(writer, ts)
        o.add(img_topic, M.TYPES["compressed_image" if compressed else "image"])
        o.add(TOPICS["camera_info"], M.TYPES["camera_info"])
        if has_imu:
            o.add(TOPICS["imu"], M.TYPES["imu"])
        o.add(TOPICS["drone_pose"], M.TYPES["pose_stamped"])
        for topic in gate_topics.values():
            o.add(topic, M.TYPES["pose_stamped"])
        o.add(TOPICS["tf"], M.TYPES["tf"])
        o.add(TOPICS["tf_static"], M.TYPES["tf"], _qos(transient_local=True))
        t0 = events[0][0] if events else 0
        statics = [(B, C, T_b_c)] + [
            (W, FRAMES["gate"].format(i=int(g)), static_gates[j])
            for j, g in enumerate(flight.gate_ids) if j < len(static_gates)
            and np.all(np.isfinite(static_gates[j]))]
        o.write(TOPICS["tf_static"], t0, M.tf_msg(f, t0, statics))
        bar = _tqdm(len(flight), f"export {flight.name}", progress)
        try:
            for ns, kind, k in events:
                if kind == 1:  # image row
                    path = flight.image_paths[k] if flight.image_paths else None
                    if path is not None and Path(path).is_file():
                        if compressed:
                            data = Path(path).read_bytes()
                            fmt = "png" if Path(path).suffix.lower() == ".png" else "jpeg"
                            o.write(img_topic, ns, M.compressed_image_msg(f, data, ns, C, fmt))
                        else:
                            img = cv2.imread(str(path), cv2.IMREAD_COLOR)
                            if img is None:
                                raise InputError(f"{path}: cannot read image")
                            o.write(img_topic, ns, M.image_msg(f, img, ns, C))
                        o.write(TOPICS["camera_info"], ns, M.camera_info_msg(f, cam, ns, C))
                        n_img += 1
                    bar.update(1)
                    continue
                if has_imu and np.all(np.isfinite(imu[k])):
                    o.write(TOPICS["imu"], ns, M.imu_msg(f, ns, B, imu[k, :3], imu[k, 3:]))
                T_w_b = state.T_w_b[k]
                tfs = [(B, C, T_b_c)]
                if state.valid[k] and np.all(np.isfinite(T_w_b)):
                    o.write(TOPICS["drone_pose"], ns, M.pose_stamped_msg(f, ns, W, T_w_b))
                    tfs.insert(0, (W, B, T_w_b))
                o.write(TOPICS["tf"], ns, M.tf_msg(f, ns, tfs))
                for j, g in enumerate(state.gate_ids):
                    T_w_g = state.T_w_g_rigid[k, j]
                    if np.all(np.isfinite(T_w_g)):
                        o.write(gate_topics[int(g)], ns, M.pose_stamped_msg(f, ns, W, T_w_g))
        finally:
            bar.close()
        counts = dict(o.counts)
    return ExportBagResult(flight.name, Path(out), "mcap" if Path(out).suffix == ".mcap" else
                           "sqlite3" if Path(out).suffix == ".db3" else storage, compressed,
                           len(flight), n_img, counts, time.perf_counter() - t_start)


# --------------------------------------------------------------------------- reading
@contextmanager
def open_bag(bag: str | Path, msg_dirs: Iterable[str | Path] = (), distro: str = "humble"):
    """Open a bag (directory, ``.mcap`` or ``.db3``) -> ``(reader, typestore)``.

    The typestore knows the distro's types, gatepose's bundled definitions, the
    ``.msg`` folders in ``msg_dirs`` and the bag's own embedded definitions.
    """
    M._rosbags()
    from rosbags.rosbag2 import Reader

    bag = Path(bag)
    if not bag.exists():
        raise InputError(f"{bag}: bag not found")
    try:
        reader = Reader(bag)
        reader.open()
    except Exception as e:
        raise InputError(f"{bag}: cannot open as a ROS 2 bag ({e})") from None
    try:
        yield reader, M.build_typestore(distro, msg_dirs, reader.connections)
    finally:
        reader.close()


def bag_topics(reader: Any) -> dict[str, tuple[str, int]]:
    """``{topic: (msgtype, message count)}`` of an open reader; types as ``pkg/msg/Name``
    (a ROS 1-style ``pkg/Name`` is normalised, :func:`gatepose.ros.msgs.normalize_msgtype`)."""
    return {t: (M.normalize_msgtype(info.msgtype) if info.msgtype else "?", info.msgcount)
            for t, info in sorted(reader.topics.items())}


def decode(bag: str | Path, ts: Any, conn: Any, raw: bytes | memoryview) -> Any:
    """Deserialise one CDR message of connection ``conn``; InputError in one line (topic, type,
    what to pass) when its type is unknown or the bytes do not match its definition."""
    typ = M.normalize_msgtype(conn.msgtype)
    if typ not in ts.types:
        raise InputError(f"{bag}: topic {conn.topic}: unknown message type {typ} (defined neither in the "
                         "bag nor in the bundled or standard packages): pass its package's .msg folder "
                         "with --msg-dir")
    try:
        return ts.deserialize_cdr(raw, typ)
    except Exception as e:  # rosbags raises SerdeError, struct.error, IndexError, ... on a mismatch
        why = (str(e).splitlines() or [type(e).__name__])[0][:120]
        raise InputError(f"{bag}: topic {conn.topic}: cannot decode {typ} ({type(e).__name__}: {why}): the "
                         "bag was recorded with other definitions of it; pass the package's .msg folder "
                         "with --msg-dir") from None


def _listing(bag: Path, reader: Any) -> str:
    items = [f"{t} ({typ}, {n} msgs)" for t, (typ, n) in bag_topics(reader).items()]
    return ", ".join(items) if items else "no topics"


def _pick_topic(bag: Path, reader: Any, wanted: str | None, default: str, types: Sequence[str],
                what: str, option: str) -> str:
    topics = bag_topics(reader)
    if wanted:
        if wanted not in topics:
            raise InputError(f"{bag}: no topic '{wanted}' ({what}); the bag has: {_listing(bag, reader)}")
        return wanted
    if default in topics:
        return default
    cands = [t for t, (typ, _) in topics.items() if typ in types]
    if len(cands) == 1:
        return cands[0]
    how = f"several ({', '.join(cands)})" if cands else "none"
    raise InputError(f"{bag}: no {what} topic '{default}' and {how} of type "
                     f"{'/'.join(types)}: pick one with {option}; the bag has: {_listing(bag, reader)}")


def read_bag_messages(bag: str | Path, topics: Sequence[str] | None = None,
                      msg_dirs: Iterable[str | Path] = (), distro: str = "humble") -> list[tuple]:
    """``(topic, bag time ns, message)`` of ``topics`` (all when None), in bag order."""
    with open_bag(bag, msg_dirs, distro) as (reader, ts):
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        if topics is not None:
            missing = [t for t in topics if t not in {c.topic for c in conns}]
            if missing:
                raise InputError(f"{bag}: no topic '{missing[0]}'; the bag has: {_listing(Path(bag), reader)}")
        return [(c.topic, t, decode(bag, ts, c, raw)) for c, t, raw in reader.messages(connections=conns)]


# --------------------------------------------------------------------------- process
@dataclass
class ProcessBagResult:
    """What :func:`process_bag` did: inputs, counts, output topics, the final map."""

    bag: Path
    out: Path
    image_topic: str
    pose_topic: str
    n_images: int
    n_detections: int
    n_poses_ok: int
    n_map_updates: int
    n_unsynced: int
    final_map: list = field(default_factory=list)
    topics: dict = field(default_factory=dict)
    seconds: float = 0.0
    n_bad_images: int = 0  # images that could not be decoded: skipped, one warning each

    def to_dict(self) -> dict:
        return {"bag": str(self.bag), "out": str(self.out), "image_topic": self.image_topic,
                "pose_topic": self.pose_topic, "n_images": self.n_images,
                "n_detections": self.n_detections, "n_poses_ok": self.n_poses_ok,
                "n_map_updates": self.n_map_updates, "n_unsynced": self.n_unsynced,
                "n_bad_images": self.n_bad_images,
                "final_map": [{"T_w_g": g.T_w_g.tolist(), "hits": g.hits} for g in self.final_map],
                "topics": dict(self.topics), "seconds": round(self.seconds, 3),
                "images_per_s": round(self.n_images / self.seconds, 2) if self.seconds > 0 else None}

    def summary(self) -> str:
        fps = self.n_images / self.seconds if self.seconds > 0 else float("nan")
        lines = [f"{self.out}: {self.n_images} images from {self.image_topic} "
                 f"({fps:.1f} img/s), {self.n_detections} detections, {self.n_poses_ok} PnP poses, "
                 f"{self.n_map_updates} map updates ({self.n_unsynced} images without a state "
                 f"on {self.pose_topic}), {len(self.final_map)} map gates"
                 + (f"; {self.n_bad_images} undecodable images skipped" if self.n_bad_images else "")]
        for i, g in enumerate(self.final_map):
            x, y, z = g.T_w_g[:3, 3]
            lines.append(f"  gate {i}: ({x:+.2f}, {y:+.2f}, {z:+.2f}) m, {g.hits} hits")
        return "\n".join(lines)


def _camera_from_info(msg: Any):
    from gatepose.camera import Camera

    K = np.asarray(msg.k, float).reshape(3, 3)
    d = np.asarray(msg.d, float).reshape(-1)
    if d.size < 5:
        d = np.concatenate([d, np.zeros(5 - d.size)])
    return Camera(K, d[:5], int(msg.width), int(msg.height), name="camera_info")


def _static_T_b_c(messages: Iterable[Any], body: str, camera_frame: str) -> np.ndarray | None:
    for msg in messages:
        for tr in msg.transforms:
            if tr.header.frame_id == body and tr.child_frame_id == camera_frame:
                return M.T_from_pose(tr.transform)
    return None


@dataclass(frozen=True)
class BagOptions:
    """Where :func:`process_bag` reads its inputs and how it writes, besides the pipeline settings.

    Attributes:
        image_topic: ``sensor_msgs/Image`` or ``CompressedImage`` topic; default
            ``/camera/image_raw``, ``.../compressed`` or the only image topic.
        pose_topic: state estimate ``T_w_b`` (``PoseStamped``, ``Odometry``, ... or any
            message with a ``pose``; or ``/tf``: its ``world -> base_link`` transforms);
            default ``/drone/pose`` or the only pose topic.
        sync: :class:`gatepose.ros.logic.SyncConfig` (image <-> state matching).
        msg_dirs: ``.msg`` folders to register (e.g. the real ``drone_racing_msgs``).
        distro: ROS 2 distro of the standard message definitions.
        camera: calibration; default from the bag's ``/camera/camera_info``, else the
            preset named by ``extrinsics_key`` / the bag's name.
        T_b_c: (4, 4); default from ``extrinsics`` / ``extrinsics_key``, else the bag's
            ``/tf_static`` body -> image frame transform, else the bag name's key.
        gate_side_m: inner gate side (None: the thesis' 1.524 m).
        copy_inputs: also copy the image and pose topics, and ``/tf``, ``/tf_static``,
            ``/camera/camera_info`` when the bag has them, into the output (a complete scene
            for Foxglove).
        overwrite: replace an existing output.
        max_frames: stop after this many images.
    """

    image_topic: str | None = None
    pose_topic: str | None = None
    sync: Any = None
    msg_dirs: tuple = ()
    distro: str = "humble"
    camera: Any = None
    T_b_c: Any = None
    extrinsics: str | Path | None = None
    extrinsics_key: str | None = None
    gate_side_m: float | None = None
    copy_inputs: bool = False
    overwrite: bool = False
    max_frames: int | None = None


@dataclass
class _BagInputs:
    """The topics, calibration and extrinsics :func:`process_bag` settled on."""

    image_topic: str
    pose_topic: str
    camera: Any
    T_b_c: np.ndarray
    n_images: int
    connections: dict
    bag: Path = Path()


def process_bag(bag: str | Path, model: Any, out: str | Path, config: Any = None, *,
                options: BagOptions | None = None, progress: bool = True) -> ProcessBagResult:
    """Replay a bag through the detector, PnP and mapper; write the results to ``out``.

    Args:
        bag: input bag (directory, ``.mcap`` or ``.db3``).
        model: detector model file (ONNX / OpenVINO) for ``GateDetector``, or an object with
            ``detect(image) -> list[Detection]`` (tests).
        out: output ``.mcap`` file (or a bag directory).
        config: a :class:`gatepose.runtime.config.PipelineConfig` (detector, refinement, PnP,
            mapper; None: the defaults).
        options: :class:`BagOptions` (topics, sync, calibration, extrinsics, outputs).

    Output topics (``TOPICS``): ``/gatepose/detections`` (Detection2DArray),
    ``/gatepose/gate_poses`` (gatepose_msgs/GatePoseList), ``/gatepose/image_markers``
    (visualization_msgs/ImageMarker: the corner quads, for image overlays), and after each image with a
    state: ``/gatepose/map`` (PoseArray), ``/gatepose/gate_map`` (GateMap, with hits),
    ``/gatepose/map_markers`` (MarkerArray).

    Raises:
        InputError: missing bag / topic (the message lists the bag's topics).
    """
    from gatepose.ros.logic import DetectorLogic, MapperLogic, gate_model_from_side
    from gatepose.runtime.config import PipelineConfig

    config = config or PipelineConfig()
    opt = options or BagOptions()
    t_start = time.perf_counter()
    bag, out = Path(bag), Path(out)
    gate_model = gate_model_from_side(opt.gate_side_m)
    with open_bag(bag, opt.msg_dirs, opt.distro) as (reader, ts):
        src = _bag_inputs(bag, reader, ts, opt)
        if not hasattr(model, "detect") and not Path(model).exists():
            raise InputError(f"{model}: model file not found")
        dlogic = DetectorLogic.from_config(model, src.camera, config, gate_model)
        mlogic = MapperLogic(config.mapper.make(), src.T_b_c, opt.sync)
        with _atomic_bag(out, "mcap", opt.overwrite) as writer:
            o = _Out(writer, ts)
            n_img, n_det, n_ok, n_bad = _replay(reader, o, src, dlogic, mlogic, gate_model, opt,
                                                _tqdm(src.n_images, f"process {bag.name}", progress))
            counts = dict(o.counts)
    return ProcessBagResult(bag, out, src.image_topic, src.pose_topic, n_img, n_det, n_ok, mlogic.n_updates,
                            mlogic.n_unsynced, mlogic.gates, counts, time.perf_counter() - t_start,
                            n_bad_images=n_bad)


def _first_msgs(bag: Path, reader: Any, ts: Any, topic: str, n: int = 1) -> list:
    cs = [c for c in reader.connections if c.topic == topic]
    got = []
    for c, _, raw in reader.messages(connections=cs):
        got.append(decode(bag, ts, c, raw))
        if len(got) >= n:
            break
    return got


def _bag_inputs(bag: Path, reader: Any, ts: Any, opt: BagOptions) -> _BagInputs:
    """Image and pose topics, camera and ``T_b_c`` of a bag (explicit options first)."""
    from gatepose.dataset.tii import camera_for_flight, extrinsics_key_for, load_T_b_c

    topics = bag_topics(reader)
    img_t = _pick_topic(bag, reader, opt.image_topic,
                        TOPICS["image"] if TOPICS["image"] in topics else TOPICS["compressed_image"],
                        _IMAGE_TYPES, "image", "--image-topic")
    pose_t = _pick_topic(bag, reader, opt.pose_topic, TOPICS["drone_pose"], _POSE_TYPES, "pose", "--pose-topic")
    img_type = topics[img_t][0]
    if img_type not in _IMAGE_TYPES:
        raise InputError(f"{bag}: topic '{img_t}' is {img_type}, not an image ({' or '.join(_IMAGE_TYPES)})")
    conns = {c.topic: c for c in reader.connections}
    first_pose = _first_msgs(bag, reader, ts, pose_t)
    if first_pose:  # a wrong pose topic fails here, before any output is written
        M.states_from_msg(first_pose[0], FRAMES["body"])
    name_hint = bag.stem.replace("ros2bag_", "")
    camera = opt.camera  # explicit > CameraInfo in the bag > the flight name's preset
    if camera is None:
        info = _first_msgs(bag, reader, ts, TOPICS["camera_info"]) if TOPICS["camera_info"] in conns else []
        camera = _camera_from_info(info[0]) if info else camera_for_flight(name_hint)
    first_img = _first_msgs(bag, reader, ts, img_t)
    cam_frame = first_img[0].header.frame_id if first_img else FRAMES["camera"]
    # T_b_c: explicit > extrinsics file/key > /tf_static body -> camera > the name's key
    T_b_c = opt.T_b_c
    if T_b_c is None and (opt.extrinsics is not None or opt.extrinsics_key is not None):
        T_b_c = load_T_b_c(opt.extrinsics, flight_name=name_hint if opt.extrinsics_key is None else None,
                           key=opt.extrinsics_key)
    if T_b_c is None and TOPICS["tf_static"] in conns:
        T_b_c = _static_T_b_c(_first_msgs(bag, reader, ts, TOPICS["tf_static"], 10), FRAMES["body"], cam_frame)
    if T_b_c is None:
        extrinsics_key_for(name_hint)  # ConfigError naming --extrinsics-key when unknown
        T_b_c = load_T_b_c(None, flight_name=name_hint)
    n_images = topics[img_t][1] if opt.max_frames is None else min(topics[img_t][1], opt.max_frames)
    return _BagInputs(img_t, pose_t, camera, T_b_c, n_images, conns, bag)


def _copy_connections(writer: Any, ts: Any, o: _Out, src: _BagInputs, opt: BagOptions) -> list[str]:
    """With ``copy_inputs``: output connections for the input topics copied as they are."""
    if not opt.copy_inputs:
        return []
    conns = src.connections
    copy_topics = [src.image_topic, src.pose_topic] + [TOPICS[k] for k in ("tf", "tf_static", "camera_info")
                                                       if TOPICS[k] in conns]
    for t in copy_topics:
        c = conns[t]
        typ = M.normalize_msgtype(c.msgtype)  # a ROS 1-style name would not open in Foxglove
        o.conns[t] = writer.add_connection(
            t, typ, msgdef=(c.msgdef.data or None) if typ == c.msgtype else None,
            rihs01=(c.digest or None) if typ == c.msgtype else None, typestore=ts,
            offered_qos_profiles=list(getattr(c.ext, "offered_qos_profiles", []) or []))
        o.counts[t] = 0
    return copy_topics


def _replay(reader: Any, o: _Out, src: _BagInputs, dlogic: Any, mlogic: Any, gate_model: Any,
            opt: BagOptions, bar: Any) -> tuple[int, int, int, int]:
    """Write every image's detections and every map update; ``(images, detections, accepted
    poses, undecodable images)``. An image that cannot be decoded is skipped with a warning.
    Messages are decoded and written with ``o``'s typestore."""
    ts = o.ts
    f = M.RosbagsFactory(ts)
    for key in ("detections", "gate_poses", "image_markers", "map", "gate_map", "markers"):
        o.add(TOPICS[key], M.TYPES["pose_array" if key == "map" else key])
    copy_topics = _copy_connections(o.writer, ts, o, src, opt)
    wanted = {src.image_topic, src.pose_topic} | set(copy_topics)
    corners_g, W = gate_model.inner_corners(), FRAMES["world"]
    img_t, pose_t = src.image_topic, src.pose_topic
    n_img = n_det = n_ok = n_bad = 0

    def emit(updates: list) -> None:
        for u in updates:
            gates = list(u.gates)
            o.write(TOPICS["map"], u.stamp_ns, M.pose_array_msg(f, u.stamp_ns, W, gates))
            o.write(TOPICS["gate_map"], u.stamp_ns, M.gate_map_msg(f, u.stamp_ns, W, gates))
            o.write(TOPICS["markers"], u.stamp_ns, M.marker_array_msg(f, u.stamp_ns, W, gates, corners_g))

    try:
        for c, t_ns, raw in reader.messages(connections=[c for c in reader.connections if c.topic in wanted]):
            if opt.copy_inputs:
                o.write_raw(c.topic, t_ns, raw)
                if c.topic not in (img_t, pose_t):
                    continue
            msg = decode(src.bag, ts, c, raw)
            if c.topic == pose_t:
                for stamp, T_w_b in M.states_from_msg(msg, FRAMES["body"]):
                    emit(mlogic.add_state(stamp if stamp is not None else t_ns, T_w_b))
                continue
            if opt.max_frames is not None and n_img >= opt.max_frames:
                continue
            stamp = M.stamp_ns(msg.header.stamp) if hasattr(msg, "header") else t_ns
            try:
                image = M.image_from_msg(msg)
            except InputError as e:  # one bad frame does not end the replay
                n_bad += 1
                log.warning("%s at %d ns: %s; frame skipped", img_t, stamp, e)
                bar.update(1)
                continue
            frame = dlogic.process(image, stamp)
            fid = msg.header.frame_id or FRAMES["camera"]
            o.write(TOPICS["detections"], stamp, M.detection_array_msg(f, stamp, fid, frame.detections, frame.poses))
            o.write(TOPICS["gate_poses"], stamp,
                    M.gate_pose_list_msg(f, stamp, fid, frame.detections, frame.poses, frame.image_size))
            o.write(TOPICS["image_markers"], stamp, M.image_marker_msg(f, stamp, fid, frame.detections))
            n_img, n_det = n_img + 1, n_det + len(frame)
            n_ok += sum(1 for p in frame.poses if p.ok)
            emit(mlogic.add_detections(frame))
            bar.update(1)
        emit(mlogic.flush())
    finally:
        bar.close()
    return n_img, n_det, n_ok, n_bad
