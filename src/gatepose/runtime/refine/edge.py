"""Sub-pixel refinement of a gate's 4 inner corners on the full-resolution image.

The network places corners to about a pixel of its own input (3 px of the 640x480
image at imgsz 192). The inner edges of the gate's frame are straight in 3D, hence
straight after undistortion, and they are visible over their whole length: fitting a
line to each side and intersecting neighbours recovers the corners to a fraction of a
pixel. Steps (all vectorised over the four sides):

1. Sample each side of the coarse quadrilateral *as a curve*: points interpolated on the
   straight side in undistorted coordinates, distorted back, so the band follows the
   lens' curvature. Along the local normal of each sample, a band of
   ``clip(0.1 x side, 4, 16)`` px is read by bilinear interpolation (cv2.remap) of a
   float crop of the image around the gate.
2. Per side pick the colour channel and polarity with the strongest consistent edge;
   per sample take the innermost strong gradient peak (the opening's silhouette lies
   inside the frame's other edges), sub-pixel by a parabola.
3. Undistort the edge points (exact Newton, :meth:`Camera.undistort`), fit each side's
   line robustly (deterministic pair-RANSAC, then Huber IRLS).
4. Fit the gate's pose to the edge points of all good sides (Gauss-Newton on the
   point-to-projected-edge distances, starting from PnP on the coarse corners, a weak
   prior on the coarse corners). The frame has a depth: the opening's visible boundary
   is the back (or front) edge of each bar, not the mid-plane the labels use. The pose
   says which edge each side sees and how far its intersection lies from the
   mid-plane corner; that small correction is added. A side without enough evidence
   borrows its line from the pose (three good sides rescue a fourth); a side whose line
   disagrees with the pose is dropped.
5. Intersect neighbouring lines, add the depth correction, distort back.

A corner keeps its coarse position, with quality 0, when its evidence is weak: a
missing line, no edge support near the corner on both of its sides (occluded, outside
the image), or a move beyond ``max_shift`` px. Never raises for corners outside the
image, NaN corners or a blank image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gatepose.camera import Camera
from gatepose.containers import Detection
from gatepose.gate import GateModel
from gatepose.runtime.refine.edge_config import RefineConfig
from gatepose.runtime.refine.edge_lines import corner_support, fit_side_lines, intersect, start_corners
from gatepose.runtime.refine.edge_pose import (R_G_L, PoseModel, depth_correction, fit_gate_pose, init_pose,
                                               project)
from gatepose.runtime.refine.edge_sampling import Geometry, sample_sides

__all__ = ["RefineConfig", "RefineResult", "refine_corners", "refine_corners_full",
           "refine_detection", "refine_detections"]


@dataclass(frozen=True)
class RefineResult:
    """Everything :func:`refine_corners_full` found for one gate.

    ``corners_px`` (4, 2) refined (or coarse) corners, ``quality`` (4,) in [0, 1] (0 =
    coarse kept), ``refined`` (4,) bool, ``side_ok`` (4,) bool (sides tl-tr, tr-br,
    br-bl, bl-tl with a good own line), ``side_quality`` (4,), ``T_c_g`` (4, 4) the fitted
    pose in the *gate* frame convention (NaN when none), ``edge_points_px`` list of 4
    (Ni, 2) distorted pixels that were inliers, ``reason`` per corner.
    """

    corners_px: np.ndarray
    quality: np.ndarray
    refined: np.ndarray
    side_ok: np.ndarray
    side_quality: np.ndarray
    T_c_g: np.ndarray
    edge_points_px: list
    reasons: tuple


def _to_gray_or_bgr(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        return img[:, :, None]
    if img.ndim == 3 and img.shape[2] in (1, 3, 4):
        return img[:, :, :3]
    raise ValueError(f"image must be (H, W), (H, W, 1) or (H, W, 3), got {img.shape}")


def _fallback(coarse: np.ndarray, reason: str) -> RefineResult:
    return RefineResult(coarse.copy(), np.zeros(4), np.zeros(4, bool), np.zeros(4, bool), np.zeros(4),
                        np.full((4, 4), np.nan), [np.zeros((0, 2))] * 4, (reason,) * 4)


def _undistorted_corners(coarse: np.ndarray, camera: Camera):
    """(coarse_u (4, 2) undistorted px, in_model (4,) bool), or None with fewer than 3 corners
    inside the lens model's valid radius.

    A gate partly out of the image often has one corner beyond it (the lens model ends
    short of the image's left and right edges): that corner is completed as a
    parallelogram from the other three in undistorted pixels (a start for the sampling and
    the pose, no prior weight) and keeps its coarse position; the other three are refined.
    """
    xy = camera.undistort_points(coarse)
    with np.errstate(invalid="ignore"):
        rt = np.abs(camera.distort_normalized(np.nan_to_num(xy)) - coarse).max(axis=1)
        in_model = np.all(np.isfinite(xy), axis=1) & (np.sum(xy ** 2, 1) < camera.r2_max) & (rt <= 1e-3)
    if in_model.sum() < 3:
        return None
    K = camera.K
    xy = np.nan_to_num(xy)
    coarse_u = np.stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]], 1)
    if not in_model.all():
        k = int(np.flatnonzero(~in_model)[0])
        coarse_u[k] = coarse_u[(k - 1) % 4] + coarse_u[(k + 1) % 4] - coarse_u[(k + 2) % 4]
    return coarse_u, in_model


def _final_lines(sides, pose_lines) -> tuple[list, np.ndarray]:
    """(lines, quality (4,)) per side: its own line if good, else the fitted pose's line (a
    rescue, at half the good sides' mean quality), else None (quality 0)."""
    final_lines, line_q = [None] * 4, np.zeros(4)
    for s in range(4):
        if sides.ok[s]:
            final_lines[s], line_q[s] = sides.lines[s], sides.quality[s]
        elif pose_lines is not None:
            final_lines[s], line_q[s] = pose_lines[s], 0.5 * float(np.mean(sides.quality[sides.ok]))
    return final_lines, line_q


def _T_c_g(pose) -> np.ndarray:
    """(4, 4) the fitted pose (R, t) of the local fitting frame as gate -> camera; NaN when None."""
    if pose is None:
        return np.full((4, 4), np.nan)
    R, t = pose
    T_c_g = np.eye(4)
    T_c_g[:3, :3] = R @ R_G_L.T
    T_c_g[:3, 3] = t
    return T_c_g


def refine_corners_full(image, corners_px, camera: Camera, gate_model: GateModel | None = None,
                        config: RefineConfig | None = None) -> RefineResult:
    """Refine one gate's corners and return the diagnostics (:class:`RefineResult`).

    Args:
        image: (H, W, 3) BGR uint8 (or any numeric dtype), or (H, W) grey, full resolution
            in the camera's distorted pixels.
        corners_px: (4, 2) coarse inner corners tl, tr, br, bl (distorted pixels).
        camera: the image's camera model.
        gate_model: gate geometry (depth of the frame); default :class:`GateModel`.
        config: :class:`RefineConfig`.
    """
    cfg = config or RefineConfig()
    gate_model = gate_model or GateModel()
    coarse = np.array(corners_px, dtype=float).reshape(4, 2)
    img = _to_gray_or_bgr(image)
    if not np.all(np.isfinite(coarse)):
        return _fallback(coarse, "non-finite corners")
    c_d = np.roll(coarse, -1, 0) - coarse
    side_px = np.linalg.norm(c_d, axis=1)
    area = 0.5 * abs(np.sum(coarse[:, 0] * np.roll(coarse[:, 1], -1) - np.roll(coarse[:, 0], -1) * coarse[:, 1]))
    if side_px.min() < 6 or area < 36:
        return _fallback(coarse, "gate too small")
    geo = Geometry(camera)
    undistorted = _undistorted_corners(coarse, camera)
    if undistorted is None:
        return _fallback(coarse, "corners outside the camera model")
    coarse_u, in_model = undistorted
    samples = sample_sides(img, geo, coarse_u, cfg)
    model = PoseModel(gate_model)
    sides = fit_side_lines(samples, geo, cfg)
    pose = None
    if cfg.use_pose:
        start_u = start_corners(sides, coarse_u, cfg)
        pose = init_pose(geo, model, start_u) or init_pose(geo, model, coarse_u)
    pose, pose_lines, sides = fit_gate_pose(geo, model, pose, sides, samples, coarse_u, in_model, cfg)

    final_lines, line_q = _final_lines(sides, pose_lines)
    delta = depth_correction(geo, model, pose, pose_lines)

    bound = min(cfg.max_shift_px, max(2.0, cfg.max_shift_frac * float(side_px.min())))
    out = coarse.copy()
    quality = np.zeros(4)
    refined = np.zeros(4, bool)
    reasons = []
    cand_u = project(geo.K, *pose, model.mid) if cfg.corners_from == "pose" and pose_lines is not None else None
    for k in range(4):
        s_in, s_out = (k - 1) % 4, k  # corner k: end of side k-1, start of side k
        l1, l2 = final_lines[s_in], final_lines[s_out]
        if not in_model[k]:
            reasons.append("corner outside the camera model")
            continue
        if l1 is None or l2 is None:
            reasons.append("weak edge evidence")
            continue
        sup = max(corner_support(samples, sides, s_in, False, cfg), corner_support(samples, sides, s_out, True, cfg))
        if sup < cfg.corner_support:
            reasons.append("no edge support near the corner")
            continue
        if cand_u is not None:
            xu = cand_u[k]
        else:
            xu = intersect(l1, l2)
            if not np.all(np.isfinite(xu)):
                reasons.append("parallel sides")
                continue
            xu = xu + delta[k]
        xp = geo.dist(xu)[0]
        if not np.all(np.isfinite(xp)) or np.linalg.norm(xp - coarse[k]) > bound:
            reasons.append("moved beyond the bound")
            continue
        out[k] = xp
        refined[k] = True
        quality[k] = float(np.clip(min(line_q[s_in], line_q[s_out]) * min(1.0, sup / 0.8), 0.0, 1.0))
        reasons.append("")
    edge_px = [samples[s].points[sides.inliers[s]] if sides.inliers[s] is not None and len(sides.inliers[s])
               else np.zeros((0, 2)) for s in range(4)]
    return RefineResult(out, quality, refined, sides.ok.copy(), sides.quality, _T_c_g(pose), edge_px, tuple(reasons))


def refine_corners(image, corners_px, camera: Camera, gate_model: GateModel | None = None,
                   config: RefineConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Refined inner corners of one gate.

    Args:
        image: (H, W, 3) BGR or (H, W) grey full-resolution image (distorted pixels).
        corners_px: (4, 2) coarse corners tl, tr, br, bl in pixels (e.g. the network's).
        camera: :class:`Camera` of the image.
        gate_model: :class:`GateModel` (frame depth); default ``GateModel()``.
        config: :class:`RefineConfig`; default ``RefineConfig()``.

    Returns:
        ``(corners_px (4, 2), quality (4,))``: quality in [0, 1]; 0 means the coarse corner
        was kept (weak evidence, occluded, outside the image, moved beyond the bound).
    """
    r = refine_corners_full(image, corners_px, camera, gate_model, config)
    return r.corners_px, r.quality


def refine_detection(image, detection: Detection, camera: Camera, gate_model: GateModel | None = None,
                     config: RefineConfig | None = None) -> Detection:
    """``detection`` with refined corners and ``corner_quality`` (:meth:`Detection.with_corners`)."""
    corners, quality = refine_corners(image, detection.corners_px, camera, gate_model, config)
    return detection.with_corners(corners, quality)


def refine_detections(image, detections, camera: Camera, gate_model: GateModel | None = None,
                      config: RefineConfig | None = None) -> list:
    """:func:`refine_detection` for each detection of one image (list in, list out)."""
    return [refine_detection(image, d, camera, gate_model, config) for d in detections]
