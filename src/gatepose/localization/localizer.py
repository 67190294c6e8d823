"""The online localiser: IMU samples and gate detections in, the drone's pose out.

:class:`GateLocalizer` wraps the :class:`~gatepose.localization.eskf.Eskf` with what a
frame needs: where each map gate should appear (the prediction), the matching of the
detections to those gates (:mod:`gatepose.localization.matching`, gate symmetry
included), the recovery of gates the detector missed (a detection made of the predicted
corners, refined by the crop model centred on the prediction) and the per-corner update.
The ROS 2 node and the offline flight runner drive the same object.

Timing: ``add_imu(t, ...)`` holds each sample over the interval centred on it (the
midpoint rule); ``update(t, ...)`` first propagates to ``t - camera_delay_s`` (the exposure time on
the IMU clock). A frame older than the filter's time is applied at the current state
(online, the IMU runs a few ms ahead of the images; the offline runner interleaves exactly).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from gatepose.containers import Detection
from gatepose.errors import ConfigError
from gatepose.gate import GateModel
from gatepose.localization.eskf import Eskf, FilterConfig
from gatepose.localization.gatemap import GateMap
from gatepose.localization.matching import MatchConfig, match_detections, predict_gate_corners

__all__ = ["LocalizerConfig", "FrameReport", "GateLocalizer", "image_order"]

_TARGET_DIRS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])  # tl, tr, br, bl in the image


@dataclass(frozen=True)
class LocalizerConfig:
    """Settings of :class:`GateLocalizer`.

    Attributes:
        filter: the ESKF's noise model; match: the prediction matching.
        camera_delay_s: the image's exposure is this long before its timestamp on the IMU
            clock (5 ms: the simulator's camera latency; a real rig's comes from a
            camera-IMU calibration). Uncompensated, it costs 10 cm at 20 m/s.
        recover_missed: refine a missed gate's predicted corners with ``refine`` (when given).
        imu_lowpass_hz: (accelerometer, gyro) cutoffs (Hz) of the flight controller's PT1
            filters, undone before integration (0 = not filtered); the simulator's FC
            (:mod:`gatepose.synth.imu`) filters at 30 and 100 Hz.
        max_imu_gap_s: a longer gap between IMU samples is integrated in steps of this length.
        map_in_state: the map gates' poses join the filter's state with the map's sigmas
            as their prior (:meth:`~gatepose.localization.eskf.Eskf.set_landmarks`); False:
            the map is taken as exact and its sigma added to each corner's pixel noise
            (white noise: what a biased map is not).
    """

    filter: FilterConfig = field(default_factory=FilterConfig)
    match: MatchConfig = field(default_factory=MatchConfig)
    camera_delay_s: float = 0.005
    recover_missed: bool = True
    imu_lowpass_hz: tuple = (30.0, 100.0)
    max_imu_gap_s: float = 0.005
    map_in_state: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.camera_delay_s) and abs(self.camera_delay_s) < 1.0):
            raise ConfigError(f"camera_delay_s must be finite and under 1 s, got {self.camera_delay_s}")
        if not self.max_imu_gap_s > 0:
            raise ConfigError("max_imu_gap_s must be positive")


@dataclass
class FrameReport:
    """What one frame's update did.

    ``spurious``: detections matched to no predicted gate (dropped); ``low_score``:
    detections under ``match.min_score`` (dropped first); ``few_corners``:
    detections with fewer than ``match.min_corners`` usable corners; ``missed``: gates
    predicted fully in the image with no detection; ``recovered``: of those, gates whose
    prediction-centred refinement fed the update; ``gated``: corners rejected by the
    chi-square gate; ``update_ms`` the time of matching and update (without the IMU
    propagation and the crop model); ``matches``: ``(detection index, map gate index, perm (4,), measured corners (4,) bool)``
    per match.
    """

    t_s: float
    detections: int = 0
    matched: int = 0
    spurious: int = 0
    few_corners: int = 0
    low_score: int = 0
    missed: int = 0
    recovered: int = 0
    corners_used: int = 0
    gated: int = 0
    update_ms: float = 0.0
    matches: list = field(default_factory=list)

    COUNTS = ("detections", "matched", "spurious", "low_score", "few_corners", "missed", "recovered",
              "corners_used", "gated")


def image_order(px: np.ndarray) -> np.ndarray:
    """The permutation (4,) of a gate's corners (4, 2) that names them as they look in the
    image (tl, tr, br, bl: the one of the square's symmetries closest to those directions)."""
    from gatepose.localization.matching import DIHEDRAL

    d = px - px.mean(axis=0)
    scores = [np.sum(d[perm] * _TARGET_DIRS) for perm in DIHEDRAL]
    return DIHEDRAL[int(np.argmax(scores))]


class GateLocalizer:
    """ESKF + prediction matching for one camera (see the module docstring).

    Args:
        gate_map: the known gates; camera: the image's intrinsics; T_b_c: (4, 4).
        gate_model: the gates' geometry (inner side); config: :class:`LocalizerConfig`.
    """

    def __init__(self, gate_map: GateMap, camera, T_b_c: np.ndarray, gate_model: GateModel | None = None,
                 config: LocalizerConfig = LocalizerConfig()):
        self.map = gate_map
        self.camera = camera
        self.T_b_c = np.asarray(T_b_c, float)
        self.gate_model = gate_model or GateModel()
        self.cfg = config
        self._corners_g = self.gate_model.inner_corners()  # (4, 3) gate frame
        self._corners_flat = np.ascontiguousarray(gate_map.corners_w(self.gate_model).reshape(-1, 3))
        self.ekf = Eskf(self.T_b_c, camera, config.filter)
        if config.map_in_state:
            self.ekf.set_landmarks(gate_map.T_w_g, np.maximum(gate_map.sigma_m, 1e-4),
                                   np.radians(np.maximum(gate_map.sigma_deg, 1e-3)))
        self.t: float | None = None
        self._imu: tuple[np.ndarray, np.ndarray] | None = None
        self._t_imu: float | None = None
        self._raw: tuple | None = None
        from scipy.optimize import linear_sum_assignment  # noqa: F401 - imported here, not in the first frame's update

    @property
    def initialized(self) -> bool:
        return self.t is not None

    def initialize(self, t_s: float, T_w_b: np.ndarray, v_w: np.ndarray | None = None) -> None:
        """Start at time ``t_s`` from pose ``T_w_b`` (4, 4) and velocity ``v_w`` (3,)."""
        self.ekf.initialize(T_w_b, v_w)
        self.t = float(t_s)

    def propagate_to(self, t_s: float) -> None:
        """Integrate the held IMU sample up to ``t_s`` (no-op for a time in the past)."""
        if self.t is None or self._imu is None or t_s <= self.t:
            return
        a, w = self._imu
        while t_s - self.t > 1e-12:
            dt = min(t_s - self.t, self.cfg.max_imu_gap_s)
            self.ekf.propagate(dt, a, w)
            self.t += dt

    def add_imu(self, t_s: float, accel_b: np.ndarray, gyro_b: np.ndarray) -> None:
        """One IMU sample at ``t_s``: specific force (3,) m/s^2 and rate (3,) rad/s, body FLU.

        A sample stands for the interval centred on it (the midpoint rule): the previous
        one is integrated up to half-way between the two. Holding each sample over the
        interval after it instead lags the motion by half a sample (1 ms at 500 Hz),
        which in a 4 g turn is centimetres within a second."""
        t_s = float(t_s)
        a, w = np.asarray(accel_b, float), np.asarray(gyro_b, float)
        raw = (a, w)
        if self._t_imu is not None and t_s > self._t_imu:
            self.propagate_to(0.5 * (self._t_imu + t_s))
            a, w = self._unfilter(t_s - self._t_imu, raw)
        self._imu = (a, w)
        self._raw = raw
        self._t_imu = t_s

    def _unfilter(self, dt: float, raw: tuple) -> tuple:
        """Undo the flight controller's PT1 low-pass (``y += alpha (x - y)``) of each sensor:
        ``x = y + (y - y_prev) (1 - alpha) / alpha``. Its 5 ms accelerometer lag, in a
        4 g turn at 12 rad/s, is a 2.5 m/s^2 error: 10 cm within a 0.3 s gap."""
        out = []
        for y, y_prev, fc in zip(raw, self._raw, self.cfg.imu_lowpass_hz):
            if fc > 0:
                alpha = dt / (1.0 / (2 * np.pi * fc) + dt)
                y = y + (y - y_prev) * (1 - alpha) / alpha
            out.append(y)
        return tuple(out)

    @property
    def T_w_b(self) -> np.ndarray:
        return self.ekf.T_w_b

    @property
    def corners_w(self) -> np.ndarray:
        """The map gates' inner corners (G, 4, 3) in the world: the filter's estimates of
        the gates when the map is in its state, else the map's."""
        if self.cfg.map_in_state:
            return self.ekf.landmark_points(self._corners_g).reshape(-1, 4, 3)
        return self._corners_flat.reshape(-1, 4, 3)

    def _measure_map(self):
        """Every map corner measured at the current state (the prediction and the update)."""
        if self.cfg.map_in_state:
            return self.ekf.measure_landmarks(self._corners_g)
        return self.ekf.measure(self._corners_flat)

    def predict(self, margin_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Predicted corners (G, 4, 2) px (gate order) and in-image mask (G, 4) of every map gate."""
        pc = self.ekf.camera_points(self.corners_w.reshape(-1, 3)).reshape(-1, 4, 3)
        return predict_gate_corners(self.camera, pc, margin_px)

    def _match_limit_px(self) -> float:
        """Pixel slack from the state's uncertainty (3 sigma of position at 3 m and of attitude)."""
        P = self.ekf.P
        f = float(self.camera.K[0, 0])
        return 3.0 * f * (np.sqrt(np.trace(P[0:3, 0:3])) / 3.0 + np.sqrt(np.trace(P[6:9, 6:9])))

    def update(self, t_s: float, detections: Sequence[Detection],
               refine: Callable | None = None, image: np.ndarray | None = None) -> FrameReport:
        """Fold one frame's detections (taken at timestamp ``t_s``) into the state."""
        rep = FrameReport(float(t_s), detections=len(detections))
        if self.t is None:
            return rep
        self.propagate_to(float(t_s) - self.cfg.camera_delay_s)
        tic = time.perf_counter()
        # every map corner measured once: the prediction, and the update's model of the matched ones
        meas = self._measure_map()
        G = len(self.map)
        pred_ok = meas.projected.reshape(G, 4)
        pred_px = np.where(pred_ok[..., None], meas.px.reshape(G, 4, 2), np.nan)
        mc = self.cfg.match
        W, H, m_px = self.camera.width, self.camera.height, mc.max_px
        u, v = pred_px[..., 0], pred_px[..., 1]  # NaN where not projected: every comparison False
        in_image = ((u >= 0) & (u < W) & (v >= 0) & (v < H)).all(axis=1)  # (G,) the whole gate
        # a corner is measured only where the prediction puts it in the image (give or
        # take max_px): the detector also names corners it cannot see, off the lens' field
        near = (u > -m_px) & (u < W + m_px) & (v > -m_px) & (v < H + m_px)
        slack = self._match_limit_px()
        dets = [d for d in detections if d.score >= mc.min_score]
        rep.low_score = len(detections) - len(dets)
        det_px, det_vis = self._detection_arrays(dets)
        matches = match_detections(det_px, det_vis, pred_px, pred_ok, mc, slack)
        rep.matched = len(matches)
        rep.few_corners = int(np.count_nonzero(det_vis.sum(axis=1) < mc.min_corners))
        rep.spurious = len(dets) - len(matches) - rep.few_corners
        seen = np.zeros(G, bool)
        seen[[m.gate for m in matches]] = True
        missing = np.flatnonzero(in_image & ~seen).tolist()
        rep.missed = len(missing)
        idx, px = [], []
        for m in matches:
            vis = det_vis[m.det] & near[m.gate][m.perm]
            idx.append(4 * m.gate + m.perm[vis])
            px.append(det_px[m.det][vis])
            rep.matches.append((m.det, m.gate, m.perm, vis))
        n_det = sum(len(i) for i in idx)
        rec = []
        if missing and refine is not None and image is not None and self.cfg.recover_missed:
            t_rec = time.perf_counter()
            rec = self._recover(missing, pred_px, refine, image, mc.max_px + slack)
            tic += time.perf_counter() - t_rec  # the crop model's time is the refinement's, not the filter's
            for g, perm, corners in rec:
                idx.append(4 * g + perm)
                px.append(corners)
        if idx:
            idx = np.concatenate(idx)
            map_sigma = 0.0 if self.cfg.map_in_state else self.map.sigma_m[idx // 4]
            used = self.ekf.update_measured(meas.take(idx), np.concatenate(px), map_sigma)
            rep.corners_used = int(np.count_nonzero(used))
            rep.gated = int(len(used) - rep.corners_used)
            rep.recovered = sum(1 for k in range(len(rec)) if used[n_det + 4 * k:n_det + 4 * k + 4].any())
        rep.update_ms = (time.perf_counter() - tic) * 1e3
        return rep

    def _detection_arrays(self, dets: list) -> tuple[np.ndarray, np.ndarray]:
        """Corners (D, 4, 2) and usable-corner mask (D, 4) of the detections."""
        mc = self.cfg.match
        det_px = np.array([d.corners_px for d in dets], dtype=float).reshape(-1, 4, 2)
        det_vis = np.array([d.corner_conf for d in dets], dtype=float).reshape(-1, 4) >= mc.kpt_conf
        # a corner on the image border is where the detector clamps one it cannot see
        b = mc.border_px
        x, y = det_px[..., 0], det_px[..., 1]
        det_vis &= (x >= b) & (x <= self.camera.width - 1 - b) & (y >= b) & (y <= self.camera.height - 1 - b)
        return det_px, det_vis

    def _recover(self, gates: list, pred_px: np.ndarray, refine: Callable, image: np.ndarray,
                 limit_px: float) -> list:
        """``[(gate, perm (4,), refined corners (4, 2))]`` for missed gates whose
        prediction-centred refinement moved onto a gate (its quality > 0 at every corner)."""
        out = []
        dets, perms = [], []
        for g in gates:
            perm = image_order(pred_px[g])
            c = pred_px[g][perm]
            box = np.r_[c.min(axis=0), c.max(axis=0)]
            dets.append(Detection(box, 0.0, c, np.ones(4)))
            perms.append((g, perm))
        refined = refine(image, dets)
        for (g, perm), d in zip(perms, refined):
            q = np.nan_to_num(np.asarray(d.corner_quality, float))
            moved = np.linalg.norm(d.corners_px - pred_px[g][perm], axis=1)
            if np.all(q > 0) and np.mean(moved) < limit_px:
                out.append((g, perm, np.asarray(d.corners_px)))
        return out
