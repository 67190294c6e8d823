"""Gate pose from its 4 inner corners by PnP (thesis 4.6), exact on the wide TII lens.

Pipeline of :func:`estimate_gate_poses` (all gates of a frame in one pass; the single-gate
:func:`estimate_gate_pose` is the same with one gate):

1. Validate the input (4 finite corners, all visible, no repeated or collinear corners,
   inside the radius the calibration models), as array operations over all gates.
   Anything else returns ``GatePose.rejected(reason)``; the per-frame loop never sees an
   exception.
2. Undistort the pixels exactly (``Camera.undistort_points``: Newton on the full
   plumb-bob model, one call for every corner of the frame; OpenCV's fixed-point
   ``undistortPoints`` is only approximate on this lens) and solve
   ``cv2.SOLVEPNP_IPPE_SQUARE`` in normalised coordinates (identity K, no distortion).
   IPPE returns up to two solutions (the planar ambiguity); both are kept.
3. Refine each candidate with ``cv2.solvePnPRefineLM`` on the *full distorted model* in
   pixels (K and the 5 distortion coefficients): the true pixel reprojection error, one
   OpenCV call per candidate (two per gate: its fixed cost, ~0.05-0.1 ms a call, is the
   floor of this function; a vectorised refinement in numpy was measured and not kept,
   docs/results.md, issue 17). A candidate whose IPPE pose already re-projects within
   ``PnPConfig.refine_above_px`` is not refined (noise-free input: exact already).
   The candidate with the smaller pixel error wins. An accepted pose carries how near
   its corners come to the image border (``GatePose.border_px``, :func:`image_border_px`):
   a mapper can tell a gate cut off by the image edge.

Frames (``docs/frames.md``): ``T_c_g`` maps gate-frame points (x = gate normal, y left,
z up, origin at the opening's centre) to the camera frame (OpenCV RDF). IPPE_SQUARE
wants the square in its own ``q`` frame, z = 0 plane, corners in OpenCV's fixed order
``(-s/2, s/2, 0), (s/2, s/2, 0), (s/2, -s/2, 0), (-s/2, -s/2, 0)``; that order matches
our tl, tr, br, bl under the fixed rotation :data:`R_G_Q` (q x -> gate -y, q y -> gate z,
q z -> gate -x), so ``T_c_g = T_c_q @ T_q_g``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from gatepose.camera import Camera
from gatepose.containers import GatePose
from gatepose.gate import GateModel
from gatepose.geometry import axis_angle_to_matrix, se3

__all__ = ["estimate_gate_pose", "estimate_gate_poses", "image_border_px", "PnPConfig", "R_G_Q",
           "square_object_points", "reprojection_error_px"]

#: Rotation taking IPPE_SQUARE's square frame q to the gate frame g (columns: q axes in g).
R_G_Q = np.array([[0.0, 0.0, -1.0],
                  [-1.0, 0.0, 0.0],
                  [0.0, 1.0, 0.0]])
_T_Q_G = se3(R_G_Q.T, np.zeros(3))
_I3, _ZERO5 = np.eye(3), np.zeros(5)


@dataclass(frozen=True)
class PnPConfig:
    """Thresholds of the input checks of :func:`estimate_gate_pose`.

    Attributes:
        min_corner_distance_px: two corners closer than this are "repeated".
        min_angle_deg: a corner whose interior angle (in undistorted coordinates) is
            below this, or above 180 minus it, makes the quadrilateral degenerate
            (three corners collinear). A square seen at grazing incidence still has
            angles well inside (5, 175) deg.
        max_undistort_residual_px: the undistorted corner must re-project onto the input
            pixel to within this; otherwise the pixel lies outside the radius the
            calibration models.
        lm_iterations: cap of the pixel-space refinement's iterations.
        refine_above_px: an IPPE pose whose RMS pixel error is at most this is kept as it
            is (refinement could not move it by more than rounding).
    """

    min_corner_distance_px: float = 1.0
    min_angle_deg: float = 3.0
    max_undistort_residual_px: float = 1e-3
    lm_iterations: int = 50
    refine_above_px: float = 1e-9


def square_object_points(side: float) -> np.ndarray:
    """IPPE_SQUARE's object points (4, 3) in its q frame (z = 0), OpenCV's fixed order."""
    h = side / 2
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def reprojection_error_px(T_c_g: np.ndarray, corners_px: np.ndarray, camera: Camera,
                          gate_model: GateModel) -> float:
    """RMS pixel distance (float) between ``corners_px`` (4, 2) and the projected gate corners."""
    P_c = gate_model.inner_corners() @ T_c_g[:3, :3].T + T_c_g[:3, 3]
    pix, ok = camera.project(P_c, require_in_image=False)
    if not np.all(ok):
        return float("inf")
    return float(np.sqrt(np.mean(np.sum((pix - corners_px) ** 2, axis=1))))


# ---------------------------------------------------------------- input checks

def _geometry_reasons(c: np.ndarray, xy_n: np.ndarray, cfg: PnPConfig) -> np.ndarray:
    """Rejection reason per gate ("" = fine) for corners ``c`` (D, 4, 2) px and ``xy_n`` (D, 4, 2)."""
    out = np.full(len(c), "", dtype=object)
    if len(c) == 0:
        return out
    iu, ju = np.triu_indices(4, 1)
    d = np.linalg.norm(c[:, iu] - c[:, ju], axis=-1)
    repeated = d.min(axis=1) < cfg.min_corner_distance_px
    # interior angles of the quadrilateral in undistorted (perspective) coordinates
    a = np.roll(xy_n, 1, axis=1) - xy_n  # previous corner - this one
    b = np.roll(xy_n, -1, axis=1) - xy_n  # next corner - this one
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    ang = np.arccos(np.clip(cos, -1.0, 1.0))
    lo = np.deg2rad(cfg.min_angle_deg)
    collinear = np.any((ang < lo) | (ang > np.pi - lo), axis=1)
    sign = np.sign(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])
    convex = np.all(sign == sign[:, :1], axis=1)
    out[~convex] = "not a convex quadrilateral"
    out[collinear] = "collinear corners"
    out[repeated] = "repeated corners"
    return out


def _input_reasons(c: np.ndarray, vis: np.ndarray | None, camera: Camera, cfg: PnPConfig
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(reason per gate (D,) "" = fine, undistorted corners (D, 4, 2) NaN where rejected early)."""
    reasons = np.full(len(c), "", dtype=object)
    finite = np.all(np.isfinite(c), axis=(1, 2))
    if vis is not None:
        reasons[~np.all(np.nan_to_num(vis, nan=0.0) > 0, axis=1)] = "fewer than 4 visible corners"
    reasons[~finite] = "non-finite corners"
    xy_n = np.full_like(c, np.nan)
    live = np.flatnonzero(reasons == "")
    if len(live) == 0:
        return reasons, xy_n
    xy = camera.undistort_points(c[live].reshape(-1, 2), group=4).reshape(-1, 4, 2)
    xy_n[live] = xy
    with np.errstate(invalid="ignore"):
        inside = np.all(np.isfinite(xy), axis=(1, 2)) & (np.sum(xy**2, axis=2).max(axis=1) < camera.r2_max)
        resid = np.linalg.norm(camera.distort_normalized(xy.reshape(-1, 2)).reshape(-1, 4, 2) - c[live], axis=2)
        inside &= np.all(resid <= cfg.max_undistort_residual_px, axis=1)
    geo = _geometry_reasons(c[live], xy, cfg)
    reasons[live] = np.where(inside, geo, "outside calibrated radius")
    return reasons, xy_n


