"""The calibration's measurement model: parameters, continuous-time MoCap poses, projection.

A pixel of gate corner ``X_w`` (3,) in frame n is

    ``pix = project(K(x), dist, inv(T_w_b(t_n + dt) @ T_b_c(x)) @ X_w)``

with ``T_w_b(t)`` the CSV's body poses interpolated at any time (linear translation,
SLERP rotation between valid rows: :class:`PoseTrack`), and the parameter vector ``x``
(:data:`PARAM_NAMES`): the mount's rotation as a rotation vector (rad) applied on the
camera side of the nominal one (``R_b_c = R_b_c0 @ exp(w)``, so its components turn
about the camera's x, y, z axes), the mount's translation (m, body frame), the time
offset ``dt`` (s; frame t uses the CSV pose at ``t + dt``, as ``label project
--time-offset-ms``), log focal scales (``fx = fx0 exp(s_x)``) and a principal-point
shift (px). :class:`ParamLayout` maps the free parameters of a configuration onto it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gatepose import geometry as geo
from gatepose.camera import Camera
from gatepose.containers import Flight
from gatepose.errors import InputError

__all__ = ["PARAM_NAMES", "FOCAL_MODES", "ParamLayout", "PoseTrack", "camera_of", "T_b_c_of"]

#: Names of the full parameter vector's entries, in order.
PARAM_NAMES = ("rot_x", "rot_y", "rot_z", "t_x", "t_y", "t_z", "time_offset_s", "fx_scale", "fy_scale",
               "cx_shift_px", "cy_shift_px")
#: ``"none"``: focal fixed; ``"common"``: one scale for fx and fy; ``"per-axis"``: one each.
FOCAL_MODES = ("none", "common", "per-axis")


@dataclass(frozen=True)
class ParamLayout:
    """Which parameters are free: ``groups[j]`` lists the full-vector indices free parameter
    j sets (``"common"`` focal: one free value sets fx_scale and fy_scale)."""

    groups: tuple

    @classmethod
    def make(cls, time_offset: bool = True, focal: str = "per-axis", principal_point: bool = True,
             mount: bool = True) -> "ParamLayout":
        g = [(i,) for i in range(6)] if mount else []
        if time_offset:
            g.append((6,))
        if focal == "per-axis":
            g += [(7,), (8,)]
        elif focal == "common":
            g.append((7, 8))
        if principal_point:
            g += [(9,), (10,)]
        return cls(tuple(g))

    @property
    def names(self) -> tuple:
        return tuple("focal_scale" if len(g) == 2 else PARAM_NAMES[g[0]] for g in self.groups)

    def expand(self, free: np.ndarray, base: np.ndarray) -> np.ndarray:
        """The full vector (11,) of ``base`` with the free values (n,) set."""
        full = np.array(base, dtype=float)
        for v, g in zip(free, self.groups):
            full[list(g)] = v
        return full

    def pick(self, full: np.ndarray) -> np.ndarray:
        """The free values (n,) of a full vector (11,)."""
        return np.array([full[g[0]] for g in self.groups], dtype=float)


def T_b_c_of(full: np.ndarray, R_b_c0: np.ndarray) -> np.ndarray:
    """``T_b_c`` (4, 4) of a full parameter vector (11,) around the nominal rotation ``R_b_c0`` (3, 3)."""
    return geo.se3(R_b_c0 @ geo.axis_angle_to_matrix(np.asarray(full[:3], dtype=float)), full[3:6])


def camera_of(full: np.ndarray, camera0: Camera) -> Camera:
    """The camera of a full parameter vector (11,): focal scales and principal-point shift
    applied to ``camera0``'s ``K``; distortion unchanged."""
    K = np.array(camera0.K, dtype=float)
    K[0, 0] *= np.exp(full[7])
    K[1, 1] *= np.exp(full[8])
    K[0, 2] += full[9]
    K[1, 2] += full[10]
    return camera0.with_intrinsics(K=K)


