"""gatepose.pose_smoothing against SciPy's Savitzky-Golay filter and NumPy's polyfit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import savgol_filter

from gatepose import geometry as geo
from gatepose.errors import ConfigError
from gatepose.pose_smoothing import local_polynomial_weights, smooth_poses

DT = 1 / 120


def _poses(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    return geo.se3(R, p)


def _noisy_track(n: int = 200, seed: int = 0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    p = np.stack([3 + 20 * t - 15 * t ** 2, 1 - 4 * t + 9 * t ** 2, 2 + 0.5 * t ** 3], 1)
    return t, p, p + rng.normal(0, 0.001, p.shape)


def test_positions_match_scipy_savgol_inside():
    t, _, y = _noisy_track()
    T = _poses(np.tile(np.eye(3), (len(t), 1, 1)), y)
    window_s = 10 * DT  # rows within +-5 periods: 11 rows
    out = smooth_poses(t, T, np.ones(len(t), bool), window_s, order=2)
    ref = savgol_filter(y, 11, 2, axis=0)
    np.testing.assert_allclose(out[5:-5, :3, 3], ref[5:-5], atol=1e-12)
    # at the ends the window is cut: a local quadratic over the rows on hand
    for n in (0, 2, len(t) - 1):
        m = np.flatnonzero(np.abs(t - t[n]) <= window_s / 2 + 1e-6)
        for k in range(3):
            c = np.polyfit(t[m] - t[n], y[m, k], 2)
            assert out[n, k, 3] == pytest.approx(np.polyval(c, 0.0), abs=1e-10)


def test_invalid_rows_are_skipped_and_kept():
    t, _, y = _noisy_track(seed=1)
    T = _poses(np.tile(np.eye(3), (len(t), 1, 1)), y)
    ok = np.ones(len(t), bool)
    ok[50:54] = False
    T[50:52] = np.nan  # a NaN dropout next to a frozen one
    out = smooth_poses(t, T, ok, 10 * DT, order=2)
    assert np.all(np.isnan(out[50:52])) and np.array_equal(out[52:54], T[52:54])
    for n in (47, 55, 60):
        m = np.flatnonzero((np.abs(t - t[n]) <= 5 * DT + 1e-6) & ok)
        c = np.polyfit(t[m] - t[n], y[m, 0], 2)
        assert out[n, 0, 3] == pytest.approx(np.polyval(c, 0.0), abs=1e-10)


def test_polynomials_of_the_order_pass_unchanged():
    t = np.arange(100) * DT
    quad = np.stack([5 * t ** 2 - t, 30 * t, np.full_like(t, 2.0)], 1)
    T = _poses(np.tile(np.eye(3), (100, 1, 1)), quad)
    np.testing.assert_allclose(smooth_poses(t, T, np.ones(100, bool), 0.09, 2)[:, :3, 3], quad, atol=1e-12)
    cubic = quad + np.stack([40 * t ** 3, 0 * t, 0 * t], 1)
    T3 = _poses(np.tile(np.eye(3), (100, 1, 1)), cubic)
    assert np.abs(smooth_poses(t, T3, np.ones(100, bool), 0.09, 2)[:, 0, 3] - cubic[:, 0]).max() > 1e-6
    np.testing.assert_allclose(smooth_poses(t, T3, np.ones(100, bool), 0.09, 3)[:, :3, 3], cubic, atol=1e-11)


def test_rotation_about_one_axis_is_savgol_of_the_angle():
    rng = np.random.default_rng(2)
    t = np.arange(150) * DT
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    theta = 0.3 + 2.0 * t + 4.0 * t ** 2 + rng.normal(0, np.radians(0.2), len(t))
    R0 = geo.axis_angle_to_matrix(np.array([0.2, -0.4, 1.0]))
    R = R0 @ geo.axis_angle_to_matrix(theta[:, None] * axis)
    out = smooth_poses(t, _poses(R, np.zeros((len(t), 3))), np.ones(len(t), bool), 10 * DT, 2)
    ref = R0 @ geo.axis_angle_to_matrix(savgol_filter(theta, 11, 2)[:, None] * axis)
    err = geo.rotation_angle(np.einsum("nji,njk->nik", out[5:-5, :3, :3], ref[5:-5]))
    assert err.max() < 1e-9


def test_constant_rate_rotation_passes_and_noise_drops():
    rng = np.random.default_rng(3)
    t = np.arange(240) * DT
    w = np.array([1.5, -3.0, 2.0])  # rad/s about a fixed body axis
    R0 = geo.axis_angle_to_matrix(np.array([0.5, 0.1, -0.3]))
    R_true = R0 @ geo.axis_angle_to_matrix(t[:, None] * w)
    T = _poses(R_true, np.zeros((len(t), 3)))
    ok = np.ones(len(t), bool)
    clean = smooth_poses(t, T, ok, 0.09, 2)
    assert geo.rotation_angle(np.einsum("nji,njk->nik", clean[:, :3, :3], R_true)).max() < 1e-9
    noisy = R_true @ geo.axis_angle_to_matrix(rng.normal(0, np.radians(0.2), (len(t), 3)))
    out = smooth_poses(t, _poses(noisy, np.zeros((len(t), 3))), ok, 0.09, 2)
    before = geo.rotation_angle(np.einsum("nji,njk->nik", noisy, R_true))[10:-10]
    after = geo.rotation_angle(np.einsum("nji,njk->nik", out[:, :3, :3], R_true))[10:-10]
    # 11 rows, quadratic: the centre's variance drops to 0.2 of a row's (SG's first weight, 89/429)
    assert np.sqrt(np.mean(after ** 2)) < 0.55 * np.sqrt(np.mean(before ** 2))


def test_weights_and_errors():
    t = np.arange(30) * DT
    ok = np.ones(30, bool)
    ok[[1, 3, 5, 7]] = False
    idx, w, fitted = local_polynomial_weights(t, ok, 10 * DT, 2)
    assert not fitted[1] and not fitted[0] and fitted[10]  # row 0: 3 valid rows in its window, a quadratic needs 4
    np.testing.assert_allclose(w[fitted].sum(axis=1), 1.0, atol=1e-12)  # a constant passes
    assert np.all(w[~ok] == np.where(np.arange(w.shape[1]) == w.shape[1] // 2, 1.0, 0.0))
    T = _poses(np.tile(np.eye(3), (30, 1, 1)), np.zeros((30, 3)))
    assert np.array_equal(smooth_poses(t, T, ok, 0.0), T)
    with pytest.raises(ConfigError, match="order"):
        smooth_poses(t, T, ok, 0.09, order=7)
    with pytest.raises(ConfigError, match="window"):
        smooth_poses(t, T, ok, -1.0)
