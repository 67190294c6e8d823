"""A careful track mapper: weighted SE(3) fusion modulo the gate symmetry, with outlier gating.

What it does differently from the thesis' :class:`~gatepose.mapping.paper.PaperMapper`:

- **Fusion on SE(3), not on matrix entries.** Each map gate is the weighted mean of its
  observations: weighted mean of translations, Markley's weighted quaternion average
  for rotation (:func:`gatepose.geometry.average_rotations`), so the result is always a
  rotation. Every observation counts with its weight (no exponential forgetting that
  lets the last few far-away detections dominate).
- **Gate symmetry.** PnP on corners named as seen in the image returns a gate seen from
  behind turned 180 deg about its z axis (``docs/frames.md``). Each observation is
  canonicalised to whichever of ``T`` / ``flip_gate(T)`` is nearer the gate's current
  rotation, so both sides fuse into one gate. The first observation sets the
  representative: normal pointing away from the camera, i.e. along the direction of
  travel.
- **Weights from the error model of PnP.** The translation error of a square of side
  ``s`` seen at distance ``d`` with ``sigma_px`` pixel noise grows like
  ``d^2 sigma_px / (f s)`` (depth), plus a term linear in ``d`` for state-estimate /
  synchronisation errors of the camera's orientation, plus a floor. The observation's
  ``sigma_px`` is its RMS reprojection error (at least ``sigma_px_floor``);
  ``weight = sigma ** -weight_power``. The default power is 4, not the 2 of
  inverse-variance weighting: the dominant errors on real and simulated flights
  (calibration, camera mount, time offset) are systematic, grow with distance and do
  not average out over many far observations (a hover in front of a gate gives
  hundreds of identically biased ones), so the closest views must dominate.
- **Outlier rejection.** The first ``init_hits`` observations of a gate are buffered;
  then the gate is initialised from the inliers around their median (robust start).
  After that an observation farther than ``max(outlier_floor_m, outlier_k *
  sqrt(sigma_obs^2 + sigma_gate^2))`` from the gate (``sigma_gate``: the weighted mean
  of its observations' sigmas, which does not shrink with their number, so that a gate
  first seen only from far away still accepts the closer, better views), or rotated more than
  ``outlier_rot_deg`` (modulo the flip), is rejected (counted, not fused). Poses farther
  than ``max_range_m`` or with a reprojection error above ``max_reprojection_px`` are
  ignored outright.
- **Gates cut off by the image edge.** A pose whose corners come within
  ``border_margin_px`` of the image border (``GatePose.border_px``) is ignored too: when
  part of the gate is out of view the detector still returns 4 corners, the unseen ones
  at or a few pixels inside the edge, and PnP on them is biased. Those views are the
  closest ones, so the distance weighting would let them dominate the gate: measured on
  the test flights 06a / 09a (detector + crop refinement), out-of-view corners returned
  on the edge or up to ~22 px inside it, 20-47 px from their true place, gave poses
  8-21 cm and 5-14 deg off (with reprojection errors of 0.2-6 px), and one gate per
  flight came out 17 cm / 11 cm off (``docs/results.md``, issue 19).
- **Minimum hits.** :attr:`TrackMapper.gates` lists only gates with at least
  ``min_hits`` fused observations (a single spurious detection never becomes a gate);
  :attr:`TrackMapper.candidates` has all of them. The default ``min_hits`` equals
  ``init_hits`` (10), so a gate is listed only after its robust start.
- **Merging.** Gates whose centres come closer than ``merge_threshold_m`` are merged
  (their observations pooled), as the thesis' refinement step, but on the fused
  estimates.

Association of an observation: nearest gate by centre distance below
``assoc_threshold_m`` (2.0 m, the thesis' threshold; the centre is unchanged by the
flip); none -> a new candidate gate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gatepose.containers import GatePose, MapGate
from gatepose.errors import ConfigError
from gatepose.geometry import (GATE_FLIP, matrix_to_quat_wxyz, quat_wxyz_to_matrix, rotation_angle,
                               se3)
from gatepose.mapping.base import Mapper, world_gate_poses

__all__ = ["TrackMapper", "TrackMapperConfig"]


@dataclass(frozen=True)
class TrackMapperConfig:
    """Parameters of :class:`TrackMapper` (defaults tuned for the TII camera and 1.5 m gates)."""

    assoc_threshold_m: float = 2.0   # thesis' match threshold
    merge_threshold_m: float = 1.0   # real gates are metres apart
    # A gate is listed once its robust start (median of the first init_hits poses) is done:
    # listing it earlier shows the few poor long-range first poses that the start rejects.
    # Measured on training flights 03a / 10a (crop-refined detections at 224): mean map
    # error over updates 12.0 -> 9.6 cm on 03a with 10 / 10 instead of 3 / 5 (docs/mapping.md);
    # 10 poses are 83 ms of a 120 Hz camera.
    min_hits: int = 10
    init_hits: int = 10
    outlier_k: float = 4.0
    outlier_floor_m: float = 0.3
    outlier_rot_deg: float = 35.0
    sigma0_m: float = 0.02           # floor of a single observation's error
    sigma_angle_rad: float = 0.01    # camera orientation / sync error: grows linearly with distance
    sigma_px_floor: float = 1.0      # pixel noise floor (labels are rounded, corners quantised)
    focal_px: float = 330.0          # TII calibration: fx 290, fy 387
    gate_side_m: float = 1.524
    max_range_m: float = 25.0
    max_reprojection_px: float = 8.0
    weight_power: float = 4.0        # fusion weight = sigma ** -weight_power (2 = inverse variance)
    # Poses with a corner this near the image border are ignored (0: the rule is off): the detector
    # puts out-of-view corners at or up to ~22 px inside the edge (test flights 06a / 09a).
    border_margin_px: float = 20.0

    def __post_init__(self) -> None:
        for name in ("assoc_threshold_m", "merge_threshold_m", "outlier_k", "outlier_floor_m",
                     "outlier_rot_deg", "sigma0_m", "focal_px", "gate_side_m", "max_range_m",
                     "max_reprojection_px", "sigma_px_floor"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"TrackMapperConfig.{name} must be positive, got {getattr(self, name)}")
        if not self.border_margin_px >= 0:
            raise ConfigError(f"TrackMapperConfig.border_margin_px must be >= 0, got {self.border_margin_px}")
        if self.min_hits < 1 or self.init_hits < 1:
            raise ConfigError("TrackMapperConfig.min_hits and init_hits must be >= 1")

    def weight(self, sigma_m: float) -> float:
        """Fusion weight of an observation with expected error ``sigma_m``."""
        return float(sigma_m) ** -self.weight_power

    def sigma_m(self, distance_m: float, reprojection_px: float) -> float:
        """Expected translation error (m) of one PnP observation at ``distance_m``."""
        px = max(float(reprojection_px) if np.isfinite(reprojection_px) else 0.0, self.sigma_px_floor)
        d = float(distance_m)
        return self.sigma0_m + self.sigma_angle_rad * d + d * d * px / (self.focal_px * self.gate_side_m)


@dataclass
class _Track:
    t: list = field(default_factory=list)      # (3,) translations
    q: list = field(default_factory=list)      # (4,) canonicalised quaternions
    w: list = field(default_factory=list)      # weights
    sigma: list = field(default_factory=list)  # per-observation sigma (m)
    rejected: int = 0
    # running sums (valid once initialised)
    w_sum: float = 0.0
    wsigma_sum: float = 0.0                    # sum of w * sigma (for the outlier gate)
    wt_sum: np.ndarray = field(default_factory=lambda: np.zeros(3))
    M: np.ndarray = field(default_factory=lambda: np.zeros((4, 4)))
    t_est: np.ndarray = field(default_factory=lambda: np.zeros(3))
    R_est: np.ndarray = field(default_factory=lambda: np.eye(3))
    initialised: bool = False

    @property
    def hits(self) -> int:
        return len(self.t)

    def rebuild(self) -> None:
        w = np.asarray(self.w)
        t = np.asarray(self.t)
        q = np.asarray(self.q)
        self.w_sum = float(w.sum())
        self.wsigma_sum = float(np.sum(w * np.asarray(self.sigma)))
        self.wt_sum = (w[:, None] * t).sum(axis=0)
        self.M = (q * w[:, None]).T @ q
        self._estimate()

    def add(self, t: np.ndarray, q: np.ndarray, w: float, sigma: float) -> None:
        self.t.append(t)
        self.q.append(q)
        self.w.append(w)
        self.sigma.append(sigma)
        self.w_sum += w
        self.wsigma_sum += w * sigma
        self.wt_sum = self.wt_sum + w * t
        self.M = self.M + w * np.outer(q, q)
        self._estimate()

    def _estimate(self) -> None:
        self.t_est = self.wt_sum / self.w_sum
        _, vecs = np.linalg.eigh(self.M)
        self.R_est = quat_wxyz_to_matrix(vecs[:, -1])

    @property
    def sigma_est(self) -> float:
        # The weighted mean of the members' sigmas, not sigma / sqrt(N): the errors that
        # dominate are systematic and do not shrink with the number of observations.
        return float(self.wsigma_sum / self.w_sum) if self.w_sum > 0 else float("inf")


def _canonical_to(R_ref: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``R`` or ``R @ flip`` (3, 3), whichever is nearer ``R_ref``."""
    Rf = R @ GATE_FLIP[:3, :3]
    a = rotation_angle(R_ref.T @ R)
    b = rotation_angle(R_ref.T @ Rf)
    return R if a <= b else Rf


