"""Gate pose from its 4 inner corners by PnP (thesis 4.6), exact on the wide TII lens.

Pipeline of :func:`estimate_gate_poses` (all gates of a frame in one pass; the single-gate
:func:`estimate_gate_pose` is the same with one gate):

1. Validate the input (4 finite corners, all visible, no repeated or collinear corners,
   inside the radius the calibration models), per gate on Python floats (a frame has a
   few gates; numpy would pay per operation). A gate with a corner beyond anything the
   lens model reaches (:func:`_lens_reach2`) is rejected before its undistortion.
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

from dataclasses import dataclass
from math import copysign, inf, isfinite, nan, sqrt

import numpy as np

from gatepose.camera import _Z_MIN, Camera
from gatepose.containers import GatePose
from gatepose.gate import GateModel
from gatepose.geometry import se3

__all__ = ["estimate_gate_pose", "estimate_gate_poses", "image_border_px", "PnPConfig", "R_G_Q",
           "square_object_points", "reprojection_error_px"]

#: Rotation taking IPPE_SQUARE's square frame q to the gate frame g (columns: q axes in g).
R_G_Q = np.array([[0.0, 0.0, -1.0],
                  [-1.0, 0.0, 0.0],
                  [0.0, 1.0, 0.0]])
_T_Q_G = se3(R_G_Q.T, np.zeros(3))
_I3, _ZERO5 = np.eye(3), np.zeros(5)
_I3_ROWS = np.eye(3).tolist()
_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))  # np.triu_indices(4, 1)
_OBJECT_POINTS: dict[float, np.ndarray] = {}
_REJECTED: dict[str, "GatePose"] = {}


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
#
# A frame has a few gates, and numpy costs ~1-2 us per operation whatever the size, so the
# per-gate arithmetic below runs on Python floats: the same IEEE operations in the same order
# as the array code it replaced (sums of 2 and 4 terms left to right, as numpy reduces them),
# so the same bits and the same decisions. Transcendental functions (arccos, Rodrigues' sin
# and cos) and numpy's matrix products stay numpy calls, one per frame.

def _camera_constants(camera: Camera) -> tuple:
    """(fx, skew, cx, fy, cy, k1, k2, p1, p2, k3) of ``camera`` as Python floats."""
    (fx, skew, cx), (_, fy, cy) = camera.K[:2].tolist()
    return (fx, skew, cx, fy, cy, *camera.dist.tolist())


def _distort(x: float, y: float, cc: tuple) -> tuple[float, float]:
    """Pixel of normalised undistorted ``(x, y)``: :meth:`Camera.distort_normalized` on floats."""
    fx, skew, cx, fy, cy, k1, k2, p1, p2, k3 = cc
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return fx * xd + skew * yd + cx, fy * yd + cy


def _inside_radius(corners: list, xy: list, r2_max: float, cc: tuple, cfg: PnPConfig) -> bool:
    """Whether a gate's undistorted corners ``xy`` (4 x [x, y]) are finite, inside the calibrated
    radius and re-project onto its pixels ``corners`` (4 x [u, v]) within the residual bound."""
    for (u, v), (x, y) in zip(corners, xy):
        if not (isfinite(x) and isfinite(y)) or not x * x + y * y < r2_max:
            return False
        pu, pv = _distort(x, y, cc)
        du, dv = pu - u, pv - v
        if not sqrt(du * du + dv * dv) <= cfg.max_undistort_residual_px:
            return False
    return True


def _lens_reach2(camera: Camera, cc: tuple, cfg: PnPConfig) -> float:
    """Squared radius, in normalised distorted coordinates, beyond which no point inside the
    calibrated radius re-projects within ``cfg.max_undistort_residual_px`` (inf: no limit).

    For ``r^2 < r2_max`` the radial part ``r (1 + k1 r^2 + k2 r^4 + k3 r^6)`` increases with
    ``r`` (``r2_max`` is where it stops), so it stays below its value at ``r2_max``; the
    tangential part is at most ``4 (|p1| + |p2|) r^2``; the residual adds its pixels over the
    focals; a relative and an absolute 1e-9 cover rounding."""
    r2m = camera.r2_max
    fx, skew, _, fy, _, k1, k2, p1, p2, k3 = cc
    eps = cfg.max_undistort_residual_px
    reach = (sqrt(r2m) * abs(1 + r2m * (k1 + r2m * (k2 + r2m * k3))) + 4 * (abs(p1) + abs(p2)) * r2m
             + eps / fy + (eps + abs(skew) * eps / fy) / fx) if isfinite(r2m) else inf
    reach = reach * (1 + 1e-9) + 1e-9
    return reach * reach if reach == reach else inf


def _beyond(u: float, v: float, cc: tuple, reach2: float) -> bool:
    """Whether pixel ``(u, v)``'s normalised distorted coordinates lie beyond ``sqrt(reach2)``."""
    fx, skew, cx, fy, cy = cc[:5]
    y = (v - cy) / fy
    x = (u - cx - skew * y) / fx
    return x * x + y * y > reach2


