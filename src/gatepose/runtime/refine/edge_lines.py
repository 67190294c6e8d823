"""Edge refinement, step 3: a robust line per side through its undistorted edge points.

Deterministic pair-RANSAC, then Huber IRLS (weighted total least squares). Internal to
:mod:`gatepose.runtime.refine.edge`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gatepose.runtime.refine.edge_config import RefineConfig
from gatepose.runtime.refine.edge_sampling import Geometry

__all__ = ["SideLines", "corner_support", "cross_rows", "fit_side_lines", "intersect", "start_corners"]


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays (np.cross is slow for small arrays)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _fit_line(p: np.ndarray, cfg: RefineConfig):
    """Robust line through undistorted points (M, 2): (l (3,) with |l[:2]| = 1, inlier mask)."""
    m = len(p)
    if m < 3:
        return None, np.zeros(m, bool)
    # Deterministic pair-RANSAC: pairs between the first and the last third.
    k = max(m // 3, 1)
    i_idx, j_idx = np.meshgrid(np.arange(k), np.arange(m - k, m), indexing="ij")
    i_idx, j_idx = i_idx.ravel(), j_idx.ravel()
    if len(i_idx) > 150:
        sel = np.linspace(0, len(i_idx) - 1, 150).astype(int)
        i_idx, j_idx = i_idx[sel], j_idx[sel]
    a, b = p[i_idx], p[j_idx]
    d = b - a
    nrm = np.stack([-d[:, 1], d[:, 0]], 1)
    ln = np.linalg.norm(nrm, axis=1)
    good = ln > 1e-9
    if not good.any():
        return None, np.zeros(m, bool)
    nrm = nrm[good] / ln[good, None]
    c = -np.sum(nrm * a[good], axis=1)
    dist = np.abs(p @ nrm.T + c[None, :])  # (m, pairs)
    score = np.sum(np.minimum(dist, 2 * cfg.inlier_px) ** 2, axis=0)  # MSAC
    best = int(np.argmin(score))
    line = np.array([nrm[best, 0], nrm[best, 1], c[best]])
    # Huber IRLS (weighted total least squares).
    for _ in range(3):
        r = p @ line[:2] + line[2]
        ar = np.abs(r)
        # Huber threshold from the inliers' own spread (sharp, clean edges: ~0.3 px), so
        # that a bent stretch near an occluder does not pull the line; at most inlier_px.
        close = ar[ar <= 2 * cfg.inlier_px]
        spread = 1.4826 * float(np.median(close)) if close.size else cfg.inlier_px
        kh = float(np.clip(2.0 * spread, 0.3, cfg.inlier_px))
        w = np.where(ar <= kh, 1.0, kh / np.maximum(ar, 1e-12))
        w[ar > 4 * kh] = 0.0
        sw = w.sum()
        if sw < 2:
            break
        mu = w @ p / sw
        q = p - mu
        wq = w[:, None] * q
        sxx, syy, sxy = wq[:, 0] @ q[:, 0], wq[:, 1] @ q[:, 1], wq[:, 0] @ q[:, 1]
        # Direction of the largest spread of the 2x2 covariance; the normal is its perpendicular.
        th = 0.5 * np.arctan2(2 * sxy, sxx - syy)
        nvec = np.array([-np.sin(th), np.cos(th)])
        line = np.array([nvec[0], nvec[1], -nvec @ mu])
    r = p @ line[:2] + line[2]
    return line, np.abs(r) <= cfg.inlier_px


def intersect(l1: np.ndarray, l2: np.ndarray) -> np.ndarray:
    x = cross_rows(l1, l2)
    if abs(x[2]) < 1e-12:
        return np.array([np.nan, np.nan])
    return x[:2] / x[2]


@dataclass(frozen=True)
class SideLines:
    """The per-side line fits: ``lines`` 4 x ((3,) undistorted px line, |l[:2]| = 1, or
    None), ``inliers`` 4 x (Mi,) bool over the side's edge points, ``points_u`` 4 x (Mi, 2)
    the edge points undistorted, ``quality`` (4,), ``ok`` (4,) bool (a good own line)."""

    lines: tuple
    inliers: tuple
    points_u: tuple
    quality: np.ndarray
    ok: np.ndarray

    def without(self, s: int) -> "SideLines":
        """These lines with side ``s`` dropped (no line, quality 0, not ok)."""
        lines, quality, ok = list(self.lines), self.quality.copy(), self.ok.copy()
        lines[s], quality[s], ok[s] = None, 0.0, False
        return SideLines(tuple(lines), self.inliers, self.points_u, quality, ok)


def fit_side_lines(samples: list, geo: Geometry, cfg: RefineConfig) -> SideLines:
    """A robust line per side through its undistorted edge points (:func:`_fit_line`)."""
    lines, inl, pts_u_all, side_q = [None] * 4, [None] * 4, [None] * 4, np.zeros(4)
    side_ok = np.zeros(4, bool)
    counts = [len(smp.points) for smp in samples]
    all_u = geo.undist(np.concatenate([smp.points for smp in samples])) if sum(counts) else np.zeros((0, 2))
    splits = np.split(all_u, np.cumsum(counts)[:-1])
    for s, smp in enumerate(samples):
        if len(smp.points) < max(3, int(np.ceil(cfg.min_inlier_frac * smp.n))):
            pts_u_all[s] = np.zeros((0, 2))
            inl[s] = np.zeros(0, bool)
            continue
        pu = splits[s]
        pts_u_all[s] = pu
        line, mask = _fit_line(pu, cfg)
        inl[s] = mask
        if line is None:
            continue
        frac = mask.sum() / smp.n
        if smp.edge_width > cfg.max_edge_width_px:
            continue  # heavy motion blur: the edge's centre is not measurable in the band
        if frac >= cfg.min_inlier_frac and mask.sum() >= 3:
            threshold = cfg.min_contrast if smp.threshold is None else smp.threshold
            lines[s] = line
            side_ok[s] = True
            side_q[s] = min(1.0, frac / 0.8) * min(1.0, smp.contrast / (2 * threshold))
    return SideLines(tuple(lines), tuple(inl), tuple(pts_u_all), side_q, side_ok)


def start_corners(sides: SideLines, coarse_u: np.ndarray, cfg: RefineConfig) -> np.ndarray:
    """(4, 2) PnP start: the line intersections where both lines exist, else the coarse corners
    (close to the optimum: the planar-pose cost has a curved, flat valley that Gauss-Newton
    walks slowly)."""
    start_u = coarse_u.copy()
    for k in range(4):
        l1, l2 = sides.lines[(k - 1) % 4], sides.lines[k]
        if l1 is not None and l2 is not None:
            x = intersect(l1, l2)
            if np.all(np.isfinite(x)) and np.linalg.norm(x - coarse_u[k]) < 3 * cfg.max_shift_px:
                start_u[k] = x
    return start_u


def corner_support(samples, sides: SideLines, s: int, at_start: bool, cfg: RefineConfig) -> float:
    """Fraction of inliers of side ``s`` near its start (or end) corner."""
    smp = samples[s]
    if not sides.ok[s] or len(smp.t) == 0:
        return 0.0
    tt = smp.t
    near = tt <= cfg.near_frac if at_start else tt >= 1 - cfg.near_frac
    n_near = max(1, int(round(smp.n * (cfg.near_frac - cfg.t_margin) / (1 - 2 * cfg.t_margin))))
    return float(np.sum(sides.inliers[s][near])) / n_near
