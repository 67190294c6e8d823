"""Gate pose from its 4 inner corners by PnP (thesis 4.6), exact on the wide TII lens.

Pipeline of :func:`estimate_gate_pose`:

1. Validate the input (4 finite corners, all visible, no repeated or collinear corners,
   inside the radius the calibration models). Anything else returns
   ``GatePose.rejected(reason)``; the per-frame loop never sees an exception.
2. Undistort the pixels exactly (``Camera.undistort_points``: Newton on the full
   plumb-bob model; OpenCV's fixed-point ``undistortPoints`` is only approximate on this
   lens) and solve ``cv2.SOLVEPNP_IPPE_SQUARE`` in normalised coordinates (identity K,
   no distortion). IPPE returns up to two solutions; both are refined.
3. Refine with ``cv2.solvePnPRefineLM`` on the *full distorted model* in pixels (K and
   the 5 distortion coefficients), which minimises the true pixel reprojection error.
   On noise-free input the result is exact (the true pose has zero residual).

Frames (``docs/frames.md``): ``T_c_g`` maps gate-frame points (x = gate normal, y left,
z up, origin at the opening's centre) to the camera frame (OpenCV RDF). IPPE_SQUARE
wants the square in its own ``q`` frame, z = 0 plane, corners in OpenCV's fixed order
``(-s/2, s/2, 0), (s/2, s/2, 0), (s/2, -s/2, 0), (-s/2, -s/2, 0)``; that order matches
our tl, tr, br, bl under the fixed rotation :data:`R_G_Q` (q x -> gate -y, q y -> gate z,
q z -> gate -x), so ``T_c_g = T_c_q @ T_q_g``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gatepose.camera import Camera
from gatepose.containers import GatePose
from gatepose.gate import GateModel
from gatepose.geometry import axis_angle_to_matrix, se3

__all__ = ["estimate_gate_pose", "PnPConfig", "R_G_Q", "square_object_points", "reprojection_error_px"]

#: Rotation taking IPPE_SQUARE's square frame q to the gate frame g (columns: q axes in g).
R_G_Q = np.array([[0.0, 0.0, -1.0],
                  [-1.0, 0.0, 0.0],
                  [0.0, 1.0, 0.0]])
_T_Q_G = se3(R_G_Q.T, np.zeros(3))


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
        lm_iterations: cap of ``solvePnPRefineLM``'s iterations.
    """

    min_corner_distance_px: float = 1.0
    min_angle_deg: float = 3.0
    max_undistort_residual_px: float = 1e-3
    lm_iterations: int = 50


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


def _check_geometry(corners_px: np.ndarray, xy_n: np.ndarray, cfg: PnPConfig) -> str:
    d = np.linalg.norm(corners_px[:, None] - corners_px[None], axis=-1)
    if np.min(d[np.triu_indices(4, 1)]) < cfg.min_corner_distance_px:
        return "repeated corners"
    # Interior angles of the quadrilateral in undistorted (perspective) coordinates.
    lo = np.deg2rad(cfg.min_angle_deg)
    cross_signs = []
    for i in range(4):
        a = xy_n[i - 1] - xy_n[i]
        b = xy_n[(i + 1) % 4] - xy_n[i]
        cos = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
        ang = np.arccos(np.clip(cos, -1.0, 1.0))
        if ang < lo or ang > np.pi - lo:
            return "collinear corners"
        cross_signs.append(np.sign(a[0] * b[1] - a[1] * b[0]))
    if len(set(cross_signs)) != 1:
        return "not a convex quadrilateral"
    return ""


def _solve_ippe(xy_n: np.ndarray, side: float) -> list[tuple[np.ndarray, np.ndarray]]:
    import cv2

    obj = square_object_points(side)
    try:
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, xy_n.reshape(4, 1, 2), np.eye(3), np.zeros(5),
                                                 flags=cv2.SOLVEPNP_IPPE_SQUARE)
    except cv2.error:
        return []
    return [(np.asarray(rvecs[i], float).reshape(3), np.asarray(tvecs[i], float).reshape(3))
            for i in range(int(n))]


def _refine_lm(corners_px: np.ndarray, camera: Camera, side: float, rvec: np.ndarray, tvec: np.ndarray,
               iterations: int) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, iterations, 1e-12)
    r, t = cv2.solvePnPRefineLM(square_object_points(side), corners_px.reshape(4, 1, 2).astype(float),
                                np.asarray(camera.K, float), np.asarray(camera.dist, float),
                                rvec.reshape(3, 1).copy(), tvec.reshape(3, 1).copy(), crit)
    return np.asarray(r, float).reshape(3), np.asarray(t, float).reshape(3)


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
    cfg = config or PnPConfig()
    try:
        c = np.asarray(corners_px, dtype=float)
    except (TypeError, ValueError):
        return GatePose.rejected("bad shape")
    if c.shape != (4, 2):
        return GatePose.rejected("bad shape")
    if not np.all(np.isfinite(c)):
        return GatePose.rejected("non-finite corners")
    if visibility is not None:
        v = np.asarray(visibility, dtype=float).reshape(-1)
        if v.shape != (4,) or not np.all(np.nan_to_num(v, nan=0.0) > 0):
            return GatePose.rejected("fewer than 4 visible corners")
    xy_n = camera.undistort_points(c)
    if not np.all(np.isfinite(xy_n)) or np.sum(xy_n**2, axis=1).max() >= camera.r2_max:
        return GatePose.rejected("outside calibrated radius")
    resid = np.linalg.norm(camera.distort_normalized(xy_n) - c, axis=1)
    if not np.all(resid <= cfg.max_undistort_residual_px):
        return GatePose.rejected("outside calibrated radius")
    reason = _check_geometry(c, xy_n, cfg)
    if reason:
        return GatePose.rejected(reason)

    side = gate_model.inner_side
    obj_g = gate_model.inner_corners()
    best: tuple[float, np.ndarray] | None = None
    behind = False
    for rvec, tvec in _solve_ippe(xy_n, side):
        if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))):
            continue
        try:
            rvec, tvec = _refine_lm(c, camera, side, rvec, tvec, cfg.lm_iterations)
        except Exception:  # cv2.error on a numerically broken start: keep the IPPE pose
            pass
        T_c_q = se3(axis_angle_to_matrix(rvec), tvec)
        T_c_g = T_c_q @ _T_Q_G
        z = (obj_g @ T_c_g[:3, :3].T + T_c_g[:3, 3])[:, 2]
        if not np.all(np.isfinite(T_c_g)) or np.any(z <= 1e-6):
            behind = True
            continue
        err = reprojection_error_px(T_c_g, c, camera, gate_model)
        if best is None or err < best[0]:
            best = (err, T_c_g)
    if best is None:
        return GatePose.rejected("behind camera" if behind else "no PnP solution")
    if not np.isfinite(best[0]):
        return GatePose.rejected("outside calibrated radius")
    return GatePose(best[1], best[0], ok=True, reason="")
