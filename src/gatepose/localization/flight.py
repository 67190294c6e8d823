"""A whole flight localised offline: the filter, the resection baseline and IMU-only dead reckoning.

Inputs are arrays, so the tests drive it without files: camera times ``t_s`` (N,), one
list of :class:`~gatepose.containers.Detection` per frame (or a callable that makes them,
see :func:`run_filter`), the IMU log (:class:`ImuLog`, from the 500 Hz CSV by
:func:`read_imu`) and the start state (:func:`initial_state`: the first valid MoCap row,
like a drone armed on a known start pad). Times are seconds on the flight's clock.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gatepose.errors import InputError
from gatepose.localization.localizer import FrameReport, GateLocalizer, LocalizerConfig
from gatepose.localization.matching import match_detections
from gatepose.localization.resection import resect

__all__ = ["ImuLog", "read_imu", "initial_state", "run_filter", "run_resection", "run_dead_reckoning",
           "TrackingCounts"]


@dataclass(frozen=True, eq=False)
class ImuLog:
    """IMU samples: ``t_s`` (N,) s, ``accel_b`` (N, 3) m/s^2, ``gyro_b`` (N, 3) rad/s (body FLU)."""

    t_s: np.ndarray
    accel_b: np.ndarray
    gyro_b: np.ndarray


def read_imu(flight_dir: str | Path, t0_us: int) -> ImuLog:
    """The IMU columns of the flight's 500 Hz CSV (the camera CSV when there is none), times
    relative to ``t0_us`` (the first camera timestamp, µs)."""
    import pandas as pd

    from gatepose.dataset.tii import FlightLayout

    layout = FlightLayout.from_dir(flight_dir)
    path = layout.csv_500hz if layout.csv_500hz.is_file() else layout.csv_cam
    cols = ["timestamp"] + [f"accel_{a}" for a in "xyz"] + [f"gyro_{a}" for a in "xyz"]
    try:
        df = pd.read_csv(path, usecols=cols)
    except FileNotFoundError:
        raise InputError(f"{path}: IMU CSV not found") from None
    except ValueError as e:
        raise InputError(f"{path}: IMU columns missing ({e})") from None
    v = df.to_numpy(dtype=float)
    ok = np.all(np.isfinite(v), axis=1)
    v = v[ok]
    if len(v) < 2:
        raise InputError(f"{path}: fewer than 2 IMU rows")
    order = np.argsort(v[:, 0], kind="stable")
    v = v[order]
    return ImuLog((v[:, 0] - float(t0_us)) / 1e6, v[:, 1:4], v[:, 4:7])


def initial_state(t_s: np.ndarray, T_w_b: np.ndarray, valid: np.ndarray, window_s: float = 0.05
                  ) -> tuple[int, np.ndarray, np.ndarray]:
    """``(row, T_w_b (4, 4), v_w (3,))`` at the first valid MoCap row; the velocity is the
    slope of the valid positions over the next ``window_s`` (least squares)."""
    rows = np.flatnonzero(valid & np.all(np.isfinite(T_w_b.reshape(len(T_w_b), -1)), axis=1))
    if len(rows) == 0:
        raise InputError("no valid MoCap row to start from")
    k0 = int(rows[0])
    near = rows[(t_s[rows] - t_s[k0]) <= window_s]
    v = np.zeros(3)
    if len(near) >= 2:
        tt = t_s[near] - t_s[k0]
        A = np.c_[np.ones_like(tt), tt]
        v = np.linalg.lstsq(A, T_w_b[near, :3, 3], rcond=None)[0][1]
    return k0, T_w_b[k0].copy(), v


@dataclass
class TrackingCounts:
    """Totals of the :class:`FrameReport` counters (``FrameReport.COUNTS``) over a flight:
    the temporal tracking's effect; ``frames_updated``: frames whose update used a corner."""

    frames: int = 0
    frames_updated: int = 0
    totals: dict = field(default_factory=dict)

    def add(self, r: FrameReport) -> None:
        self.frames += 1
        self.frames_updated += int(r.corners_used > 0)
        for k in FrameReport.COUNTS:
            self.totals[k] = self.totals.get(k, 0) + getattr(r, k)

    def __getattr__(self, name: str):
        if name in FrameReport.COUNTS:
            return self.__dict__.get("totals", {}).get(name, 0)
        raise AttributeError(name)

    def to_dict(self) -> dict:
        return {"frames": self.frames, "frames_updated": self.frames_updated,
                **{k: self.totals.get(k, 0) for k in FrameReport.COUNTS}, **self.totals}


def _start(loc: GateLocalizer, imu: ImuLog, t0: float, T0: np.ndarray, v0: np.ndarray) -> int:
    """Initialise at ``t0`` and load the IMU sample held at that time; index of the next sample."""
    loc.initialize(t0, T0, v0)
    i = int(np.searchsorted(imu.t_s, t0, side="right"))
    if i > 0:
        loc.add_imu(float(imu.t_s[i - 1]), imu.accel_b[i - 1], imu.gyro_b[i - 1])
    return i


