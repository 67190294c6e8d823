"""Smoothing a pose track in time: a local polynomial (Savitzky-Golay) fit per row.

A MoCap measures each sample with white noise (the simulator: 0.2 deg of attitude per
sample, ~1 px at 4 m), while a flown body moves smoothly over a few tens of
milliseconds. :func:`smooth_poses` replaces each valid row by the value at its own time of
a polynomial of degree ``order`` fitted by least squares to the valid rows within
``window_s`` around it:

- positions: each axis fitted directly (m);
- rotations: the rotation vectors ``log(R_ref^T R_m)`` of the window's rows about a
  reference rotation ``R_ref`` (first the row's own, then the first pass's result, so
  the linearisation is about a noise-free attitude) are fitted per component and
  ``R_ref exp(fit(t_n))`` is the row's rotation.

On evenly spaced rows with no invalid row in the window this is exactly
``scipy.signal.savgol_filter(y, window, order)`` at the interior rows (window = the rows
within ``window_s``, an odd count); at the flight's ends and next to dropouts the window
holds only the valid rows on hand (an asymmetric local fit). A row with fewer than
``order + 2`` valid rows in its window is left as it is.

A polynomial of degree 2 passes a constant acceleration unchanged; what bends is the
jerk: for a window ``W`` the bias is of order ``jerk * W^3 / 100`` (a 30 m/s^2 turn
entered within 0.2 s over a 75-ms window: ~0.1 mm).
"""

from __future__ import annotations

import numpy as np

from gatepose import geometry as geo
from gatepose.errors import ConfigError

__all__ = ["smooth_poses", "local_polynomial_weights"]


def local_polynomial_weights(t_s: np.ndarray, ok: np.ndarray, window_s: float, order: int) -> tuple:
    """Linear smoothing weights of a local polynomial fit at every row.

    Args:
        t_s: (N,) row times (s), non-decreasing.
        ok: (N,) rows that may be used (valid samples).
        window_s: full window width (s): rows with ``|t_m - t_n| <= window_s / 2`` (+1 µs).
        order: polynomial degree (0-4).

    Returns:
        ``(idx (N, K) int, w (N, K), fitted (N,) bool)``: the smoothed value of row n is
        ``sum_k w[n, k] * y[idx[n, k]]``; ``fitted`` is False where the row was not valid
        or its window held fewer than ``order + 2`` usable rows (its weights are then the
        identity).
    """
    t = np.asarray(t_s, dtype=float)
    ok = np.asarray(ok, dtype=bool) & np.isfinite(t)
    n = len(t)
    if not 0 <= int(order) <= 4:
        raise ConfigError(f"smoothing order must be 0..4, got {order}")
    if not (np.isfinite(window_s) and window_s > 0):
        raise ConfigError(f"smoothing window must be a positive number of seconds, got {window_s}")
    half_s = window_s / 2 + 1e-6
    okt = t[ok]
    period = float(np.median(np.diff(okt))) if len(okt) >= 2 else 0.0
    h = int(np.ceil(half_s / period)) + 1 if period > 0 else 0
    offs = np.arange(-h, h + 1)
    idx = np.clip(np.arange(n)[:, None] + offs[None], 0, max(n - 1, 0))
    inside = (np.arange(n)[:, None] + offs[None] >= 0) & (np.arange(n)[:, None] + offs[None] < n)
    dt = np.where(inside, t[idx] - t[:, None], np.inf)
    use = inside & ok[idx] & (np.abs(dt) <= half_s) & ok[:, None]
    # the design in units of the half window: a well-conditioned normal matrix
    x = np.where(use, dt / half_s, 0.0)
    X = x[..., None] ** np.arange(int(order) + 1)  # (N, K, p)
    A = np.einsum("nk,nki,nkj->nij", use.astype(float), X, X)
    fitted = ok & (use.sum(axis=1) >= int(order) + 2)
    if np.any(fitted):  # rows clustered at too few distinct times cannot carry the polynomial
        fitted[fitted] = np.linalg.cond(A[fitted]) < 1e10
    w = np.zeros(use.shape)
    if np.any(fitted):
        e0 = np.zeros(int(order) + 1)
        e0[0] = 1.0
        a = np.linalg.solve(A[fitted], np.broadcast_to(e0, (int(fitted.sum()), len(e0)))[..., None])[..., 0]
        w[fitted] = np.where(use[fitted], np.einsum("nkp,np->nk", X[fitted], a), 0.0)
    w[~fitted, h] = 1.0  # offset 0 is column h: the row itself
    idx[~fitted, h] = np.arange(n)[~fitted]
    return idx, w, fitted


def smooth_poses(t_s: np.ndarray, T: np.ndarray, ok: np.ndarray, window_s: float, order: int = 2) -> np.ndarray:
    """Poses (N, 4, 4) smoothed in time by a local polynomial fit (see the module doc).

    Args:
        t_s: (N,) row times (s), non-decreasing.
        T: (N, 4, 4) poses (e.g. ``T_w_b``); rows not ``ok`` may be NaN.
        ok: (N,) rows to use and smooth (the MoCap's valid rows).
        window_s: full window width (s); 0 returns ``T`` unchanged.
        order: polynomial degree (2: constant acceleration passes unchanged).

    Returns:
        (N, 4, 4): smoothed valid rows; the other rows as they were.
    """
    T0 = T = np.asarray(T, dtype=float)
    if window_s == 0 or len(T) < 3:
        return T.copy()
    ok = np.asarray(ok, bool) & np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
    T = np.where(ok[:, None, None], T, np.eye(4))  # unused rows get zero weight; no NaN * 0
    idx, w, fitted = local_polynomial_weights(t_s, ok, window_s, order)
    out = np.array(T0, dtype=float)
    if not np.any(fitted):
        return out
    f = np.flatnonzero(fitted)
    ii, ww = idx[f], w[f]
    out[f, :3, 3] = np.einsum("nk,nki->ni", ww, T[ii, :3, 3])
    R_ref = T[f, :3, :3]
    for _ in range(2):  # linearise about the first pass's (nearly noise-free) attitude
        R_m = T[ii, :3, :3]  # (F, K, 3, 3)
        d = geo.matrix_to_axis_angle(np.einsum("nji,nkjl->nkil", R_ref, R_m))
        R_ref = R_ref @ geo.axis_angle_to_matrix(np.einsum("nk,nki->ni", ww, d))
    out[f, :3, :3] = R_ref
    return out
