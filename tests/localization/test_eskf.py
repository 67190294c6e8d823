"""The ESKF's hot-loop pieces against independent references: the corner measurement and
its Jacobian (OpenCV's projection, central differences of the perturbed state), the
rotation exponential (``cv2.Rodrigues``) and the covariance propagation (the transition
matrix written out from Sola 2017, eq. 270, fresh for every step)."""

import cv2
import numpy as np

from gatepose import geometry as geo
from gatepose.camera import Camera
from gatepose.localization.eskf import GRAVITY, Eskf, FilterConfig, _exp_so3


def _filter(seed: int = 0) -> Eskf:
    rng = np.random.default_rng(seed)
    T_b_c = geo.se3(cv2.Rodrigues(np.array([1.2, -1.1, 1.3]))[0], np.array([0.1, 0.0, 0.05]))
    ekf = Eskf(T_b_c, Camera.preset("tii-ellipse-lemniscate"))
    ekf.initialize(geo.se3(cv2.Rodrigues(rng.normal(scale=0.3, size=3))[0], np.array([1.0, -2.0, 1.5])),
                   rng.normal(size=3), rng.normal(scale=0.1, size=3), rng.normal(scale=0.01, size=3))
    ekf.R_b_c = ekf.R_b_c @ cv2.Rodrigues(np.radians([1.0, -2.0, 0.5]))[0]  # a mount estimate off the nominal
    return ekf


def _points_in_view(ekf: Eskf, n: int = 12, seed: int = 1) -> np.ndarray:
    """World points in front of the camera, inside the image, 2-8 m away."""
    rng = np.random.default_rng(seed)
    cam = ekf.camera
    px = rng.uniform([40, 40], [cam.width - 40, cam.height - 40], size=(n, 2))
    ray = np.c_[cam.undistort_points(px), np.ones(n)] * rng.uniform(2, 8, size=(n, 1))
    q_b = ray @ ekf.R_b_c.T + ekf.t_b_c
    return q_b @ ekf.R.T + ekf.p


def _pixels(ekf: Eskf, X: np.ndarray) -> np.ndarray:
    pc = (X - ekf.p) @ ekf.R @ ekf.R_b_c - ekf.t_b_c @ ekf.R_b_c
    out, _ = cv2.projectPoints(pc, np.zeros(3), np.zeros(3), ekf.camera.K, ekf.camera.dist)
    return out.reshape(-1, 2)


def test_measure_pixels_and_jacobian_against_opencv_and_finite_differences():
    ekf = _filter()
    X = _points_in_view(ekf)
    m = ekf.measure(X)
    assert m.ok.all() and m.projected.all()
    np.testing.assert_allclose(m.px, _pixels(ekf, X), atol=1e-9)
    h = 1e-6
    num = np.empty((len(X), 2, 9))
    for j in range(9):
        d = np.zeros(9)
        d[j] = h
        cols = []
        for sgn in (1, -1):
            e = _filter()
            e.p = e.p + sgn * d[0:3]
            e.R = e.R @ cv2.Rodrigues(sgn * d[3:6])[0]
            e.R_b_c = e.R_b_c @ cv2.Rodrigues(sgn * d[6:9])[0]
            cols.append(_pixels(e, X))
        num[:, :, j] = (cols[0] - cols[1]) / (2 * h)
    np.testing.assert_allclose(m.H, num, rtol=1e-5, atol=1e-3)


def test_points_behind_or_beyond_the_lens_are_not_measured():
    ekf = _filter()
    X = _points_in_view(ekf, n=3)
    c = ekf.p + ekf.R @ ekf.t_b_c  # the optical centre in the world
    behind = 2 * c - X[0]  # mirrored through the centre: in the camera frame z < 0
    close = c + (X[1] - c) * (0.05 / np.linalg.norm(X[1] - c))  # 5 cm in front: projected, no update
    m = ekf.measure(np.stack([behind, close, X[2]]))
    np.testing.assert_array_equal(m.projected, [False, True, True])
    np.testing.assert_array_equal(m.ok, [False, False, True])
    used = ekf.update_corners(np.stack([behind, close, X[2]]), np.vstack([m.px[:2], m.px[2] + 1.0]))
    np.testing.assert_array_equal(used, [False, False, True])


def test_exp_so3_against_rodrigues():
    rng = np.random.default_rng(2)
    for w in [*rng.normal(size=(20, 3)), np.array([3.0, 0.1, -0.2]), np.array([1e-9, -2e-9, 5e-10]), np.zeros(3)]:
        np.testing.assert_allclose(_exp_so3(w), cv2.Rodrigues(w)[0], atol=1e-12)


def test_propagation_covariance_against_a_fresh_transition_matrix():
    ekf = _filter()
    cfg = FilterConfig()
    rng = np.random.default_rng(3)
    for dt in (0.002, 0.0015, 0.004):  # a different dt each step: nothing of the last step stays in F
        a_m, w_m = rng.normal(size=3) + [0, 0, GRAVITY], rng.normal(size=3)
        R, P = ekf.R.copy(), ekf.P.copy()
        a_b, w_b = a_m - ekf.ba, w_m - ekf.bg
        ekf.propagate(dt, a_m, w_m)
        F = np.eye(18)
        F[0:3, 3:6] = np.eye(3) * dt
        F[3:6, 6:9] = -R @ geo.skew(a_b) * dt
        F[3:6, 9:12] = -R * dt
        F[6:9, 6:9] = cv2.Rodrigues(w_b * dt)[0].T
        F[6:9, 12:15] = -np.eye(3) * dt
        Q = np.diag(np.repeat([0.0, cfg.accel_noise**2, cfg.gyro_noise**2, cfg.accel_bias_walk**2,
                               cfg.gyro_bias_walk**2, 0.0], 3) * dt)
        np.testing.assert_allclose(ekf.P, F @ P @ F.T + Q, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(ekf.R, R @ cv2.Rodrigues(w_b * dt)[0], atol=1e-14)
