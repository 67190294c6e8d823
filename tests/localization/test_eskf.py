"""The ESKF's hot-loop pieces against independent references: the corner measurement and
its Jacobian (OpenCV's projection, central differences of the perturbed state), the
rotation exponential (``cv2.Rodrigues``) and the covariance propagation (the transition
matrix written out from Sola 2017, eq. 270, fresh for every step)."""

import cv2
import numpy as np

from gatepose import geometry as geo
from gatepose.camera import Camera
from gatepose.localization.eskf import GRAVITY, Eskf, FilterConfig, _exp_so3, _exp_so3_many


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


def test_exp_so3_many_against_rodrigues():
    w = np.r_[np.random.default_rng(3).normal(scale=0.5, size=(5, 3)), np.zeros((1, 3)), [[1e-9, 0, 0]]]
    np.testing.assert_allclose(_exp_so3_many(w), [cv2.Rodrigues(x)[0] for x in w], atol=1e-12)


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


def _gate_pixels(ekf: Eskf, T_w_g: np.ndarray, c_g: np.ndarray) -> np.ndarray:
    return _pixels(ekf, c_g @ T_w_g[:3, :3].T + T_w_g[:3, 3])


def test_map_gate_jacobian_against_finite_differences_of_the_gate_pose():
    ekf = _filter()
    X = _points_in_view(ekf, n=2, seed=4)
    T_w_g = np.stack([geo.se3(cv2.Rodrigues(np.array([0.1, 0.2 * i, 1.0]))[0], x) for i, x in enumerate(X)])
    ekf.set_landmarks(T_w_g, [0.03, 0.05], np.radians([1.0, 2.0]))
    assert ekf.n_states == 18 + 12 and ekf.P.shape == (30, 30)
    np.testing.assert_allclose(np.diag(ekf.P)[18:24], [0.03**2] * 3 + [np.radians(1.0) ** 2] * 3)
    c_g = np.array([[-0.3, 0.0, 0.3], [0.3, 0.0, 0.3], [0.3, 0.0, -0.3], [-0.3, 0.0, -0.3]])
    m = ekf.measure_landmarks(c_g)
    assert m.gate.tolist() == [0] * 4 + [1] * 4 and m.H_gate.shape == (8, 2, 6)
    for g in range(2):
        np.testing.assert_allclose(m.px[4 * g:4 * g + 4], _gate_pixels(ekf, T_w_g[g], c_g), atol=1e-9)
        h, num = 1e-6, np.empty((4, 2, 6))
        for j in range(6):  # X = t + dt + Exp(dpsi) R c: world translation, world rotation about the gate
            cols = []
            for sgn in (1, -1):
                d = np.zeros(6)
                d[j] = sgn * h
                T = T_w_g[g].copy()
                T[:3, 3] += d[:3]
                T[:3, :3] = cv2.Rodrigues(d[3:])[0] @ T[:3, :3]
                cols.append(_gate_pixels(ekf, T, c_g))
            num[:, :, j] = (cols[0] - cols[1]) / (2 * h)
        np.testing.assert_allclose(m.H_gate[4 * g:4 * g + 4], num, rtol=1e-5, atol=1e-3)


def test_landmark_states_do_not_move_in_propagation_and_keep_their_cross_covariance():
    ekf = _filter()
    T_w_g = np.stack([geo.se3(np.eye(3), [3.0, 0.0, 1.0]), geo.se3(np.eye(3), [0.0, 4.0, 1.0])])
    ekf.set_landmarks(T_w_g, 0.04, np.radians(2.0))
    P0 = ekf.P.copy()
    P0[2, 20] = P0[20, 2] = 1e-4  # a drone-gate correlation, as an update leaves
    ekf.P = P0.copy()
    ekf.propagate(0.002, np.array([0.3, -0.2, 9.9]), np.array([0.1, 0.2, -0.3]))
    # reference: the full (30, 30) transition matrix, identity on the gates
    F = np.eye(30)
    F[:18, :18] = ekf._F
    Q = np.diag(np.r_[ekf._q_density, np.zeros(12)]) * 0.002
    np.testing.assert_allclose(ekf.P, F @ P0 @ F.T + Q, atol=1e-15)
    np.testing.assert_array_equal(ekf.T_w_g, T_w_g)