def _solve_ippe(xy_n: np.ndarray, side: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """IPPE_SQUARE's solutions ``[(rvec (3,), tvec (3,), RMS error in normalised units), ...]``
    for undistorted corners (4, 2)."""
    import cv2

    try:
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(square_object_points(side), xy_n.reshape(4, 1, 2), _I3, _ZERO5,
                                                    flags=cv2.SOLVEPNP_IPPE_SQUARE)
    except cv2.error:
        return []
    errs = np.asarray(errs, float).reshape(-1) if errs is not None else np.zeros(0)
    return [(np.asarray(rvecs[i], float).reshape(3), np.asarray(tvecs[i], float).reshape(3),
             float(errs[i]) if i < len(errs) else float("inf")) for i in range(int(n))]


# ---------------------------------------------------------------- refinement

def _refine_lm(corners_px: np.ndarray, camera: Camera, side: float, rvec: np.ndarray, tvec: np.ndarray,
               iterations: int) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, iterations, 1e-12)
    r, t = cv2.solvePnPRefineLM(square_object_points(side), corners_px.reshape(4, 1, 2).astype(float),
                                np.asarray(camera.K, float), np.asarray(camera.dist, float),
                                rvec.reshape(3, 1).copy(), tvec.reshape(3, 1).copy(), crit)
    return np.asarray(r, float).reshape(3), np.asarray(t, float).reshape(3)