def _divide(a: float, b: float) -> float:
    """``a / b`` as numpy divides (no exception at ``b == 0``)."""
    if b != 0.0:
        return a / b
    return nan if a == 0.0 or a != a else copysign(inf, a) * copysign(1.0, b)


def _geometry_reasons(corners: list, xy: list, cfg: PnPConfig) -> list[str]:
    """Rejection reason per gate ("" = fine) for finite corners (D x 4 x [u, v]) px and their
    undistorted ``xy`` (D x 4 x [x, y]): repeated corners (pixels), then collinear corners
    (interior angles, undistorted), then not convex."""
    cosines, reasons, convex = [], [], []
    for c4, q in zip(corners, xy):
        dmin = min(sqrt((c4[i][0] - c4[j][0]) * (c4[i][0] - c4[j][0]) + (c4[i][1] - c4[j][1]) * (c4[i][1] - c4[j][1]))
                   for i, j in _PAIRS)
        reasons.append("repeated corners" if dmin < cfg.min_corner_distance_px else "")
        signs = []
        for i in range(4):
            (px, py), (x, y), (nx, ny) = q[i - 1], q[i], q[(i + 1) % 4]
            a0, a1, b0, b1 = px - x, py - y, nx - x, ny - y
            cos = _divide(a0 * b0 + a1 * b1, sqrt(a0 * a0 + a1 * a1) * sqrt(b0 * b0 + b1 * b1))
            cosines.append(min(max(cos, -1.0), 1.0))
            cross = a0 * b1 - a1 * b0
            signs.append((cross > 0) - (cross < 0))
        convex.append(signs.count(signs[0]) == 4)
    if not reasons:
        return reasons
    ang = np.arccos(np.array(cosines)).reshape(-1, 4)
    lo = np.deg2rad(cfg.min_angle_deg)
    collinear = np.any((ang < lo) | (ang > np.pi - lo), axis=1).tolist()
    return [r or ("collinear corners" if col else "" if cvx else "not a convex quadrilateral")
            for r, col, cvx in zip(reasons, collinear, convex)]


