"""Geometry: seeded round trips and independent references (OpenCV Rodrigues, SciPy)."""

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from gatepose import geometry as G


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def random_T(rng, n):
    R = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    return G.se3(R, rng.normal(size=(n, 3)) * 3)


def test_invert_and_compose(rng):
    T = random_T(rng, 50)
    I = G.compose(T, G.invert(T))
    np.testing.assert_allclose(I, np.broadcast_to(np.eye(4), I.shape), atol=1e-12)
    np.testing.assert_allclose(G.invert(T), np.linalg.inv(T), atol=1e-12)
    A, B, C = random_T(rng, 3)
    np.testing.assert_allclose(G.compose(A, B, C), A @ B @ C)


def test_transform_points(rng):
    T = random_T(rng, 1)[0]
    p = rng.normal(size=(10, 3))
    ph = np.c_[p, np.ones(10)] @ T.T
    np.testing.assert_allclose(G.transform_points(T, p), ph[:, :3], atol=1e-12)


def test_quaternion_matches_scipy(rng):
    R = Rotation.random(200, random_state=7)
    q_xyzw = R.as_quat()
    q_wxyz = np.c_[q_xyzw[:, 3], q_xyzw[:, :3]]
    np.testing.assert_allclose(G.quat_wxyz_to_matrix(q_wxyz), R.as_matrix(), atol=1e-12)
    back = G.matrix_to_quat_wxyz(R.as_matrix())
    # q and -q are the same rotation; ours has w >= 0
    sign = np.sign(q_wxyz[:, :1])
    np.testing.assert_allclose(back, q_wxyz * sign, atol=1e-9)


def test_quaternion_near_180_degrees():
    for axis in np.eye(3):
        R = G.axis_angle_to_matrix(axis * np.pi)
        q = G.matrix_to_quat_wxyz(R)
        np.testing.assert_allclose(G.quat_wxyz_to_matrix(q), R, atol=1e-12)


def test_axis_angle_matches_opencv(rng):
    for rvec in rng.normal(size=(20, 3)):
        R_cv, _ = cv2.Rodrigues(rvec)
        np.testing.assert_allclose(G.axis_angle_to_matrix(rvec), R_cv, atol=1e-12)
        r_back = G.matrix_to_axis_angle(R_cv)
        np.testing.assert_allclose(G.axis_angle_to_matrix(r_back), R_cv, atol=1e-10)
        np.testing.assert_allclose(r_back.ravel(), cv2.Rodrigues(R_cv)[0].ravel(), atol=1e-8)


def test_skew_is_the_cross_product(rng):
    a, b = rng.normal(size=(5, 2, 3)), rng.normal(size=(5, 2, 3))
    np.testing.assert_allclose(G.skew(a) @ b[..., None], np.cross(a, b)[..., None], atol=1e-12)
    np.testing.assert_allclose(G.skew([1.0, 2.0, 3.0]), [[0, -3, 2], [3, 0, -1], [-2, 1, 0]])


def test_rpy_matches_scipy_zyx(rng):
    rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(30, 3))
    ref = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    np.testing.assert_allclose(G.rpy_to_matrix(rpy), ref, atol=1e-12)
    np.testing.assert_allclose(G.matrix_to_rpy(ref), rpy, atol=1e-9)


def test_column_major_rotation_hand_built():
    # Rotation of +90 deg about z: columns are (0,1,0), (-1,0,0), (0,0,1).
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    rot9 = np.array([0, 1, 0, -1, 0, 0, 0, 0, 1], dtype=float)  # column after column
    np.testing.assert_array_equal(G.rotation_from_column_major(rot9), R)
    np.testing.assert_array_equal(G.rotation_to_column_major(R), rot9)
    with pytest.raises(ValueError):
        G.rotation_from_column_major(np.zeros(8))