def _candidate_errors(gi: np.ndarray, rvecs: np.ndarray, tvecs: np.ndarray, c: np.ndarray, camera: Camera,
                      gate_model: GateModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(T_c_g (M, 4, 4), RMS pixel error (M,) (inf where a corner does not project),
    in front (M,) bool)`` of candidate poses (rvecs, tvecs (M, 3), q frame) of gates ``gi``."""
    T_c_q = np.zeros((len(gi), 4, 4))
    T_c_q[:, :3, :3], T_c_q[:, :3, 3], T_c_q[:, 3, 3] = axis_angle_to_matrix(rvecs), tvecs, 1.0
    T_c_g = T_c_q @ _T_Q_G
    P = np.einsum("mij,pj->mpi", T_c_g[:, :3, :3], gate_model.inner_corners()) + T_c_g[:, None, :3, 3]
    with np.errstate(invalid="ignore"):
        front = np.all(np.isfinite(T_c_g), axis=(1, 2)) & np.all(P[..., 2] > 1e-6, axis=1)
    pix, ok = camera.project(P.reshape(-1, 3), require_in_image=False)
    ok = ok.reshape(-1, 4).all(axis=1)
    d2 = np.sum((pix.reshape(-1, 4, 2) - c[gi]) ** 2, axis=2)
    err = np.where(ok, np.sqrt(np.mean(np.where(ok[:, None], d2, 0.0), axis=1)), np.inf)
    return T_c_g, err, front


def _best_pose(c: np.ndarray, xy_n: np.ndarray, camera: Camera, gate_model: GateModel, cfg: PnPConfig
               ) -> list[GatePose]:
    """Per gate of corners ``c`` (D, 4, 2), undistorted ``xy_n`` (D, 4, 2): the IPPE solutions,
    each refined on the pixels unless it re-projects within ``cfg.refine_above_px`` already,
    and the one with the smaller pixel error (the first on ties, as IPPE orders them)."""
    side = gate_model.inner_side
    gi, rv, tv, e0 = [], [], [], []
    for k in range(len(c)):
        for rvec, tvec, err_n in _solve_ippe(xy_n[k], side):
            if np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec)):
                gi.append(k)
                rv.append(rvec)
                tv.append(tvec)
                e0.append(err_n)
    if not gi:
        return [GatePose.rejected("no PnP solution")] * len(c)
    gi, rv, tv = np.array(gi), np.array(rv), np.array(tv)
    # IPPE's own error is in normalised units; the focal makes it (about) pixels
    err0 = np.asarray(e0) * float(max(abs(camera.K[0, 0]), abs(camera.K[1, 1])))
    for j in np.flatnonzero(~(err0 <= cfg.refine_above_px)):  # NaN/inf: refine too
        try:
            rv[j], tv[j] = _refine_lm(c[gi[j]], camera, side, rv[j], tv[j], cfg.lm_iterations)
        except Exception:  # cv2.error on a numerically broken start: keep the IPPE pose
            pass
    T_c_g, err, front = _candidate_errors(gi, rv, tv, c, camera, gate_model)
    out = []
    for k in range(len(c)):
        rows = np.flatnonzero((gi == k) & front)
        if len(rows) == 0:
            out.append(GatePose.rejected("behind camera" if np.any(gi == k) else "no PnP solution"))
            continue
        j = rows[np.argmin(err[rows])]
        out.append(GatePose(T_c_g[j], float(err[j]), ok=True, reason="") if np.isfinite(err[j])
                   else GatePose.rejected("outside calibrated radius"))
    return out


# ---------------------------------------------------------------- pose

def estimate_gate_poses(corners_px: np.ndarray, camera: Camera, gate_model: GateModel,
                        visibility: np.ndarray | None = None, config: PnPConfig | None = None
                        ) -> list[GatePose]:
    """Poses of many gates in the camera frame from their inner corners, in one pass.

    Args:
        corners_px: (D, 4, 2) distorted pixels, each gate's order tl, tr, br, bl as seen.
        camera: intrinsics and distortion of the image.
        gate_model: gives the inner side ``s``.
        visibility: optional (D, 4); a corner counts as visible when its value is > 0. As
            in the thesis (Algorithm 1, line 10) all 4 must be visible.
        config: thresholds (:class:`PnPConfig`).

    Returns:
        D ``GatePose`` objects, each as :func:`estimate_gate_pose` returns it.
    """
    cfg = config or PnPConfig()
    c = np.asarray(corners_px, dtype=float).reshape(-1, 4, 2)
    vis = None if visibility is None else np.asarray(visibility, dtype=float).reshape(len(c), 4)
    reasons, xy_n = _input_reasons(c, vis, camera, cfg)
    live = np.flatnonzero(reasons == "")
    out = [GatePose.rejected(str(r)) for r in reasons]
    if len(live):
        border = image_border_px(c[live], camera.width, camera.height)
        for k, b, p in zip(live, border, _best_pose(c[live], xy_n[live], camera, gate_model, cfg)):
            out[k] = dataclasses.replace(p, border_px=float(b)) if p.ok else p
    return out


def image_border_px(corners_px: np.ndarray, width: int, height: int) -> np.ndarray:
    """(D,) how near each gate's corners (D, 4, 2) come to the border of a ``width`` x
    ``height`` image (px; negative outside it): the smallest of ``x``, ``y``,
    ``width - 1 - x`` and ``height - 1 - y`` over the 4 corners."""
    c = np.asarray(corners_px, dtype=float).reshape(-1, 4, 2)
    d = np.stack([c[..., 0], c[..., 1], width - 1 - c[..., 0], height - 1 - c[..., 1]], axis=-1)
    return d.min(axis=(1, 2))


def estimate_gate_pose(corners_px: np.ndarray, camera: Camera, gate_model: GateModel,
                       visibility: np.ndarray | None = None, config: PnPConfig | None = None) -> GatePose:
    """Pose of a gate in the camera frame from its 4 inner corners.

    Args:
        corners_px: (4, 2) distorted pixels, order tl, tr, br, bl as seen in the image.
        camera: intrinsics and distortion of the image.
        gate_model: gives the inner side ``s``.
        visibility: optional (4,); a corner counts as visible when its value is > 0
            (COCO flags 1/2, or a 0/1 mask the caller derived from corner confidences).
            As in the thesis (Algorithm 1, line 10) all 4 must be visible.
        config: input-check thresholds (:class:`PnPConfig`).

    Returns:
        ``GatePose`` with ``T_c_g`` (4, 4) and the RMS reprojection error in pixels, or
        ``GatePose.rejected(reason)`` (reasons: ``"bad shape"``, ``"non-finite corners"``,
        ``"fewer than 4 visible corners"``, ``"repeated corners"``, ``"collinear corners"``,
        ``"not a convex quadrilateral"``, ``"outside calibrated radius"``,
        ``"no PnP solution"``, ``"behind camera"``). Never raises on bad values.
    """
    try:
        c = np.asarray(corners_px, dtype=float)
    except (TypeError, ValueError):
        return GatePose.rejected("bad shape")
    if c.shape != (4, 2):
        return GatePose.rejected("bad shape")
    if visibility is not None:
        v = np.asarray(visibility, dtype=float).reshape(-1)
        if v.shape != (4,):
            return GatePose.rejected("fewer than 4 visible corners") if np.all(np.isfinite(c)) \
                else GatePose.rejected("non-finite corners")
        visibility = v[None]
    return estimate_gate_poses(c[None], camera, gate_model, visibility, config)[0]
