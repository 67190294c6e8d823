"""Edge refinement, step 4: the gate's pose fitted to the edge points of the good sides.

Gauss-Newton on the distances of the undistorted edge points to the projected
silhouette edges of the frame (the back or front edge of each bar, by visibility), from
PnP on the coarse corners, with a weak prior on them. Internal to
:mod:`gatepose.runtime.refine.edge`.
"""

from __future__ import annotations

import numpy as np

from gatepose.gate import GateModel
from gatepose.geometry import axis_angle_to_matrix, skew
from gatepose.runtime.refine.edge_config import RefineConfig
from gatepose.runtime.refine.edge_lines import SideLines, cross_rows, intersect
from gatepose.runtime.refine.edge_sampling import Geometry

__all__ = ["PoseModel", "R_G_L", "depth_correction", "fit_gate_pose", "init_pose", "lines_from_pose", "project"]

# Local fitting frame of the gate: u right, v down (as in the image for a camera in
# front), w along the gate normal away from the camera. u = -y, v = -z, w = x of the
# gate frame (a proper rotation), so tl = (-a, -a, 0), tr = (a, -a, 0), ...
R_G_L = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # gate <- local
_EV_IN, _EV_OUT = 0.5, 0.25  # strip test: edge found inside / outside by a strip width
_I3x4 = np.broadcast_to(np.eye(3), (4, 3, 3))
_POSE_ITERS = 5  # Gauss-Newton steps per fit (it stops earlier once converged)