class TrackMapper(Mapper):
    """SE(3) fusion of gate observations modulo the gate symmetry (module docstring).

    Args:
        config: a :class:`TrackMapperConfig`; keyword overrides of its fields are accepted
            too (``TrackMapper(min_hits=5)``).
    """

    name = "track"

    def __init__(self, config: TrackMapperConfig | None = None, **overrides):
        base = config or TrackMapperConfig()
        if overrides:
            try:
                base = TrackMapperConfig(**{**base.__dict__, **overrides})
            except TypeError as e:
                raise ConfigError(f"TrackMapper: {e}") from None
        self.config = base
        self._tracks: list[_Track] = []
        self.n_rejected = 0
        self.n_ignored = 0

    def reset(self) -> None:
        self._tracks = []
        self.n_rejected = 0
        self.n_ignored = 0

    # ------------------------------------------------------------------ update
    def update(self, T_w_c: np.ndarray, gate_poses: Sequence[GatePose]) -> None:
        cfg = self.config
        for T_w_g, pose in world_gate_poses(T_w_c, gate_poses):
            d = pose.distance_m
            if (d > cfg.max_range_m or not (pose.reprojection_error_px <= cfg.max_reprojection_px)
                    or 0 < cfg.border_margin_px and pose.border_px < cfg.border_margin_px):
                self.n_ignored += 1
                continue
            sigma = cfg.sigma_m(d, pose.reprojection_error_px)
            self._observe(T_w_g, sigma)
        self._merge()

    def _observe(self, T_w_g: np.ndarray, sigma: float) -> None:
        cfg = self.config
        t = T_w_g[:3, 3].copy()
        R = T_w_g[:3, :3]
        track = None
        if self._tracks:
            dists = [np.linalg.norm(tr.t_est - t) for tr in self._tracks]
            k = int(np.argmin(dists))
            if dists[k] < cfg.assoc_threshold_m:
                track = self._tracks[k]
        if track is None:
            track = _Track()
            track.add(t, matrix_to_quat_wxyz(R), cfg.weight(sigma), sigma)
            self._tracks.append(track)
            if cfg.init_hits <= 1:
                track.initialised = True
            return
        Rc = _canonical_to(track.R_est, R)
        if track.initialised:
            dt = float(np.linalg.norm(t - track.t_est))
            gate = max(cfg.outlier_floor_m, cfg.outlier_k * float(np.hypot(sigma, track.sigma_est)))
            dr = float(np.rad2deg(rotation_angle(track.R_est.T @ Rc)))
            if dt > gate or dr > cfg.outlier_rot_deg:
                track.rejected += 1
                self.n_rejected += 1
                return
        track.add(t, matrix_to_quat_wxyz(Rc), cfg.weight(sigma), sigma)
        if not track.initialised and track.hits >= cfg.init_hits:
            self._initialise(track)

    def _initialise(self, track: _Track) -> None:
        """Robust start: keep the buffered observations near their median, refit."""
        cfg = self.config
        t = np.asarray(track.t)
        med = np.median(t, axis=0)
        sig = np.asarray(track.sigma)
        keep = np.linalg.norm(t - med, axis=1) <= np.maximum(cfg.outlier_floor_m, cfg.outlier_k * sig)
        if keep.sum() == 0:
            keep[np.argmin(np.linalg.norm(t - med, axis=1))] = True
        dropped = int((~keep).sum())
        for name in ("t", "q", "w", "sigma"):
            vals = getattr(track, name)
            setattr(track, name, [v for v, k in zip(vals, keep) if k])
        track.rejected += dropped
        self.n_rejected += dropped
        track.rebuild()
        # Re-canonicalise against the robust rotation estimate, then refit once more.
        track.q = [matrix_to_quat_wxyz(_canonical_to(track.R_est, quat_wxyz_to_matrix(q))) for q in track.q]
        track.rebuild()
        track.initialised = True

    def _merge(self) -> None:
        thr = self.config.merge_threshold_m
        i = 0
        while i < len(self._tracks) - 1:
            a = self._tracks[i]
            merged = False
            for j in range(i + 1, len(self._tracks)):
                b = self._tracks[j]
                if np.linalg.norm(a.t_est - b.t_est) < thr:
                    keep, drop = (a, b) if a.w_sum >= b.w_sum else (b, a)
                    qs = [matrix_to_quat_wxyz(_canonical_to(keep.R_est, quat_wxyz_to_matrix(q))) for q in drop.q]
                    keep.t += drop.t
                    keep.q += qs
                    keep.w += drop.w
                    keep.sigma += drop.sigma
                    keep.rejected += drop.rejected
                    keep.rebuild()
                    if keep.initialised or drop.initialised:
                        keep.initialised = True
                    elif keep.hits >= self.config.init_hits:
                        self._initialise(keep)
                    self._tracks[i] = keep
                    del self._tracks[j]
                    merged = True
                    break
            if not merged:
                i += 1

    # ------------------------------------------------------------------ state
    @property
    def candidates(self) -> list[MapGate]:
        """Every track, confirmed or not (``T_w_g`` (4, 4), hits)."""
        return [MapGate(se3(t.R_est, t.t_est), t.hits) for t in self._tracks]

    @property
    def gates(self) -> list[MapGate]:
        """Gates with at least ``min_hits`` fused observations."""
        m = self.config.min_hits
        return [MapGate(se3(t.R_est, t.t_est), t.hits) for t in self._tracks if t.hits >= m]