def test_interpolation_matches_scipy_slerp(rng):
    t = np.array([0.0, 1.0, 2.5, 4.0])
    T = random_T(rng, 4)
    tq = np.linspace(-0.5, 4.5, 41)
    Ti, ok = G.interpolate_poses(tq, t, T)
    np.testing.assert_array_equal(ok, (tq >= 0) & (tq <= 4))
    slerp = Slerp(t, Rotation.from_matrix(T[:, :3, :3]))
    inside = ok
    np.testing.assert_allclose(Ti[inside, :3, :3], slerp(tq[inside]).as_matrix(), atol=1e-9)
    for k in range(3):
        np.testing.assert_allclose(Ti[inside, k, 3], np.interp(tq[inside], t, T[:, k, 3]), atol=1e-12)
    # exact at samples
    Ts, _ = G.interpolate_poses(t, t, T)
    np.testing.assert_allclose(Ts, T, atol=1e-12)


def test_interpolation_batched_gates_and_mask(rng):
    t = np.arange(5.0)
    T = random_T(rng, 10).reshape(5, 2, 4, 4)
    valid = np.array([1, 1, 0, 1, 1], bool)
    Ti, ok = G.interpolate_poses(np.array([2.0]), t, T, valid)
    assert Ti.shape == (1, 2, 4, 4) and ok.all()
    ref, _ = G.interpolate_poses(np.array([0.5]), np.array([0.0, 1.0]), T[[1, 3]])
    np.testing.assert_allclose(Ti, ref, atol=1e-12)
    with pytest.raises(ValueError):
        G.interpolate_poses(np.array([0.0]), np.array([1.0, 0.0]), T[:2])


def test_average_rotations_sign_invariant(rng):
    R0 = Rotation.random(random_state=3)
    noise = Rotation.from_rotvec(rng.normal(size=(100, 3)) * 0.01)
    Rs = (R0 * noise).as_matrix()
    Rm = G.average_rotations(Rs)
    assert np.degrees(G.rotation_angle(Rm.T @ R0.as_matrix())) < 0.3
    np.testing.assert_allclose(Rm, Rotation.from_matrix(Rs).mean().as_matrix(), atol=1e-6)


def test_gate_symmetry(rng):
    T = random_T(rng, 20)
    flipped = G.flip_gate(T)
    dt, dr = G.gate_pose_distance(T, flipped)
    np.testing.assert_allclose(dt, 0, atol=1e-12)
    np.testing.assert_allclose(dr, 0, atol=1e-6)
    # canonical representative is the same for T and its flip
    c1, c2 = G.canonical_gate_pose(T), G.canonical_gate_pose(flipped)
    np.testing.assert_allclose(c1, c2, atol=1e-12)
    assert np.all(c1[:, 0, 0] >= 0)
    # a real 10 deg yaw difference is still 10 deg
    R10 = G.se3(G.axis_angle_to_matrix(np.array([0, 0, np.radians(10)])), np.zeros(3))
    _, d = G.gate_pose_distance(T[0], T[0] @ R10)
    assert np.degrees(d) == pytest.approx(10, abs=1e-6)


def test_project_to_so3(rng):
    R = Rotation.random(5, random_state=9).as_matrix()
    Rn = G.project_to_so3(R + rng.normal(size=R.shape) * 1e-3)
    np.testing.assert_allclose(np.linalg.det(Rn), 1, atol=1e-12)
    assert np.all(np.degrees(G.rotation_angle(np.swapaxes(Rn, 1, 2) @ R)) < 0.5)


@pytest.mark.parametrize("seed", range(6))
def test_upright_gate_undoes_quarter_turns_about_the_normal(seed):
    rng = np.random.default_rng(seed)
    # an upright gate (z up, random yaw, small tilt), turned by k x 90 deg about its x axis
    T = G.se3(G.rpy_to_matrix([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-np.pi, np.pi)]),
                rng.normal(size=3))
    for k in range(4):
        turned = T @ G.se3(G.axis_angle_to_matrix(np.array([k * np.pi / 2, 0, 0])), np.zeros(3))
        up = G.upright_gate(turned)
        np.testing.assert_allclose(up, T, atol=1e-12)
    batch = np.stack([T, T @ G.se3(G.axis_angle_to_matrix(np.array([np.pi, 0, 0])), np.zeros(3))])
    np.testing.assert_allclose(G.upright_gate(batch), np.stack([T, T]), atol=1e-12)
    np.testing.assert_allclose(G.upright_gate(T @ G.GATE_FLIP), T @ G.GATE_FLIP, atol=1e-12)