class PoseModel:
    """The gate's inner silhouette edges in the local frame (u right, v down, w back)."""

    def __init__(self, gate: GateModel):
        a = gate.inner_side / 2
        self.a = a
        self.d = gate.depth / 2
        self.mid = np.array([[-a, -a, 0], [a, -a, 0], [a, a, 0], [-a, a, 0]], float)
        # Sides whose measured edge is the inner face's front edge (face -> front face)
        # although the face is visible: its silhouette against the background was too
        # faint (set by the fit, see refine_corners_full).
        self.front_override = np.zeros(4, bool)

    def visible_faces(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(4,) bool: is each bar's inner face (top, right, bottom, left) seen by the camera."""
        C = -R.T @ t
        a = self.a
        return np.array([C[1] > -a, C[0] < a, C[1] < a, C[0] > -a])

    def side_lines_3d(self, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(4, 2, 3) end points (local frame) of each side's visible silhouette edge.

        A bar's inner face is seen when the camera is on the opening's side of it; the
        opening's boundary is then the bar's back edge (w = +d), otherwise its front edge.
        """
        d = self.d
        vis = self.visible_faces(R, t)  # top, right, bottom, left
        w = np.where(vis & ~self.front_override, d, -d)
        m = self.mid
        ends = np.stack([m, np.roll(m, -1, 0)], 1).copy()  # (4, 2, 3) side s: corner s -> s+1
        ends[:, :, 2] = w[:, None]
        return ends


def lines_from_pose(K, R, t, ends):
    """Projected lines (4, 3) (undistorted px, |l[:2]| = 1) and their jacobians (4, 3, 6)."""
    A = ends[:, 0] @ R.T + t  # (4, 3) camera frame
    B = ends[:, 1] @ R.T + t
    a, b = A @ K.T, B @ K.T
    l = cross_rows(a, b)
    # dl = -[b]x K dA + [a]x K dB, dP = [-[P]x, I] delta
    dA = np.concatenate([-skew(A), _I3x4], -1)
    dB = np.concatenate([-skew(B), _I3x4], -1)
    J = -skew(b) @ (K @ dA) + skew(a) @ (K @ dB)
    return l, J


def _fit_pose(geo: Geometry, model: PoseModel, pose, pts_u, sides, prior_u, prior_w, cfg: RefineConfig):
    """Gauss-Newton from ``pose`` (R, t) on edge-point-to-projected-line distances (+ corner prior).

    ``pts_u``: (Mi, 2) undistorted edge points of each side in ``sides``; ``prior_u`` (4, 2)
    the coarse corners, ``prior_w`` (4,) their weights. Returns R, t, the pose's lines (4, 3)
    and the per-side median residual (4,) (inf for sides without points).
    """
    R, t = pose
    K = geo.K
    P = np.concatenate([np.concatenate([p, np.ones((len(p), 1))], 1) for p in pts_u]) if pts_u else np.zeros((0, 3))
    sid = np.concatenate([np.full(len(p), s) for p, s in zip(pts_u, sides)]).astype(int) if pts_u else np.zeros(0, int)
    lam = 1e-10  # tiny ridge only: Marquardt damping would stall along the tilt valley
    for _ in range(_POSE_ITERS):
        ends = model.side_lines_3d(R, t)
        l, Jl = lines_from_pose(K, R, t, ends)
        n = np.linalg.norm(l[:, :2], axis=1)
        ls, Js, ns = l[sid], Jl[sid], n[sid]
        lp = np.sum(ls * P, axis=1)
        r = lp / ns
        drdl = P / ns[:, None] - (lp / ns ** 3)[:, None] * np.concatenate([ls[:, :2], np.zeros((len(ls), 1))], 1)
        J = np.einsum("ni,nij->nj", drdl, Js)
        # Huber weights; the threshold follows the residuals down while far from the
        # optimum (plain IRLS-Huber converges only linearly from a 4 px start).
        kh = max(cfg.inlier_px, 2.0 * float(np.median(np.abs(r)))) if len(r) else cfg.inlier_px
        w = np.where(np.abs(r) <= kh, 1.0, kh / np.maximum(np.abs(r), 1e-12))
        # Corner prior: projected mid-plane corners near the coarse ones.
        Pc = model.mid @ R.T + t
        z = Pc[:, 2:3]
        q = (Pc @ K.T)[:, :2] / z
        rq = (q - prior_u).ravel()
        dq = np.zeros((4, 2, 3))
        dq[:, 0, 0] = K[0, 0] / z[:, 0]
        dq[:, 0, 1] = K[0, 1] / z[:, 0]
        dq[:, 0, 2] = -(q[:, 0] - K[0, 2]) / z[:, 0]
        dq[:, 1, 1] = K[1, 1] / z[:, 0]
        dq[:, 1, 2] = -(q[:, 1] - K[1, 2]) / z[:, 0]
        dP = np.concatenate([-skew(Pc), _I3x4], -1)
        Jq = (dq @ dP).reshape(8, 6)
        wq = np.repeat(prior_w, 2) / cfg.prior_sigma_px ** 2
        Hm = J.T @ (w[:, None] * J) + Jq.T @ (wq[:, None] * Jq)
        g = J.T @ (w * r) + Jq.T @ (wq * rq)
        Hm = Hm + lam * np.diag(np.diag(Hm) + 1e-9)
        try:
            delta = -np.linalg.solve(Hm, g)
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(delta)):
            break
        dR = axis_angle_to_matrix(delta[:3])
        R = dR @ R
        t = dR @ t + delta[3:]
        if np.abs(delta).max() < 1e-5:  # rad / m: far below a tenth of a pixel's worth
            break
    ends = model.side_lines_3d(R, t)
    l, _ = lines_from_pose(K, R, t, ends)
    l = l / np.linalg.norm(l[:, :2], axis=1, keepdims=True)
    med = np.full(4, np.inf)
    for s in range(4):
        m = sid == s
        if m.any():
            med[s] = float(np.median(np.abs(P[m] @ l[s])))
    return R, t, l, med


def init_pose(geo: Geometry, model: PoseModel, coarse_u: np.ndarray):
    """PnP (IPPE, ideal pinhole) of the mid-plane corners; None when it fails or is behind."""
    import cv2

    try:
        ok, rvec, tvec = cv2.solvePnP(model.mid, coarse_u.astype(np.float64), geo.K, None,
                                      flags=cv2.SOLVEPNP_IPPE)
    except cv2.error:
        return None
    if not ok:
        return None
    R, _ = cv2.Rodrigues(rvec)
    t = tvec.reshape(3)
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))) or np.any((model.mid @ R.T + t)[:, 2] <= 0.05):
        return None
    return R, t


def project(K, R, t, P):
    Pc = P @ R.T + t
    q = Pc @ K.T
    return q[:, :2] / q[:, 2:3]


def _front_edges(geo: Geometry, model: PoseModel, pose, pose_lines, use, samples, coarse_u,
                 cfg: RefineConfig) -> np.ndarray:
    """(4,) bool: the sides whose edge found is the inner face's front edge, not the silhouette.

    A side with a visible inner face shows two edges, the silhouette and, a strip width w
    farther out, the face -> front-face edge. If the edge found has another edge w *inside*
    it and none w outside, it is the front one (the silhouette was the fainter).
    """
    R, t = pose
    vis = model.visible_faces(R, t)
    model.front_override[:] = False
    fr = model.side_lines_3d(R, t).copy()
    fr[:, :, 2] = -model.d
    lf, _ = lines_from_pose(geo.K, R, t, fr)
    lf = lf / np.linalg.norm(lf[:, :2], axis=1, keepdims=True)
    switch = np.zeros(4, bool)
    for s_ in use:
        smp = samples[s_]
        if not vis[s_] or smp.offsets is None or len(smp.offsets) < 3:
            continue
        # strip width: distance between the two lines at the side's middle (px)
        mid_pt = 0.5 * (coarse_u[s_] + coarse_u[(s_ + 1) % 4])
        w_strip = abs(float(np.r_[mid_pt, 1.0] @ pose_lines[s_] - np.r_[mid_pt, 1.0] @ lf[s_]))
        if w_strip < cfg.strip_min_px:
            continue
        ev = []
        for sign in (-1.0, 1.0):
            tgt = smp.offsets + sign * w_strip
            win = np.abs(smp.offset_grid[None, :] - tgt[:, None]) <= 0.75
            ev.append(float(np.mean(np.any(win & (smp.strength_map >= 1.0), axis=1))))
        switch[s_] = ev[0] >= _EV_IN and ev[1] < _EV_OUT
    return switch


def fit_gate_pose(geo: Geometry, model: PoseModel, pose, sides: SideLines, samples, coarse_u, in_model,
                   cfg: RefineConfig):
    """(pose (R, t) or None, pose_lines (4, 3) or None, sides): the pose fitted to the edge
    points of the good sides; the most inconsistent side is dropped and the pose refitted
    (once), and sides that see the front edge are switched (``model.front_override``)."""
    if pose is None or sides.ok.sum() < 3:
        return pose, None, sides
    R, t = pose
    for _ in range(2):  # fit, drop the most inconsistent side, refit
        use = [s for s in range(4) if sides.ok[s]]
        pts = [sides.points_u[s][sides.inliers[s]] for s in use]
        prior_w = in_model.astype(float)
        R1, t1, pl, med = _fit_pose(geo, model, (R, t), pts, use, coarse_u, prior_w, cfg)
        bad = [s for s in use if med[s] > cfg.consistency_px]
        if not bad:
            switch = _front_edges(geo, model, (R1, t1), pl, use, samples, coarse_u, cfg)
            if switch.any():
                model.front_override[:] = switch
                R2, t2, pl2, med2 = _fit_pose(geo, model, (R1, t1), pts, use, coarse_u, prior_w, cfg)
                if np.median([med2[s_] for s_ in use]) <= 1.5 * np.median([med[s_] for s_ in use]) + 0.1:
                    R1, t1, pl, med = R2, t2, pl2, med2
                else:
                    model.front_override[:] = False
            return (R1, t1), pl, sides
        sides = sides.without(max(bad, key=lambda s: med[s]))
        if sides.ok.sum() < 3:
            break
    return pose, None, sides


def depth_correction(geo: Geometry, model: PoseModel, pose, pose_lines) -> np.ndarray:
    """(4, 2) undistorted px: mid-plane corner minus the silhouette lines' intersection, by the pose."""
    delta = np.zeros((4, 2))
    if pose is None:
        return delta
    R, t = pose
    if pose_lines is None:
        l, _ = lines_from_pose(geo.K, R, t, model.side_lines_3d(R, t))
        pose_lines = l / np.linalg.norm(l[:, :2], axis=1, keepdims=True)
    mid_u = project(geo.K, R, t, model.mid)
    for k in range(4):
        x = intersect(pose_lines[(k - 1) % 4], pose_lines[k])
        if np.all(np.isfinite(x)):
            delta[k] = mid_u[k] - x
    return delta