def run_filter(localizer: GateLocalizer, t_s: np.ndarray, frames: Callable | Sequence, imu: ImuLog,
               start: tuple[int, np.ndarray, np.ndarray], refine: Callable | None = None,
               updates: bool = True) -> tuple[np.ndarray, TrackingCounts, list]:
    """Run ``localizer`` over the flight.

    Args:
        t_s: (N,) frame times (s). frames: per frame its detections, a sequence (N,) of
            lists, or a callable ``k -> (detections, image or None)``.
        imu: the IMU log; start: :func:`initial_state`'s ``(row, T_w_b, v_w)``.
        refine: the crop refinement, for the missed gates' recovery (needs the image).
        updates: False integrates the IMU only (dead reckoning).

    Returns:
        ``(T_w_b (N, 4, 4) at the frame timestamps (NaN before the start row), counts,
        reports (N,): each frame's :class:`FrameReport`, None where there was no update)``.
    """
    k0, T0, v0 = start
    N = len(t_s)
    out = np.full((N, 4, 4), np.nan)
    counts = TrackingCounts()
    reports: list = [None] * N
    i = _start(localizer, imu, float(t_s[k0]), T0, v0)
    delay = localizer.cfg.camera_delay_s
    for k in range(k0, N):
        t_meas = float(t_s[k]) - delay
        while i < len(imu.t_s) and imu.t_s[i] <= t_meas:
            localizer.add_imu(float(imu.t_s[i]), imu.accel_b[i], imu.gyro_b[i])
            i += 1
        if updates and k > k0:
            item = frames(k) if callable(frames) else (frames[k], None)
            dets, image = item
            rep = localizer.update(float(t_s[k]), dets or [], refine=refine, image=image)
            counts.add(rep)
            reports[k] = rep
        # report the state at the frame's timestamp (the MoCap row's time)
        while i < len(imu.t_s) and imu.t_s[i] <= t_s[k]:
            localizer.add_imu(float(imu.t_s[i]), imu.accel_b[i], imu.gyro_b[i])
            i += 1
        localizer.propagate_to(float(t_s[k]))
        out[k] = localizer.T_w_b
    return out, counts, reports


def run_dead_reckoning(localizer: GateLocalizer, t_s: np.ndarray, imu: ImuLog,
                       start: tuple[int, np.ndarray, np.ndarray]) -> np.ndarray:
    """IMU-only integration from the start state: (N, 4, 4) at the frame times."""
    return run_filter(localizer, t_s, [[]] * len(t_s), imu, start, updates=False)[0]


def _match_and_resect(loc: GateLocalizer, det_px, det_vis, T_prior, max_rms_px: float):
    """Resection with the detections matched by the prediction from ``T_prior`` (or None)."""
    loc.ekf.initialize(T_prior)
    pred_px, pred_ok = loc.predict(margin_px=np.inf)
    matches = match_detections(det_px, det_vis, pred_px, pred_ok, loc.cfg.match)
    if not matches:
        return None
    corners_w = loc.corners_w  # (G, 4, 3), computed from the state on each access
    X = np.concatenate([corners_w[m.gate][m.perm][det_vis[m.det]] for m in matches])
    px = np.concatenate([det_px[m.det][det_vis[m.det]] for m in matches])
    return resect(X, px, loc.camera, loc.T_b_c, T_prior, max_rms_px=max_rms_px)


def _hypotheses(loc: GateLocalizer, det_px, det_vis, max_rms_px: float) -> list:
    """Body poses from each 4-corner detection being each map gate under each of the
    square's symmetries, kept when the body stands upright (thrust axis up)."""
    from gatepose.localization.matching import DIHEDRAL

    out = []
    corners_w = loc.corners_w  # (G, 4, 3), computed from the state on each access
    for d in range(len(det_px)):
        if det_vis[d].sum() < 4:
            continue
        for g in range(len(corners_w)):
            for perm in DIHEDRAL:
                T = resect(corners_w[g][perm], det_px[d], loc.camera, loc.T_b_c, max_rms_px=max_rms_px)
                if T is not None and T[2, 2] > 0.0:  # thrust has an upward part (banks to 76 deg in 4 g turns)
                    out.append(T)
    return out


def _explained(loc: GateLocalizer, T: np.ndarray, det_px, det_vis, tol_px: float = 5.0) -> tuple[int, float]:
    """(detected corners within ``tol_px`` of the map's projection from ``T``, their mean error)."""
    loc.ekf.initialize(T)
    pred_px, pred_ok = loc.predict(margin_px=np.inf)
    matches = match_detections(det_px, det_vis, pred_px, pred_ok, loc.cfg.match)
    errs = np.concatenate([np.linalg.norm(det_px[m.det] - pred_px[m.gate][m.perm], axis=1)[det_vis[m.det]]
                           for m in matches]) if matches else np.zeros(0)
    good = errs[np.isfinite(errs) & (errs < tol_px)]
    return int(len(good)), float(np.mean(good)) if len(good) else np.inf


