"""3D occlusion of gate corners: is a solid on the ray from the camera to the corner?

Decided in 3D against the gates' solids (``GateModel.boxes``: frame bars, stand, base),
never by a 2D heuristic. Each ray runs from the camera centre to a corner (world
frame); it is tested in every gate's own frame with :meth:`GateModel.ray_hits`.

- Another gate occludes the corner when the segment hits any of its solids.
- The gate's own frame: an inner corner lies on the frame's inner edge at mid-depth,
  so every ray touches the frame at the corner itself, and a ray coming from outside the
  opening's quadrant runs through the front half of the bar for at least ``depth / 2``.
  The rule: the own gate occludes its corner only when the ray enters one of its solids
  more than ``self_min_m`` (default: the frame depth) before reaching the corner. For
  the frame's front half that happens when ``(depth / 2) / cos(theta) > depth``, i.e. the
  line of sight is more than 60 deg off the gate normal (a grazing view); the opposite
  bars, the stand or the base occlude the corner at any angle.
"""

from __future__ import annotations

import numpy as np

from gatepose import geometry as geo
from gatepose.gate import GateModel

__all__ = ["corners_occluded"]


def corners_occluded(origins_w: np.ndarray, corners_w: np.ndarray, own_gate: np.ndarray,
                     T_w_g: np.ndarray, gate_model: GateModel, self_min_m: float | None = None) -> np.ndarray:
    """Occlusion flags (M,) for M rays from camera centres to corners.

    Args:
        origins_w: (M, 3) camera centres in the world frame.
        corners_w: (M, 3) the corner each ray ends at, world frame.
        own_gate: (M,) index into ``T_w_g`` of the gate the corner belongs to.
        T_w_g: (G, 4, 4) poses of all gates (every gate's solids can occlude).
        gate_model: the solids (the same model for every gate).
        self_min_m: the own gate counts only when the ray enters its solids more than
            this far (m) before the corner; default ``gate_model.depth``.

    Returns:
        (M,) bool, True when a solid lies on the segment before the corner.
    """
    o_w = np.asarray(origins_w, dtype=float).reshape(-1, 3)
    c_w = np.asarray(corners_w, dtype=float).reshape(-1, 3)
    own = np.asarray(own_gate, dtype=int).reshape(-1)
    T_w_g = np.asarray(T_w_g, dtype=float).reshape(-1, 4, 4)
    L = gate_model.depth if self_min_m is None else float(self_min_m)
    out = np.zeros(len(o_w), dtype=bool)
    if len(o_w) == 0:
        return out
    seg = np.linalg.norm(c_w - o_w, axis=1)
    # Bounding sphere of one gate's solids, to skip rays that pass far from a gate.
    boxes, _ = gate_model.boxes()
    radius = float(np.max(np.linalg.norm(boxes.reshape(-1, 3), axis=1))) + 1e-6
    T_g_w = geo.invert(T_w_g)
    for h in range(len(T_w_g)):
        o = o_w @ T_g_w[h, :3, :3].T + T_g_w[h, :3, 3]
        c = c_w @ T_g_w[h, :3, :3].T + T_g_w[h, :3, 3]
        d = c - o
        is_own = own == h
        # Closest approach of the segment to the gate's origin: skip rays that miss its sphere.
        dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-18)
        s = np.clip(-np.einsum("ij,ij->i", o, d) / dd, 0.0, 1.0)
        near = np.linalg.norm(o + s[:, None] * d, axis=1) <= radius
        todo = near & ~out
        if not np.any(todo):
            continue
        t_max = np.where(is_own, 1.0 - L / np.maximum(seg, 1e-12), 1.0 - 1e-9)
        idx = np.flatnonzero(todo & (t_max > 0))
        if len(idx):
            out[idx] = gate_model.ray_hits(o[idx], d[idx], t_max[idx])
    return out