def _input_reasons(c: np.ndarray, vis: np.ndarray | None, camera: Camera, cfg: PnPConfig
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(reason per gate (D,) "" = fine, undistorted corners (D, 4, 2) NaN where rejected early)."""
    rows = c.tolist()
    reasons = [""] * len(rows)
    vis_rows = vis.tolist() if vis is not None else None
    cc = _camera_constants(camera)
    reach2 = _lens_reach2(camera, cc, cfg)
    live = []
    for k, row in enumerate(rows):
        if not all(isfinite(v) for corner in row for v in corner):
            reasons[k] = "non-finite corners"
        elif vis_rows is not None and not all(v > 0 for v in vis_rows[k]):  # NaN: not visible
            reasons[k] = "fewer than 4 visible corners"
        elif any(_beyond(u, v, cc, reach2) for u, v in row):
            # beyond what the lens model reaches: Newton would not converge (20 steps), and the
            # checks below would reject it
            reasons[k] = "outside calibrated radius"
        else:
            live.append(k)
    xy_n = np.full_like(c, np.nan)
    if live:
        xy = camera.undistort_points(c[live].reshape(-1, 2), group=4).reshape(-1, 4, 2)
        xy_n[live] = xy
        inside = [(k, q) for k, q in zip(live, xy.tolist()) if _inside_radius(rows[k], q, camera.r2_max, cc, cfg)]
        for k in live:
            reasons[k] = "outside calibrated radius"
        geo = _geometry_reasons([rows[k] for k, _ in inside], [q for _, q in inside], cfg)
        for (k, _), reason in zip(inside, geo):
            reasons[k] = reason
    return np.array(reasons, dtype=object), xy_n


def _solve_ippe(xy_n: np.ndarray, side: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """IPPE_SQUARE's solutions ``[(rvec (3,), tvec (3,), RMS error in normalised units), ...]``
    for undistorted corners (4, 2)."""
    import cv2

    try:
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(_object_points(side), xy_n.reshape(4, 1, 2), _I3, _ZERO5,
                                                    flags=cv2.SOLVEPNP_IPPE_SQUARE)
    except cv2.error:
        return []
    errs = np.asarray(errs, float).reshape(-1).tolist() if errs is not None else []
    return [(np.asarray(rvecs[i], float).reshape(3), np.asarray(tvecs[i], float).reshape(3),
             errs[i] if i < len(errs) else inf) for i in range(int(n))]


# ---------------------------------------------------------------- refinement

def _object_points(side: float) -> np.ndarray:
    """:func:`square_object_points` of ``side``, made once (read-only)."""
    q = _OBJECT_POINTS.get(side)
    if q is None:
        q = _OBJECT_POINTS[side] = square_object_points(side)
        q.setflags(write=False)
    return q


def _refine_lm(corners_px: np.ndarray, camera: Camera, side: float, rvec: np.ndarray, tvec: np.ndarray,
               iterations: int) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, iterations, 1e-12)
    r, t = cv2.solvePnPRefineLM(_object_points(side), np.asarray(corners_px, float).reshape(4, 1, 2),
                                camera.K, camera.dist, rvec.reshape(3, 1).copy(), tvec.reshape(3, 1).copy(), crit)
    return r.reshape(3), t.reshape(3)


def _transforms(rvecs: list, tvecs: list) -> np.ndarray:
    """``T`` (M, 4, 4) of rotation vectors and translations (M x [3] lists): the rotation is
    :func:`gatepose.geometry.axis_angle_to_matrix`'s bit for bit (the same operations on
    floats; its sin, cos and ``K @ K`` stay numpy calls, one each for all M)."""
    thetas, axes = [], []
    for a, b, c in rvecs:
        theta = sqrt(a * a + b * b + c * c)  # np.linalg.norm sums left to right
        d = 1.0 if theta < 1e-12 else theta
        thetas.append(theta)
        axes.append((a / d, b / d, c / d))
    Kx = np.array([[[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]] for x, y, z in axes])
    KK = (Kx @ Kx).tolist()
    th = np.array(thetas)
    out = []
    for theta, s, co, K, K2, t in zip(thetas, np.sin(th).tolist(), np.cos(th).tolist(), Kx.tolist(), KK, tvecs):
        if theta < 1e-12:
            R = _I3_ROWS
        else:
            c1 = 1 - co
            R = [[(float(i == j) + s * K[i][j]) + c1 * K2[i][j] for j in range(3)] for i in range(3)]
        out.append([[*R[0], t[0]], [*R[1], t[1]], [*R[2], t[2]], [0.0, 0.0, 0.0, 1.0]])
    return np.array(out, dtype=float).reshape(-1, 4, 4)


def _candidate_errors(gi: list, rvecs: list, tvecs: list, corners: list, camera: Camera,
                      gate_model: GateModel) -> tuple[np.ndarray, list, list]:
    """``(T_c_g (M, 4, 4), RMS pixel error per candidate (inf where a corner does not project),
    in front per candidate)`` of candidate poses (rvecs, tvecs: M x [3] lists, q frame) of gates
    ``gi`` (M,) with pixel corners ``corners`` (per gate 4 x [u, v])."""
    T_c_g = _transforms(rvecs, tvecs) @ _T_Q_G
    P = np.einsum("mij,pj->mpi", T_c_g[:, :3, :3], gate_model.inner_corners()) + T_c_g[:, None, :3, 3]
    finite_T = np.isfinite(T_c_g).all(axis=(1, 2)).tolist()
    cc, r2_max = _camera_constants(camera), camera.r2_max
    err, front = [], []
    for k, fin, pts in zip(gi, finite_T, P.tolist()):
        front.append(fin and all(z > 1e-6 for _, _, z in pts))
        total = 0.0
        for i, ((x, y, z), (u, v)) in enumerate(zip(pts, corners[k])):  # Camera.project, one point
            if not (z > _Z_MIN and isfinite(x) and isfinite(y) and isfinite(z)):
                break
            xn, yn = x / z, y / z
            if not xn * xn + yn * yn < r2_max:
                break
            pu, pv = _distort(xn, yn, cc)
            du, dv = pu - u, pv - v
            total = du * du + dv * dv if i == 0 else total + (du * du + dv * dv)
        else:
            err.append(sqrt(total / 4))
            continue
        err.append(inf)
    return T_c_g, err, front


def _best_pose(c: np.ndarray, xy_n: np.ndarray, camera: Camera, gate_model: GateModel, cfg: PnPConfig
               ) -> list[tuple[np.ndarray, float] | str]:
    """Per gate of corners ``c`` (D, 4, 2), undistorted ``xy_n`` (D, 4, 2): the IPPE solutions,
    each refined on the pixels unless it re-projects within ``cfg.refine_above_px`` already,
    and the one with the smaller pixel error (the first on ties, as IPPE orders them):
    ``(T_c_g (4, 4), RMS pixel error)`` or the rejection reason."""
    side = gate_model.inner_side
    # IPPE's own error is in normalised units; the focal makes it (about) pixels
    focal = float(max(abs(camera.K[0, 0]), abs(camera.K[1, 1])))
    gi, rv, tv = [], [], []
    for k in range(len(c)):
        for rvec, tvec, err_n in _solve_ippe(xy_n[k], side):
            if not (all(map(isfinite, rvec.tolist())) and all(map(isfinite, tvec.tolist()))):
                continue
            if not err_n * focal <= cfg.refine_above_px:  # NaN/inf: refine too
                try:
                    rvec, tvec = _refine_lm(c[k], camera, side, rvec, tvec, cfg.lm_iterations)
                except Exception:  # cv2.error on a numerically broken start: keep the IPPE pose
                    pass
            gi.append(k)
            rv.append(np.asarray(rvec, float).reshape(3).tolist())
            tv.append(np.asarray(tvec, float).reshape(3).tolist())
    if not gi:
        return ["no PnP solution"] * len(c)
    T_c_g, err, front = _candidate_errors(gi, rv, tv, c.tolist(), camera, gate_model)
    out: list[tuple[np.ndarray, float] | str] = ["no PnP solution"] * len(c)
    best: dict[int, int] = {}
    for j, k in enumerate(gi):
        out[k] = "behind camera"
        if front[j] and (k not in best or err[j] < err[best[k]]):
            best[k] = j
    for k, j in best.items():
        out[k] = (T_c_g[j], err[j]) if isfinite(err[j]) else "outside calibrated radius"
    return out


# ---------------------------------------------------------------- pose

def _rejected(reason: str) -> GatePose:
    """The rejected pose of ``reason``, made once per reason (frozen, read-only: shareable)."""
    pose = _REJECTED.get(reason)
    if pose is None:
        pose = _REJECTED[reason] = GatePose.rejected(reason)
    return pose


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
    out = [_rejected(r) if r else None for r in reasons.tolist()]
    live = [k for k, r in enumerate(out) if r is None]
    if live:
        w1, h1 = camera.width - 1, camera.height - 1
        for k, p in zip(live, _best_pose(c[live], xy_n[live], camera, gate_model, cfg)):
            if isinstance(p, str):
                out[k] = _rejected(p)
                continue
            border = min(min(x, y, w1 - x, h1 - y) for x, y in c[k].tolist())  # image_border_px
            out[k] = GatePose(p[0], p[1], ok=True, reason="", border_px=border)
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