def _best_hypothesis(loc: GateLocalizer, det_px, det_vis, T_prev: np.ndarray, max_rms_px: float):
    """The resection seeded by the hypothesis that explains the most corners (then the
    smallest error, then the nearest to ``T_prev``), or None."""
    best, key = None, None
    kept: list = []
    for H in _hypotheses(loc, det_px, det_vis, max_rms_px):
        if any(np.linalg.norm(H[:3, 3] - K[:3, 3]) < 0.2 for K in kept):
            continue
        kept.append(H)
        T = _match_and_resect(loc, det_px, det_vis, H, max_rms_px)
        if T is None:
            continue
        n, err = _explained(loc, T, det_px, det_vis)
        k = (-n, round(err, 1), float(np.linalg.norm(T[:3, 3] - T_prev[:3, 3])))
        if key is None or k < key:
            best, key = T, k
    return best


def _resect_associated(loc: GateLocalizer, det_px, det_vis, matches, T_prev, max_rms_px: float) -> np.ndarray:
    """Resection of the corners of ``matches`` ``[(det, gate, perm, measured (4,))]``; NaN (4, 4)
    when it fails."""
    if not matches:
        return np.full((4, 4), np.nan)
    corners_w = loc.corners_w
    X = np.concatenate([corners_w[g][perm][v] for d, g, perm, v in matches])
    px = np.concatenate([det_px[d][v] for d, g, perm, v in matches])
    T = resect(X, px, loc.camera, loc.T_b_c, T_prev, max_rms_px=max_rms_px)
    return np.full((4, 4), np.nan) if T is None else T


def run_resection(localizer: GateLocalizer, t_s: np.ndarray, detections: Sequence,
                  start: tuple[int, np.ndarray, np.ndarray], max_rms_px: float = 5.0,
                  associations: Sequence | None = None, max_speed_m_s: float = 30.0) -> np.ndarray:
    """The filter-free baseline: per frame one PnP of every matched gate corner (N, 4, 4).

    ``associations``: per frame the filter's matches ``[(det, gate, perm, measured)]``
    (:attr:`FrameReport.matches`): the same data association and the same corners, PnP
    instead of the filter; a pose farther from the last one than ``max_speed_m_s`` allows
    (plus 0.1 m) is dropped (a 4-corner gate's mirror solution, a bad corner).
    Without them the baseline associates on its own, as follows.

    No motion model and no IMU: detections are matched to the map by the last resected
    pose (the start pose before the first one); when that fails (the drone moved on
    during a gap), every 4-corner detection is tried as every map gate under every
    symmetry and the upright pose whose resection explains the most detected corners wins
    (ties: the nearest to the last pose; the track is nearly symmetric). NaN where a
    frame has fewer than 4 matched corners or the PnP fails.
    """
    k0, T_prev, _ = start
    loc = localizer
    kc = loc.cfg.match.kpt_conf
    out = np.full((len(t_s), 4, 4), np.nan)
    k_prev = k0
    for k in range(k0, len(t_s)):
        dets = detections[k] or []
        if not dets:
            continue
        det_px = np.array([d.corners_px for d in dets]).reshape(-1, 4, 2)
        det_vis = np.array([d.corner_conf >= kc for d in dets]).reshape(-1, 4)
        if associations is not None:
            T = _resect_associated(loc, det_px, det_vis, associations[k], T_prev, max_rms_px)
            # no motion model, only physics: nothing flies faster than max_speed
            if np.isfinite(T[0, 0]) and np.linalg.norm(T[:3, 3] - T_prev[:3, 3]) <= \
                    max_speed_m_s * (t_s[k] - t_s[k_prev]) + 0.1:
                out[k], T_prev, k_prev = T, T, k
            continue
        T = _match_and_resect(loc, det_px, det_vis, T_prev, max_rms_px)
        if T is None or k - k_prev > 2:  # the last pose is stale: let every hypothesis compete
            H = _best_hypothesis(loc, det_px, det_vis, T_prev, max_rms_px)
            if H is not None and (T is None or _explained(loc, H, det_px, det_vis)[0]
                                  > _explained(loc, T, det_px, det_vis)[0]):
                T = H
        if T is not None:
            out[k] = T
            T_prev, k_prev = T, k
    return out


def make_localizer(gate_map, camera, T_b_c, gate_model=None, config: LocalizerConfig = LocalizerConfig()):
    """A fresh :class:`GateLocalizer` (one per method run: each keeps its own state)."""
    return GateLocalizer(gate_map, camera, T_b_c, gate_model, config)
