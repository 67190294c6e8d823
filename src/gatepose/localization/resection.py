"""Multi-gate resection: one PnP of every matched corner of every visible gate, in the world.

The filter-free baseline. The corners (world points from the map, pixels from the
detections) are undistorted with the project's exact model (:meth:`Camera.undistort_points`;
OpenCV's fixed-point undistortion is approximate on this wide lens) and handed to OpenCV
in normalised coordinates: SQPnP (``cv2.SOLVEPNP_SQPNP``, globally optimal, any point
layout), both IPPE solutions when the points are one gate, and, when a guess is given,
the iterative solver started from it; the best by reprojection error (the nearest the
guess among those within a pixel of it) is refined with Levenberg-Marquardt
(``cv2.solvePnPRefineLM``).
"""

from __future__ import annotations

import numpy as np

from gatepose import geometry as geo

__all__ = ["resect"]


def _reproj_rms(obj: np.ndarray, xy: np.ndarray, rvec: np.ndarray, tvec: np.ndarray) -> float:
    import cv2

    p, _ = cv2.projectPoints(obj, rvec, tvec, np.eye(3), None)
    return float(np.sqrt(np.mean(np.sum((p.reshape(-1, 2) - xy) ** 2, axis=1))))


def _position_sigma(obj: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, sigma_n: float) -> float:
    """RMS sigma (m) of the camera's translation from the PnP's own Jacobian, pixel noise
    ``sigma_n`` in normalised units (Gauss-Newton covariance ``sigma^2 (J^T J)^-1``)."""
    import cv2

    _, J = cv2.projectPoints(obj, rvec, tvec, np.eye(3), None)
    J = J[:, :6]
    try:
        C = np.linalg.inv(J.T @ J) * sigma_n**2
    except np.linalg.LinAlgError:
        return np.inf
    return float(np.sqrt(max(np.trace(C[3:6, 3:6]), 0.0)))


def resect(points_w: np.ndarray, corners_px: np.ndarray, camera, T_b_c: np.ndarray,
           T_w_b_guess: np.ndarray | None = None, max_rms_px: float = 5.0,
           max_sigma_m: float = 0.25, pixel_sigma: float = 2.0) -> np.ndarray | None:
    """Body pose ``T_w_b`` (4, 4) from world points (M, 3) seen at pixels (M, 2), or None.

    None when fewer than 4 points, when OpenCV fails, when the RMS
    reprojection error exceeds ``max_rms_px``, when the camera ends up behind a point, or
    when the geometry is too weak: the translation's sigma for ``pixel_sigma`` px of noise
    (from the PnP's Jacobian) over ``max_sigma_m`` (a small far gate, 2 + 2 corners).
    ``T_w_b_guess`` (4, 4) seeds the iterative solver and picks between PnP's mirror
    solutions of a single planar gate.
    """
    import cv2

    X = np.ascontiguousarray(points_w, dtype=np.float64).reshape(-1, 3)
    if len(X) < 4:
        return None
    xy = np.ascontiguousarray(camera.undistort_points(np.asarray(corners_px, float).reshape(-1, 2)))
    K = np.eye(3)
    cands = []
    try:
        ok, rvec, tvec = cv2.solvePnP(X, xy, K, None, flags=cv2.SOLVEPNP_SQPNP)
        if ok:
            cands.append((rvec, tvec))
        if len(X) == 4:  # one gate: both of IPPE's planar solutions compete
            n, rs, ts, _ = cv2.solvePnPGeneric(X, xy, K, None, flags=cv2.SOLVEPNP_IPPE)
            cands += list(zip(rs, ts))[:n]
        if T_w_b_guess is not None and np.all(np.isfinite(T_w_b_guess)):
            T_c_w = geo.invert(np.asarray(T_w_b_guess, float) @ T_b_c)
            r0 = cv2.Rodrigues(T_c_w[:3, :3])[0]
            t0 = T_c_w[:3, 3].reshape(3, 1).copy()
            ok, rvec, tvec = cv2.solvePnP(X, xy, K, None, r0, t0, useExtrinsicGuess=True,
                                          flags=cv2.SOLVEPNP_ITERATIVE)
            if ok:
                cands.append((rvec, tvec))
    except cv2.error:
        return None
    if not cands:
        return None
    f = float(camera.K[0, 0])
    errs = np.array([_reproj_rms(X, xy, r, t) for r, t in cands]) * f
    best = int(np.argmin(errs))
    if T_w_b_guess is not None and len(cands) > 1 and np.all(np.isfinite(T_w_b_guess)):
        # one planar gate has two near-equal solutions (PnP's mirror ambiguity): within a
        # pixel of the best, the one nearest the guess
        c_guess = (np.asarray(T_w_b_guess, float) @ T_b_c)[:3, 3]
        near = [i for i in range(len(cands)) if errs[i] < errs[best] + 1.0]
        best = min(near, key=lambda i: np.linalg.norm(-cv2.Rodrigues(cands[i][0])[0].T @ cands[i][1].ravel() - c_guess))
    rvec, tvec = cands[best]
    rvec, tvec = cv2.solvePnPRefineLM(X, xy, K, None, rvec, tvec)
    if _reproj_rms(X, xy, rvec, tvec) * f > max_rms_px:
        return None
    R = cv2.Rodrigues(rvec)[0]
    if np.any((X @ R.T + tvec.reshape(1, 3))[:, 2] <= 0):
        return None
    if _position_sigma(X, rvec, tvec, pixel_sigma / f) > max_sigma_m:
        return None
    T_w_c = geo.invert(geo.se3(R, tvec.reshape(3)))
    return T_w_c @ geo.invert(np.asarray(T_b_c, float))
