"""The gates' definition uncertainty, propagated into the calibration's covariance.

The fit holds each gate's MoCap pose fixed, but that pose carries an error of its own
that is the same in every frame (the MoCap's marker positions, a rigid body's
definition), so no number of frames averages it out. Linear error propagation, the
usual treatment of uncertain nuisance parameters held fixed in a fit: with ``J`` the
residuals' Jacobian in the fitted parameters at the solution and ``J_g`` in gate g's
pose error ``delta_g`` (6,), a small gate error moves the estimate by
``S_g delta_g``, ``S_g = -(J^T J)^-1 J^T J_g``, and the estimate's covariance gains
``sum_g S_g Sigma_g S_g^T`` (the gates' errors independent).

``delta_g`` is ``(rotation vector, translation)`` in the gate's frame:
``T_w_g' = T_w_g @ se3(exp(w), t)``. ``Sigma_g`` (6, 6) is the gate source's prior:

- markers (:func:`marker_pose_cov`): each marker coordinate off by ``sigma_m`` (a
  Qualisys system's accuracy is sub-millimetre to about 1 mm), pushed through the
  pose's definition from its 4 markers (:func:`~gatepose.dataset.tii.gate_pose_from_markers`);
- rigid bodies (:func:`rigid_pose_cov`): ``pos_m`` per axis and ``rot_deg`` per axis,
  how well a person centres a rigid body on the opening.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from gatepose import geometry as geo

__all__ = ["marker_pose_cov", "rigid_pose_cov", "gate_sensitivities", "propagated_cov"]


def _delta(T_w_g: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``(w, t)`` (6,) with ``T = T_w_g @ se3(exp(w), t)``."""
    D = geo.invert(T_w_g) @ T
    return np.r_[geo.matrix_to_axis_angle(D[:3, :3]), D[:3, 3]]


def marker_pose_cov(markers_w: np.ndarray, T_w_g: np.ndarray, sigma_m: float, h: float = 1e-6) -> np.ndarray:
    """Gate pose covariances (G, 6, 6) of gates defined by their 4 markers (G, 4, 3) in the
    world, each coordinate with an independent error of ``sigma_m`` (m), by central
    differences of the pose's definition; ``T_w_g`` (G, 4, 4) the poses (their x signs
    the normal). A gate with a non-finite marker or pose gets zeros."""
    from gatepose.dataset.tii import gate_pose_from_markers

    M = np.asarray(markers_w, float)
    out = np.zeros((len(M), 6, 6))
    for g, (m, T) in enumerate(zip(M, np.asarray(T_w_g, float))):
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(T))):
            continue
        Jm = np.zeros((6, 12))
        for k in range(12):
            d = np.zeros(12)
            d[k] = h
            Tp = gate_pose_from_markers(m + d.reshape(4, 3), x_hint=T[:3, 0])
            Tm = gate_pose_from_markers(m - d.reshape(4, 3), x_hint=T[:3, 0])
            Jm[:, k] = (_delta(T, Tp) - _delta(T, Tm)) / (2 * h)
        out[g] = sigma_m ** 2 * Jm @ Jm.T
    return out


def rigid_pose_cov(n_gates: int, pos_m: float, rot_deg: float) -> np.ndarray:
    """Gate pose covariances (G, 6, 6) of rigid bodies off by ``rot_deg`` and ``pos_m`` per axis."""
    d = np.r_[np.full(3, np.radians(rot_deg) ** 2), np.full(3, float(pos_m) ** 2)]
    return np.tile(np.diag(d), (int(n_gates), 1, 1))


def gate_sensitivities(J: np.ndarray, residuals_at: Callable[[np.ndarray], np.ndarray], points_w: np.ndarray,
                       gate_of: np.ndarray, T_w_g: np.ndarray, h: float = 1e-6) -> dict:
    """``{gate: S_g (P, 6)}``: the fitted parameters' (P) shift per unit gate pose error.

    Args:
        J: (E, P) the residuals' Jacobian at the solution.
        residuals_at: the residual vector (E,) with the observed world points replaced by
            the argument (M, 3), everything else at the solution.
        points_w: (M, 3) the observations' world points; gate_of: (M,) their gate.
        T_w_g: (G, 4, 4) the gate poses.
    """
    N_inv_Jt = np.linalg.pinv(J.T @ J) @ J.T
    out = {}
    for g in np.unique(gate_of):
        sel = gate_of == g
        R, p = T_w_g[g, :3, :3], T_w_g[g, :3, 3]
        local = (points_w[sel] - p) @ R  # gate-frame points
        Jg = np.zeros((J.shape[0], 6))
        for k in range(6):
            step = np.zeros(6)
            step[k] = h
            cols = []
            for s in (1.0, -1.0):
                Tk = T_w_g[g] @ geo.se3(geo.axis_angle_to_matrix(s * step[:3]), s * step[3:])
                pts = points_w.copy()
                pts[sel] = local @ Tk[:3, :3].T + Tk[:3, 3]
                cols.append(residuals_at(pts))
            Jg[:, k] = (cols[0] - cols[1]) / (2 * h)
        out[int(g)] = -N_inv_Jt @ Jg
    return out


def propagated_cov(sens: dict, gate_cov: np.ndarray) -> np.ndarray:
    """``sum_g S_g Sigma_g S_g^T`` (P, P) of :func:`gate_sensitivities` and the gates' (G, 6, 6) priors."""
    P = next(iter(sens.values())).shape[0] if sens else 0
    cov = np.zeros((P, P))
    for g, S in sens.items():
        cov += S @ gate_cov[g] @ S.T
    return cov
