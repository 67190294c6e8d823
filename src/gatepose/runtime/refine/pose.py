"""Pose-level refinement (issue 6, item 2): the gate pose fitted to the image's edges.

:func:`gatepose.runtime.refine.refine_corners_full` already fits ``T_c_g`` to the edge
points of every good side (Gauss-Newton on the distances of the undistorted edge points
to the projected silhouette edges of the frame, back or front edge per bar by
visibility, from PnP on the coarse corners). This module returns that pose as a
:class:`gatepose.containers.GatePose`, so a caller can skip the corner -> PnP round
trip. Corner-based PnP (``gatepose.pose``) stays the default in the pipeline.
"""

from __future__ import annotations

import numpy as np

from gatepose.camera import Camera
from gatepose.containers import GatePose
from gatepose.gate import GateModel

__all__ = ["refine_gate_pose"]


def refine_gate_pose(image, corners_px, camera: Camera, gate_model: GateModel | None = None,
                     config=None, min_sides: int = 3) -> GatePose:
    """Gate pose ``T_c_g`` (4, 4) (gate frame -> camera frame) fitted to the image edges.

    Args:
        image: (H, W, 3) BGR or (H, W) grey full-resolution image.
        corners_px: (4, 2) coarse corners tl, tr, br, bl (px).
        camera, gate_model, config: as for :func:`refine_corners`.
        min_sides: sides with their own good edge needed to accept the pose.

    Returns:
        :class:`GatePose` with ``reprojection_error_px`` the RMS distance between the
        pose's projected inner corners and the refined corners (refined ones only);
        rejected (``ok=False``) with the reason when fewer than ``min_sides`` sides had
        evidence or the fit failed. The pose is defined modulo the gate's 180 deg yaw
        symmetry (corners are named as seen in the image).
    """
    from gatepose.runtime.refine.edge import refine_corners_full

    gm = gate_model or GateModel()
    r = refine_corners_full(image, corners_px, camera, gm, config)
    if int(np.sum(r.side_ok)) < min_sides:
        return GatePose.rejected(f"only {int(np.sum(r.side_ok))} sides with edge evidence (< {min_sides})")
    T = r.T_c_g
    if not np.all(np.isfinite(T)):
        return GatePose.rejected("pose fit failed")
    P = gm.inner_corners() @ T[:3, :3].T + T[:3, 3]
    px, ok = camera.project(P, require_in_image=False)
    use = r.refined & ok
    err = float(np.sqrt(np.mean(np.sum((px[use] - r.corners_px[use]) ** 2, axis=1)))) if use.any() else float("nan")
    return GatePose(T, err, ok=True)
