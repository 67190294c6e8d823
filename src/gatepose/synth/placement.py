"""Placement checks shared by the scene samplers (``scenes`` and ``domain``)."""

from __future__ import annotations

import numpy as np

from gatepose.geometry import invert, transform_points

__all__ = ["inside_solids"]


def inside_solids(p_w: np.ndarray, gates, boxes, margin: float) -> bool:
    """Is the world point ``p_w`` (3,) within ``margin`` (m) of a solid of ``gates``
    (:class:`~gatepose.synth.render.SceneGate` s, their ``GateModel.boxes``) or of
    ``boxes`` (:class:`~gatepose.synth.render.Box` es)?"""
    for g in gates:
        pg = transform_points(invert(g.T_w_g), p_w[None])[0]
        bx, _ = g.model.boxes()
        if np.any(np.all((pg >= bx[:, 0] - margin) & (pg <= bx[:, 1] + margin), axis=1)):
            return True
    for b in boxes:
        po = transform_points(invert(b.T_w_o), p_w[None])[0]
        if np.all(np.abs(po) <= np.asarray(b.size_xyz) / 2 + margin):
            return True
    return False
