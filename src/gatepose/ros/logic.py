"""The onboard nodes' logic (thesis 4.5, and the localiser) as plain Python, without ROS.

- :class:`DetectorLogic`: (image, stamp) -> :class:`FrameDetections` (the gate
  detections of one image with their PnP poses in the camera frame), with the runtime
  pieces the direct pipeline uses: ``GateDetector`` -> optional ``refine_detection``
  -> ``estimate_gate_pose``.
- :class:`MapperLogic`: detections + a state estimate ``T_w_b`` stream -> map updates,
  time-synchronised (exact stamp, interpolation between two states, or the nearest
  state, each within a tolerance), then ``T_w_c = T_w_b @ T_b_c`` and ``mapper.update``.
- :class:`LocalizerLogic`: IMU + detections on a known gate map -> body poses (the ESKF
  of :mod:`gatepose.localization`).

The rclpy nodes (``nodes.py``) and the bag replay (``bags.py``) only convert messages
and call these classes, so the same code runs live, on bags and in tests.

Stamps are integer nanoseconds (ROS time); poses ``T_a_b`` (4, 4) per ``docs/frames.md``.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gatepose.camera import Camera
from gatepose.containers import Detection, GatePose, MapGate
from gatepose.errors import ConfigError, InputError
from gatepose.gate import GateModel
from gatepose.runtime.config import DetectorConfig, PipelineConfig
from gatepose.runtime.pipeline import REFINE_MODES

__all__ = ["FrameDetections", "DetectorLogic", "SyncConfig", "MapUpdate", "MapperLogic", "LocalizerLogic", "LocalizedPose",
           "REFINE_MODES", "SYNC_MODES"]

SYNC_MODES = ("interpolate", "nearest")


@dataclass(frozen=True)
class FrameDetections:
    """The gates found in one image.

    ``stamp_ns``: the image stamp (ns); ``detections``: one :class:`Detection` per gate
    (pixels of the full image); ``poses``: one :class:`GatePose` per detection
    (``T_c_g`` in the camera frame, or rejected); ``image_size``: (width, height) px.
    """

    stamp_ns: int
    detections: tuple
    poses: tuple
    image_size: tuple = (640, 480)

    def __post_init__(self) -> None:
        object.__setattr__(self, "stamp_ns", int(self.stamp_ns))
        object.__setattr__(self, "detections", tuple(self.detections))
        object.__setattr__(self, "poses", tuple(self.poses))
        if len(self.detections) != len(self.poses):
            raise ValueError("FrameDetections needs one pose per detection")

    def __len__(self) -> int:
        return len(self.detections)


class DetectorLogic:
    """Image -> gate detections with PnP poses; the detector node without ROS.

    The detection, refinement and PnP steps are :meth:`FramePipeline.estimate_poses
    <gatepose.runtime.pipeline.FramePipeline.estimate_poses>` (no mapper), so results
    equal the direct pipeline's for the same image.

    Args:
        detector: anything with ``detect(image_bgr) -> list[Detection]`` (a
            :class:`gatepose.runtime.detector.GateDetector`).
        camera: calibration of the images (their size must match).
        gate_model: gate geometry for PnP (default ``GateModel()``, thesis' 1.524 m).
        refine: ``"none"`` or ``"edge"`` (:func:`gatepose.runtime.refine.refine_detection`).
        kpt_conf: a corner counts as visible for PnP when its confidence is >= this.
        pnp_config: optional :class:`gatepose.pose.PnPConfig`.
    """

    def __init__(self, detector: Any, camera: Camera, gate_model: GateModel | None = None,
                 refine: Any = "none", kpt_conf: float = DetectorConfig.kpt_conf, pnp_config: Any = None):
        from gatepose.runtime.pipeline import FramePipeline

        if isinstance(refine, str) and refine not in REFINE_MODES:
            raise ConfigError(f"refine must be one of {list(REFINE_MODES)}, got '{refine}'")
        self.detector = detector
        self.camera = camera
        self.gate_model = gate_model or GateModel()
        # T_b_c is unused without a mapper: the identity keeps FramePipeline's check happy
        self._pipeline = FramePipeline(detector, camera, self.gate_model, np.eye(4), mapper=None,
                                       refine=refine, kpt_conf=kpt_conf, pnp_config=pnp_config)
        self.refine = self._pipeline.refine

    @classmethod
    def from_config(cls, model: Any, camera: Camera, config: PipelineConfig | None = None,
                    gate_model: GateModel | None = None) -> "DetectorLogic":
        """``config``'s detector (a ``GateDetector`` on the model file ``model``, or ``model``
        itself when it has ``detect``), refinement and PnP settings."""
        from gatepose.runtime.pipeline import FramePipeline

        config = config or PipelineConfig()
        det = model if hasattr(model, "detect") else config.detector.make_detector(model)
        logic = cls(det, camera, gate_model, kpt_conf=config.detector.kpt_conf, pnp_config=config.pnp)
        # the pipeline of the config, so the crop refiner runs on config.detector.threads too
        logic._pipeline = FramePipeline.from_config(config, camera, logic.gate_model, np.eye(4),
                                                    detector=det, mapper=False)
        logic.refine = logic._pipeline.refine
        return logic

    @classmethod
    def from_model(cls, model: str | Path, camera: Camera, *, backend: str | None = None,
                   imgsz: int | None = None, conf: float = DetectorConfig.conf, iou: float = DetectorConfig.iou,
                   threads: int = DetectorConfig.threads, **kwargs) -> "DetectorLogic":
        """Load a ``GateDetector`` (ONNX / OpenVINO model file) and wrap it (kwargs: see class)."""
        det = DetectorConfig(conf=conf, iou=iou, imgsz=imgsz, backend=backend, threads=threads).make_detector(model)
        return cls(det, camera, **kwargs)

    def estimate(self, image_bgr: np.ndarray) -> tuple[list[Detection], list[GatePose]]:
        """Detections of one (H, W, 3) BGR image and one PnP pose (camera frame) per detection."""
        return self._pipeline.estimate_poses(self.detector.detect(image_bgr), image_bgr)

    def process(self, image_bgr: np.ndarray, stamp_ns: int) -> FrameDetections:
        """One image (H, W, 3) BGR uint8 stamped ``stamp_ns`` -> :class:`FrameDetections`.

        Raises:
            InputError: the image size differs from the camera calibration's.
        """
        img = np.asarray(image_bgr)
        h, w = img.shape[:2]
        if (w, h) != (self.camera.width, self.camera.height):
            raise InputError(f"image is {w}x{h} but the camera calibration is "
                             f"{self.camera.width}x{self.camera.height}: pass the matching calibration")
        dets, poses = self.estimate(img)
        return FrameDetections(stamp_ns, dets, poses, (w, h))


@dataclass(frozen=True)
class SyncConfig:
    """How a detection (image stamp) is matched to the state estimate.

    ``mode="interpolate"``: the pose between the two states around the image stamp
    (linear translation, SLERP rotation) when both lie within ``tolerance_s``; otherwise
    the nearest state within ``tolerance_s``. ``mode="nearest"``: the nearest state
    within ``tolerance_s``. An exact stamp match is used as is. A detection newer than
    every state waits for the next state, at most ``max_wait_s`` (in stamp time); states
    older than ``buffer_s`` behind the newest stamp are forgotten. Detections without a
    state within tolerance are dropped (counted in ``MapperLogic.n_unsynced``).
    ``time_offset_s`` (a calibration's): the image at stamp t takes the state at t + offset.
    """

    mode: str = "interpolate"
    tolerance_s: float = 0.02  # 2.4 frames at 120 Hz; MoCap streams at 100+ Hz
    max_wait_s: float = 0.25
    buffer_s: float = 5.0
    time_offset_s: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in SYNC_MODES:
            raise ConfigError(f"sync mode must be one of {list(SYNC_MODES)}, got '{self.mode}'")
        if not (self.tolerance_s >= 0 and self.max_wait_s >= 0 and self.buffer_s > 0):
            raise ConfigError("sync tolerance_s, max_wait_s must be >= 0 and buffer_s > 0")


@dataclass(frozen=True)
class MapUpdate:
    """The map after folding in one image: its stamp, the camera pose ``T_w_c`` (4, 4)
    used, how many accepted gate poses it had, and the map gates (world frame)."""

    stamp_ns: int
    T_w_c: np.ndarray
    n_poses: int
    gates: tuple = field(default_factory=tuple)


class MapperLogic:
    """Detections + state estimate -> track map; the mapper node without ROS.

    Feed both streams in any interleaving: :meth:`add_state` (``T_w_b`` at a stamp) and
    :meth:`add_detections` (a :class:`FrameDetections`); each returns the map updates it
    made possible, in image-stamp order. :meth:`flush` resolves what still waits (end of
    a bag).

    Args:
        mapper: a :class:`gatepose.mapping.base.Mapper` (``update(T_w_c, poses)``, ``gates``).
        T_b_c: (4, 4) camera pose in the body frame.
        sync: :class:`SyncConfig`.
    """

    def __init__(self, mapper: Any, T_b_c: np.ndarray, sync: SyncConfig | None = None):
        T_b_c = np.asarray(T_b_c, dtype=float)
        if T_b_c.shape != (4, 4) or not np.all(np.isfinite(T_b_c)):
            raise ConfigError("T_b_c must be a finite 4x4 transform")
        self.mapper = mapper
        self.T_b_c = T_b_c
        self.sync = sync or SyncConfig()
        self._t: list[int] = []          # state stamps, sorted
        self._T: list[np.ndarray] = []   # T_w_b per stamp
        self._pending: list[FrameDetections] = []
        self._newest = -(2**62)
        self.n_states = 0
        self.n_frames = 0
        self.n_updates = 0
        self.n_unsynced = 0

    @classmethod
    def from_kind(cls, kind: str, T_b_c: np.ndarray, sync: SyncConfig | None = None,
                  **mapper_kwargs) -> "MapperLogic":
        """With a fresh mapper by name (``"paper"`` or ``"track"``, kwargs to its constructor)."""
        from gatepose.mapping import make_mapper

        return cls(make_mapper(kind, **mapper_kwargs), T_b_c, sync)

    # ------------------------------------------------------------------ input
    def add_state(self, stamp_ns: int, T_w_b: np.ndarray) -> list[MapUpdate]:
        """A state estimate ``T_w_b`` (4, 4) at ``stamp_ns``; non-finite poses are ignored."""
        T = np.asarray(T_w_b, dtype=float)
        stamp_ns = int(stamp_ns)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            return []
        i = bisect.bisect_left(self._t, stamp_ns)
        if i < len(self._t) and self._t[i] == stamp_ns:
            self._T[i] = T
        else:
            self._t.insert(i, stamp_ns)
            self._T.insert(i, T)
        self.n_states += 1
        self._newest = max(self._newest, stamp_ns)
        return self._drain(final=False)

    def add_detections(self, frame: FrameDetections) -> list[MapUpdate]:
        """One image's detections (their poses in the camera frame)."""
        i = bisect.bisect_right([f.stamp_ns for f in self._pending], frame.stamp_ns)
        self._pending.insert(i, frame)
        self.n_frames += 1
        self._newest = max(self._newest, frame.stamp_ns)
        return self._drain(final=False)

    def flush(self) -> list[MapUpdate]:
        """Resolve every waiting detection with the states there are (end of the stream)."""
        return self._drain(final=True)

    @property
    def gates(self) -> list[MapGate]:
        """The current map (world frame)."""
        return list(self.mapper.gates)

    @property
    def n_pending(self) -> int:
        return len(self._pending)

    # ------------------------------------------------------------------ sync
    def state_at(self, stamp_ns: int, final: bool = True) -> np.ndarray | None | str:
        """``T_w_b`` (4, 4) synchronised to ``stamp_ns``, None if none within tolerance,
        or ``"wait"`` when a later state could still arrive (only with ``final=False``)."""
        t = int(stamp_ns)
        S = self._t
        i = bisect.bisect_left(S, t)
        if i < len(S) and S[i] == t:
            return self._T[i]
        tol = int(round(self.sync.tolerance_s * 1e9))
        has_next = i < len(S)
        if not has_next and not final:
            return "wait"
        prev = i - 1 if i > 0 else None
        nxt = i if has_next else None
        if (self.sync.mode == "interpolate" and prev is not None and nxt is not None
                and t - S[prev] <= tol and S[nxt] - t <= tol):
            from gatepose.geometry import interpolate_poses

            T, _ = interpolate_poses(np.array([t], float), np.array([S[prev], S[nxt]], float),
                                     np.stack([self._T[prev], self._T[nxt]]))
            return T[0]
        best = None
        for j in (prev, nxt):
            if j is not None and abs(S[j] - t) <= tol and (best is None or abs(S[j] - t) < abs(S[best] - t)):
                best = j
        return None if best is None else self._T[best]

    def _drain(self, final: bool) -> list[MapUpdate]:
        out: list[MapUpdate] = []
        wait_ns = int(round(self.sync.max_wait_s * 1e9))
        while self._pending:
            frame = self._pending[0]
            expired = final or (self._newest - frame.stamp_ns) > wait_ns
            T_w_b = self.state_at(frame.stamp_ns + int(round(self.sync.time_offset_s * 1e9)), final=expired)
            if isinstance(T_w_b, str):  # wait for a later state
                break
            self._pending.pop(0)
            if T_w_b is None:
                # as `gatepose map` (map_flight) does for a row without a valid state:
                # the image is left out of the map entirely
                self.n_unsynced += 1
                continue
            out.append(self._update(frame, T_w_b))
        self._trim()
        return out

    def _update(self, frame: FrameDetections, T_w_b: np.ndarray) -> MapUpdate:
        T_w_c = T_w_b @ self.T_b_c
        poses = list(frame.poses)
        self.mapper.update(T_w_c, poses)
        self.n_updates += 1
        return MapUpdate(frame.stamp_ns, T_w_c, sum(1 for p in poses if p.ok), tuple(self.mapper.gates))

    def _trim(self) -> None:
        horizon = self._newest - int(round(self.sync.buffer_s * 1e9))
        if self._pending:
            horizon = min(horizon, self._pending[0].stamp_ns - int(round(self.sync.tolerance_s * 1e9)))
        k = bisect.bisect_left(self._t, horizon)
        if k > 1:  # keep one state before the horizon for interpolation
            del self._t[: k - 1]
            del self._T[: k - 1]


def gate_model_from_side(inner_side_m: float | None) -> GateModel:
    """``GateModel()`` or one with another inner side (m)."""
    import dataclasses

    return GateModel() if inner_side_m is None else dataclasses.replace(GateModel(), inner_side=float(inner_side_m))


# --------------------------------------------------------------------------- localizer
@dataclass(frozen=True)
class LocalizedPose:
    """The localiser's state after one image: ``stamp_ns``, ``T_w_b`` (4, 4), velocity
    ``v_w`` (3,) m/s, position sigma ``sigma_m`` (3,) and the frame's
    :class:`~gatepose.localization.localizer.FrameReport`."""

    stamp_ns: int
    T_w_b: np.ndarray
    v_w: np.ndarray
    sigma_m: np.ndarray
    report: Any = None


class LocalizerLogic:
    """The localizer node's logic: IMU samples and gate detections in, body poses out.

    The first state message (``set_start``: e.g. the MoCap pose on the start pad)
    initialises the filter; afterwards only the IMU and the detections drive it (a
    :class:`~gatepose.localization.localizer.GateLocalizer` on a known map). Stamps are
    integer ns; the filter runs in seconds since the first one.
    """

    def __init__(self, gate_map: Any, camera: Camera, T_b_c: np.ndarray, gate_model: GateModel | None = None,
                 config: Any = None):
        from gatepose.localization.localizer import GateLocalizer, LocalizerConfig

        self.localizer = GateLocalizer(gate_map, camera, T_b_c, gate_model, config or LocalizerConfig())
        self._t0: int | None = None

    @property
    def started(self) -> bool:
        return self.localizer.initialized

    def _s(self, stamp_ns: int) -> float:
        if self._t0 is None:
            self._t0 = int(stamp_ns)
        return (int(stamp_ns) - self._t0) * 1e-9

    def set_start(self, stamp_ns: int, T_w_b: np.ndarray, v_w: np.ndarray | None = None) -> bool:
        """Initialise from a pose (4, 4) (and velocity (3,)) once; later calls are ignored."""
        if self.started or not np.all(np.isfinite(T_w_b)):
            return False
        self.localizer.initialize(self._s(stamp_ns), T_w_b, v_w)
        return True

    def add_imu(self, stamp_ns: int, accel_b: np.ndarray, gyro_b: np.ndarray) -> None:
        """One IMU sample: specific force (3,) m/s^2, rate (3,) rad/s, body FLU."""
        self.localizer.add_imu(self._s(stamp_ns), accel_b, gyro_b)

    def add_detections(self, frame: FrameDetections) -> LocalizedPose | None:
        """Update with one image's detections; the pose at its stamp (None before the start)."""
        if not self.started:
            return None
        loc = self.localizer
        rep = loc.update(self._s(frame.stamp_ns), list(frame.detections))
        P = loc.ekf.P
        return LocalizedPose(int(frame.stamp_ns), loc.T_w_b, loc.ekf.v.copy(), np.sqrt(np.diag(P)[:3]), rep)
