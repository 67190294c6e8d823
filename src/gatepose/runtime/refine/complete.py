"""Gate-consistent corner completion: a corner the refinement could not place, predicted
from the three it did place and the gate's known square.

Three corners of a square of known side, seen by a calibrated camera, fix the gate's pose
up to P3P's (at most four) solutions; the fourth corner is that pose's projection. The
network's own (coarse) corner, or better the image (the crop model's confidence at each
candidate), picks the solution. A prediction from three sub-pixel
corners is far closer than a network corner that the crop model rejected (those are the
gross errors: a median of ~18 px on the test flights), and it is where the crop model gets
its second look (:class:`gatepose.runtime.refine.crop.CropRefiner`), at every candidate.

Pure numpy + OpenCV (``cv2.solveP3P`` in undistorted normalised coordinates, so the wide
TII lens is exact: the prediction is distorted back with :meth:`Camera.project`).
"""

from __future__ import annotations

import numpy as np

from gatepose.camera import Camera
from gatepose.gate import GateModel

#: |cos| of the angle between the gate normal and the view ray below which a solution is
#: edge-on (> 87 deg): degenerate, so no prediction.
_MIN_FACING = 0.05

__all__ = ["corner_candidates", "predict_missing_corner", "complete_corners"]


def corner_candidates(corners_px: np.ndarray, missing: int, camera: Camera, gate_model: GateModel,
                      hint_px: np.ndarray | None = None) -> np.ndarray:
    """Every position (M, 2), M <= 4, of corner ``missing`` (0..3 = tl, tr, br, bl) that a
    square gate through the other three allows: one per P3P solution in front of the camera.

    Three corners of a square usually admit two poses (the planar flip ambiguity); their
    fourth corners lie 5-30 px apart at 3-9 m on the TII lens, so a caller that has image
    evidence (the crop model) should look at each.

    Args:
        corners_px: (4, 2) distorted pixels, tl, tr, br, bl as seen in the image; the row
            ``missing`` is ignored.
        missing: the corner to predict.
        camera: the image's calibration.
        gate_model: gives the inner square (side ``inner_side``).
        hint_px: (2,) where the corner roughly is (the network's corner): candidates are
            sorted nearest first. None: most frontal view of the gate first.

    Returns:
        (M, 2) pixels, M = 0 when the three corners are degenerate or no solution puts the
        gate in front of the camera. Corners are named as seen in the image, so a gate seen
        from behind is the mirrored square, which the same square model covers.
    """
    import cv2

    c = np.asarray(corners_px, dtype=float).reshape(4, 2)
    k = int(missing)
    others = [j for j in range(4) if j != k]
    if not np.all(np.isfinite(c[others])):
        return np.zeros((0, 2))
    obj = gate_model.inner_corners()
    xy_n = camera.undistort_points(c[others])
    if not np.all(np.isfinite(xy_n)) or np.sum(xy_n**2, axis=1).max() >= camera.r2_max:
        return np.zeros((0, 2))
    try:
        n, rvecs, tvecs = cv2.solveP3P(obj[others].reshape(3, 1, 3), xy_n.reshape(3, 1, 2), np.eye(3), np.zeros(5),
                                       flags=cv2.SOLVEPNP_P3P)
    except cv2.error:
        return np.zeros((0, 2))
    cands, keys = [], []
    for i in range(int(n)):
        R, _ = cv2.Rodrigues(np.asarray(rvecs[i], float))
        t = np.asarray(tvecs[i], float).reshape(3)
        P = obj @ R.T + t
        if not np.all(np.isfinite(P)) or np.any(P[:, 2] <= 1e-6):
            continue
        centre = P.mean(axis=0)
        facing = float(R[:, 0] @ (centre / np.linalg.norm(centre)))  # gate normal . view ray
        if abs(facing) < _MIN_FACING:
            continue  # edge-on: collinear corners fit it, and it predicts nothing
        # the known corners must come back (P3P on nearly collinear points returns junk)
        back, ok = camera.project(P, require_in_image=False)
        if not np.all(ok) or np.max(np.linalg.norm(back[others] - c[others], axis=1)) > 1e-3:
            continue
        if hint_px is not None and np.all(np.isfinite(hint_px)):
            keys.append(float(np.linalg.norm(back[k] - np.asarray(hint_px, float))))
        else:
            keys.append(-abs(facing))
        cands.append(back[k])
    if not cands:
        return np.zeros((0, 2))
    order = np.argsort(keys, kind="stable")
    return np.asarray(cands)[order]


def predict_missing_corner(corners_px: np.ndarray, missing: int, camera: Camera, gate_model: GateModel,
                           hint_px: np.ndarray | None = None) -> np.ndarray:
    """Pixel (2,) of corner ``missing`` from the other three: the candidate of
    :func:`corner_candidates` nearest ``hint_px`` (NaN when there is none)."""
    cands = corner_candidates(corners_px, missing, camera, gate_model, hint_px)
    return cands[0] if len(cands) else np.full(2, np.nan)


def complete_corners(corners_px: np.ndarray, placed: np.ndarray, camera: Camera, gate_model: GateModel,
                     hint_px: np.ndarray | None = None) -> np.ndarray:
    """Predicted pixels (4, 2) for a gate whose refinement placed exactly three corners.

    Args:
        corners_px: (4, 2) corners, tl, tr, br, bl (the placed ones are used).
        placed: (4,) bool, the corners the refinement placed.
        camera, gate_model: as for :func:`predict_missing_corner`.
        hint_px: (4, 2) the network's corners (default ``corners_px``).

    Returns:
        (4, 2): NaN everywhere except the one missing corner's prediction (NaN too when
        the gate has not exactly three placed corners or no solution exists).
    """
    c = np.asarray(corners_px, dtype=float).reshape(4, 2)
    ok = np.asarray(placed, dtype=bool).reshape(4)
    hint = c if hint_px is None else np.asarray(hint_px, dtype=float).reshape(4, 2)
    out = np.full((4, 2), np.nan)
    if int(ok.sum()) != 3:
        return out
    k = int(np.flatnonzero(~ok)[0])
    out[k] = predict_missing_corner(c, k, camera, gate_model, hint[k])
    return out