class PoseTrack:
    """The flight's body poses as a function of time (linear + SLERP between valid rows).

    Args:
        flight: the flight (rows at the camera's timestamps).
        max_gap_periods: no interpolation across a run of invalid rows longer than this
            many nominal row periods (a MoCap dropout).
        smooth_s: half-width (s) of a quadratic local-polynomial smoothing of the valid
            rows (:func:`gatepose.pose_smoothing.smooth_poses`): the MoCap's per-sample
            noise (0.2 deg in attitude is ~1 px at 4 m) then averages over the window
            while a smooth motion passes unchanged to second order. 0: no smoothing.
    """

    def __init__(self, flight: Flight, max_gap_periods: float = 3.0, smooth_s: float = 0.0):
        t = flight.times_s
        ok = np.asarray(flight.valid, bool) & np.all(np.isfinite(flight.T_w_b.reshape(len(flight), -1)), axis=1)
        idx = np.flatnonzero(ok)
        if len(idx) >= 2:  # strictly increasing stamps (drop repeats)
            idx = idx[np.concatenate([[True], np.diff(t[idx]) > 0])]
        if len(idx) < 2:
            raise InputError(f"flight {flight.name}: fewer than 2 valid MoCap rows")
        self.t = t
        self.ts = t[idx]
        T = flight.T_w_b[idx]
        self.period = float(np.median(np.diff(self.ts)))
        self.max_gap = max_gap_periods * self.period
        if smooth_s > 0:
            from gatepose.pose_smoothing import smooth_poses

            T = smooth_poses(self.ts, T, np.ones(len(T), bool), 2 * smooth_s, 2)
        self.p = T[:, :3, 3].copy()
        q = geo.matrix_to_quat_wxyz(T[:, :3, :3])
        # sign-continuous quaternions: each SLERP takes the short way
        flip = np.concatenate([[False], np.einsum("ij,ij->i", q[1:], q[:-1]) < 0])
        sign = np.where(np.logical_xor.accumulate(flip), -1.0, 1.0)
        self.q = q * sign[:, None]

    def usable(self, rows: np.ndarray, max_offset_s: float) -> np.ndarray:
        """(R,) mask of rows whose pose is interpolable for every offset in ±``max_offset_s``:
        inside the valid range and no dropout longer than the gap limit in that window."""
        tq = self.t[np.asarray(rows, int)]
        lo, hi = tq - max_offset_s, tq + max_offset_s
        ok = (lo >= self.ts[0]) & (hi <= self.ts[-1])
        gaps = np.flatnonzero(np.diff(self.ts) > self.max_gap)
        if len(gaps):
            g0, g1 = self.ts[gaps], self.ts[gaps + 1]
            # a gap (g0, g1) overlaps the window [lo, hi] when g0 < hi and g1 > lo
            j = np.searchsorted(g0, hi, side="left")  # gaps with g0 < hi are 0..j-1
            best_end = np.maximum.accumulate(g1)  # g1 is increasing anyway
            ok &= ~((j > 0) & (best_end[np.maximum(j - 1, 0)] > lo))
        return ok

    def at(self, t_query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(R_w_b (M, 3, 3), p_w_b (M, 3))`` at times (M,) (s since the first row; clamped
        to the valid range: check :meth:`usable` first)."""
        tq = np.clip(np.asarray(t_query, dtype=float), self.ts[0], self.ts[-1])
        i1 = np.clip(np.searchsorted(self.ts, tq, side="right"), 1, len(self.ts) - 1)
        i0 = i1 - 1
        s = (tq - self.ts[i0]) / (self.ts[i1] - self.ts[i0])
        p = self.p[i0] + s[:, None] * (self.p[i1] - self.p[i0])
        q = geo.quat_slerp(self.q[i0], self.q[i1], s)
        return geo.quat_wxyz_to_matrix(q), p


def camera_points(full: np.ndarray, R_b_c0: np.ndarray, track: PoseTrack, rows: np.ndarray,
                  points_w: np.ndarray) -> np.ndarray:
    """Camera-frame points (M, 3) of world points ``points_w`` (M, 3) seen in frames ``rows``
    (M,) under the parameters ``full`` (11,); frames are evaluated once each."""
    uniq, inv = np.unique(np.asarray(rows, int), return_inverse=True)
    R_w_b, p_w_b = track.at(track.t[uniq] + full[6])
    T_b_c = T_b_c_of(full, R_b_c0)
    R_w_c = R_w_b @ T_b_c[:3, :3]
    p_w_c = p_w_b + R_w_b @ T_b_c[:3, 3]
    d = np.asarray(points_w, dtype=float) - p_w_c[inv]
    return np.einsum("mji,mj->mi", R_w_c[inv], d)  # R_c_w @ d


def pixels_of(full: np.ndarray, camera0: Camera, points_c: np.ndarray) -> np.ndarray:
    """Pixels (M, 2) of camera-frame points (M, 3) with the intrinsics of ``full`` (11,). No
    validity test: the caller keeps points in front."""
    z = np.where(points_c[:, 2] > 1e-6, points_c[:, 2], 1e-6)
    return camera_of(full, camera0).distort_normalized(points_c[:, :2] / z[:, None])


def project_points(full: np.ndarray, R_b_c0: np.ndarray, camera0: Camera, track: PoseTrack,
                   rows: np.ndarray, points_w: np.ndarray) -> np.ndarray:
    """Pixels (M, 2) of world points ``points_w`` (M, 3) seen in frames ``rows`` (M,) under
    the parameters ``full`` (11,): :func:`camera_points` then :func:`pixels_of`."""
    return pixels_of(full, camera0, camera_points(full, R_b_c0, track, rows, points_w))


def points_in_camera(full: np.ndarray, R_b_c0: np.ndarray, track: PoseTrack, rows: np.ndarray,
                     points_w: np.ndarray) -> np.ndarray:
    """Camera-frame points (R, P, 3) of world points (P, 3) in frames ``rows`` (R,)."""
    R_w_b, p_w_b = track.at(track.t[np.asarray(rows, int)] + full[6])
    T_b_c = T_b_c_of(full, R_b_c0)
    R_w_c = R_w_b @ T_b_c[:3, :3]
    p_w_c = p_w_b + R_w_b @ T_b_c[:3, 3]
    return np.einsum("rji,rpj->rpi", R_w_c, np.asarray(points_w, float)[None] - p_w_c[:, None])
