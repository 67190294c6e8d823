"""PnP: exact recovery on noise-free projections, agreement with cv2.solvePnP, rejections."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

import gatepose.pose as pose_mod
from gatepose.camera import Camera
from gatepose.gate import GateModel
from gatepose.geometry import axis_angle_to_matrix, invert, rotation_angle, se3
from gatepose.pose import R_G_Q, PnPConfig, estimate_gate_pose, square_object_points

CAM = Camera.preset("tii-ellipse-lemniscate")
GATE = GateModel()
# Gate facing the camera: gate x (normal) -> camera z, gate y (left) -> camera -x, gate z (up) -> camera -y.
R_C_G0 = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def random_visible_poses(n: int, seed: int = 0, camera: Camera = CAM, max_tilt_deg: float = 55.0,
                         dist_range=(2.0, 12.0)) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = axis_angle_to_matrix(axis * np.deg2rad(rng.uniform(0, max_tilt_deg))) @ R_C_G0
        d = rng.uniform(*dist_range)
        ray = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.45, 0.45), 1.0])
        T = se3(R, d * ray / np.linalg.norm(ray))
        _, ok = camera.project(GATE.inner_corners() @ R.T + T[:3, 3])
        if ok.all():
            out.append(T)
    return out


def project_corners(T_c_g: np.ndarray, camera: Camera = CAM) -> np.ndarray:
    pix, ok = camera.project(GATE.inner_corners() @ T_c_g[:3, :3].T + T_c_g[:3, 3])
    assert ok.all()
    return pix


def pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    dt = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    dr = float(np.rad2deg(rotation_angle(T_a[:3, :3].T @ T_b[:3, :3])))
    return dt, dr


def test_object_point_mapping_matches_gate_corners():
    # The fixed square-frame -> gate-frame rotation sends OpenCV's corner order onto tl, tr, br, bl.
    q = square_object_points(GATE.inner_side)
    np.testing.assert_allclose(q @ R_G_Q.T, GATE.inner_corners(), atol=1e-15)
    assert np.isclose(np.linalg.det(R_G_Q), 1.0)


@pytest.mark.parametrize("seed", range(4))
def test_noise_free_recovery_exact(seed):
    for T_true in random_visible_poses(25, seed=seed):
        est = estimate_gate_pose(project_corners(T_true), CAM, GATE, visibility=np.full(4, 2))
        assert est.ok, est.reason
        dt, dr = pose_error(est.T_c_g, T_true)
        assert dt < 1e-3 and dr < 0.01, (dt, dr)
        assert est.reprojection_error_px < 1e-6


def test_agrees_with_cv2_solvepnp():
    # OpenCV's own iterative PnP on the gate-frame corners with the full distortion model.
    n_cmp = 0
    for T_true in random_visible_poses(30, seed=7, max_tilt_deg=35.0, dist_range=(2.0, 8.0)):
        pix = project_corners(T_true)
        est = estimate_gate_pose(pix, CAM, GATE)
        ok, rvec, tvec = cv2.solvePnP(GATE.inner_corners(), pix.reshape(4, 1, 2), CAM.K, CAM.dist,
                                      flags=cv2.SOLVEPNP_ITERATIVE)
        assert ok
        T_cv = se3(cv2.Rodrigues(rvec)[0], tvec.reshape(3))
        # cv2's approximate undistortion may start it in a wrong basin: compare where it converged.
        if pose_error(T_cv, T_true)[0] > 0.05:
            continue
        n_cmp += 1
        dt, dr = pose_error(est.T_c_g, T_cv)
        assert dt < 1e-3 and dr < 0.01, (dt, dr)
    assert n_cmp >= 20


def test_agrees_with_cv2_ippe_square_without_distortion():
    pinhole = CAM.with_intrinsics(dist=np.zeros(5))
    for T_true in random_visible_poses(10, seed=3, camera=pinhole):
        pix = project_corners(T_true, pinhole)
        est = estimate_gate_pose(pix, pinhole, GATE)
        ok, rvec, tvec = cv2.solvePnP(square_object_points(GATE.inner_side), pix.reshape(4, 1, 2),
                                      pinhole.K, np.zeros(5), flags=cv2.SOLVEPNP_IPPE_SQUARE)
        T_cv = se3(cv2.Rodrigues(rvec)[0], tvec.reshape(3)) @ invert(se3(R_G_Q, np.zeros(3)))
        dt, dr = pose_error(est.T_c_g, T_cv)
        assert dt < 1e-3 and dr < 0.01


def test_seen_from_behind_returns_flipped_gate():
    T_true = random_visible_poses(1, seed=11)[0]
    # The camera now sees the back: image top-left is the gate's (0, -s/2, +s/2).
    T_back = T_true @ np.diag([-1.0, -1.0, 1.0, 1.0])
    pix = project_corners(T_back)
    est = estimate_gate_pose(pix, CAM, GATE)
    assert est.ok
    dt, dr = pose_error(est.T_c_g, T_back)
    assert dt < 1e-3 and dr < 0.01


def test_noisy_corners_small_error():
    rng = np.random.default_rng(5)
    T_true = random_visible_poses(1, seed=2, dist_range=(3.0, 4.0))[0]
    pix = project_corners(T_true) + rng.normal(scale=0.5, size=(4, 2))
    est = estimate_gate_pose(pix, CAM, GATE)
    assert est.ok and 0 < est.reprojection_error_px < 2.0
    assert pose_error(est.T_c_g, T_true)[0] < 0.15


GOOD = project_corners(random_visible_poses(1, seed=1, dist_range=(3.0, 5.0))[0])


def _repeated():
    c = GOOD.copy()
    c[1] = c[0] + 0.2
    return c


def _collinear():
    c = GOOD.copy()
    c[1] = (c[0] + c[2]) / 2  # tr on the tl-br diagonal
    return c


def _nonconvex():
    c = GOOD.copy()
    centre = c.mean(axis=0)
    c[1] = centre - 0.3 * (c[1] - centre)  # tr pulled past the centre: a reflex angle
    return c


def _nan():
    c = GOOD.copy()
    c[2, 0] = np.nan
    return c


def _far_edge():
    c = GOOD.copy()
    c[0] = [1.0, 240.0]  # the calibration cannot reach the image's left edge
    return c


@pytest.mark.parametrize("corners, visibility, reason", [
    (_nan(), None, "non-finite corners"),
    (np.full((4, 2), np.inf), None, "non-finite corners"),
    (GOOD[:3], None, "bad shape"),
    ("abc", None, "bad shape"),
    (GOOD, [2, 2, 0, 2], "fewer than 4 visible corners"),
    (GOOD, [2, 2, 2], "fewer than 4 visible corners"),
    (_repeated(), None, "repeated corners"),
    (np.tile(GOOD[:1], (4, 1)), None, "repeated corners"),
    (_collinear(), None, "collinear corners"),
    (_nonconvex(), None, "not a convex quadrilateral"),
    (_far_edge(), None, "outside calibrated radius"),
])
def test_rejections(corners, visibility, reason):
    est = estimate_gate_pose(corners, CAM, GATE, visibility=visibility)
    assert not est.ok
    assert est.reason == reason
    assert np.all(np.isnan(est.T_c_g))


def test_good_corners_accepted_with_visibility():
    assert estimate_gate_pose(GOOD, CAM, GATE, visibility=[2, 1, 2, 2]).ok


def test_solution_behind_camera_rejected(monkeypatch):
    # Force IPPE to return only a mirrored solution behind the camera (z < 0).
    def fake(xy_n, side):
        return [(np.zeros(3), np.array([0.0, 0.0, -4.0]), 1.0)]

    monkeypatch.setattr(pose_mod, "_solve_ippe", fake)
    monkeypatch.setattr(pose_mod, "_refine_lm", lambda c, cam, s, r, t, it: (r, t))
    est = estimate_gate_pose(GOOD, CAM, GATE)
    assert not est.ok and est.reason == "behind camera"


def test_no_solution_rejected(monkeypatch):
    monkeypatch.setattr(pose_mod, "_solve_ippe", lambda xy_n, side: [])
    est = estimate_gate_pose(GOOD, CAM, GATE)
    assert not est.ok and est.reason == "no PnP solution"


def test_config_threshold_changes_repeated_check():
    c = GOOD.copy()
    c[1] = c[0] + np.array([3.0, 0.0])
    assert estimate_gate_pose(c, CAM, GATE, config=PnPConfig(min_corner_distance_px=5.0)).reason == \
        "repeated corners"


def test_random_corners_never_raise():
    # Fuzz: random pixel quadruples (inside and outside the image) never raise; accepted ones
    # are finite, in front of the camera and re-project to the reported error.
    from gatepose.pose import reprojection_error_px

    rng = np.random.default_rng(0)
    n_ok = 0
    for _ in range(300):
        c = rng.uniform([-50, -50], [690, 530], size=(4, 2))
        est = estimate_gate_pose(c, CAM, GATE)
        if est.ok:
            n_ok += 1
            assert np.all(np.isfinite(est.T_c_g)) and est.T_c_g[2, 3] > 0
            assert est.reprojection_error_px == pytest.approx(reprojection_error_px(est.T_c_g, c, CAM, GATE))
        else:
            assert est.reason
    assert n_ok > 0


# ------------------------------------------------------------------ batched PnP

REFERENCE = Path(__file__).resolve().parent / "data" / "pnp-reference-flight06a.npz"


def test_batched_poses_match_the_reference_flight():
    """All gates of a frame in one pass give the poses that the one-gate-at-a-time PnP before
    it gave (tests/data/pnp-reference-flight06a.npz, written by that code: detector and
    crop-model corners of 120 frames of flight-06a, plus 200 random quadruples), to 1e-6,
    with the same rejections."""
    from gatepose.pose import estimate_gate_poses

    ref = np.load(REFERENCE)
    got = estimate_gate_poses(ref["corners_px"], CAM, GATE, ref["visibility"])
    reasons = np.array([p.reason for p in got])
    assert (reasons == ref["reason"]).all()
    ok = reasons == ""
    assert ok.sum() > 250
    T = np.array([p.T_c_g for p in got])
    assert np.abs(T[ok] - ref["T_c_g"][ok]).max() < 1e-6
    err = np.array([p.reprojection_error_px for p in got])
    assert np.allclose(err[ok], ref["error_px"][ok], atol=1e-6)


def test_batched_equals_one_gate_at_a_time():
    from gatepose.pose import estimate_gate_poses

    ref = np.load(REFERENCE)
    C, V = ref["corners_px"][::7], ref["visibility"][::7]
    batch = estimate_gate_poses(C, CAM, GATE, V)
    for c, v, b in zip(C, V, batch):
        one = estimate_gate_pose(c, CAM, GATE, visibility=v)
        assert one.reason == b.reason
        if one.ok:
            assert np.abs(one.T_c_g - b.T_c_g).max() < 1e-12


def test_grouped_undistortion_is_bit_identical_to_one_group_alone():
    ref = np.load(REFERENCE)["corners_px"][:40]
    together = CAM.undistort_points(ref.reshape(-1, 2), group=4).reshape(-1, 4, 2)
    alone = np.array([CAM.undistort_points(c) for c in ref])
    assert np.array_equal(np.isnan(together), np.isnan(alone))
    assert np.array_equal(np.nan_to_num(together), np.nan_to_num(alone))


def test_noise_free_input_skips_refinement(monkeypatch):
    # IPPE on exactly undistorted, noise-free corners is exact: only its other (mirrored,
    # inexact) solution is refined
    calls = []
    real = pose_mod._refine_lm
    monkeypatch.setattr(pose_mod, "_refine_lm", lambda *a: calls.append(1) or real(*a))
    T_true = random_visible_poses(1, seed=4)[0]
    est = estimate_gate_pose(project_corners(T_true), CAM, GATE, config=PnPConfig(refine_above_px=1e-6))
    assert est.ok and np.allclose(est.T_c_g, T_true, atol=1e-7) and len(calls) == 1
    estimate_gate_pose(project_corners(T_true) + 0.3, CAM, GATE, config=PnPConfig(refine_above_px=1e-6))
    assert len(calls) == 3  # noisy corners: both solutions are refined


def test_batch_of_nothing_and_of_rejections():
    from gatepose.pose import estimate_gate_poses

    assert estimate_gate_poses(np.zeros((0, 4, 2)), CAM, GATE) == []
    got = estimate_gate_poses(np.stack([_nan(), GOOD, _repeated()]), CAM, GATE)
    assert [p.reason for p in got] == ["non-finite corners", "", "repeated corners"]


def test_border_px_is_the_corners_nearest_distance_to_the_image_border():
    from gatepose.pose import estimate_gate_poses, image_border_px

    pinhole = Camera(np.array([[330.0, 0, 319.5], [0, 330.0, 239.5], [0, 0, 1]]), np.zeros(5))
    # hand-derived for 640 x 480: x >= 90, y >= 50, 639 - x >= 329, 479 - y >= 229 -> 50
    a = np.array([[100.0, 50], [300, 60], [310, 250], [90, 240]])
    b = np.array([[600.0, 300], [630, 300], [631, 470], [601, 476]])  # 639 - 631 = 8, 479 - 476 = 3 -> 3
    np.testing.assert_allclose(image_border_px(np.stack([a, b]), 640, 480), [50.0, 3.0])
    assert image_border_px(a - [200.0, 0], 640, 480)[0] == -110.0  # outside the image: negative
    poses = estimate_gate_poses(np.stack([a, b, np.full((4, 2), 5.0)]), pinhole, GateModel())
    assert poses[0].ok and poses[0].border_px == 50.0
    assert poses[1].ok and poses[1].border_px == 3.0
    assert not poses[2].ok and poses[2].border_px == np.inf  # rejected (repeated corners): unknown


@pytest.mark.parametrize("name", ["tii-ellipse-lemniscate", "tii-trackRATM-autonomous", "tii-trackRATM-piloted"])
def test_lens_reach_bounds_every_pixel_the_calibrated_radius_projects_to(name):
    # no point inside the calibrated radius, distorted and moved by up to the residual bound,
    # lands beyond the reach below which PnP skips the Newton undistortion
    cam = Camera.preset(name)
    cfg = PnPConfig()
    cc = pose_mod._camera_constants(cam)
    reach2 = pose_mod._lens_reach2(cam, cc, cfg)
    rng = np.random.default_rng(2)
    r = np.sqrt(cam.r2_max) * np.concatenate([rng.uniform(0, 1, 4000), 1 - rng.uniform(0, 1e-6, 4000)])
    phi = rng.uniform(0, 2 * np.pi, len(r))
    pix = cam.distort_normalized(np.stack([r * np.cos(phi), r * np.sin(phi)], 1))
    pix += cfg.max_undistort_residual_px * rng.uniform(-0.7, 0.7, pix.shape)
    assert not any(pose_mod._beyond(u, v, cc, reach2) for u, v in pix.tolist())
    # and the image corners are beyond it (none of the TII calibrations reaches them)
    assert pose_mod._beyond(0.0, 0.0, cc, reach2) and pose_mod._beyond(639.0, 479.0, cc, reach2)


def test_skipping_the_undistortion_beyond_the_lens_changes_no_rejection(monkeypatch):
    from gatepose.pose import estimate_gate_poses

    rng = np.random.default_rng(9)
    corners = rng.uniform([-100, -100], [740, 580], size=(400, 4, 2))
    corners[::2] = rng.uniform([0, 0], [640, 480], size=(200, 1, 2)) + \
        rng.uniform(5, 60, size=(200, 1, 1)) * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
    for name in ("tii-ellipse-lemniscate", "tii-trackRATM-autonomous"):
        cam = Camera.preset(name)
        fast = [p.reason for p in estimate_gate_poses(corners, cam, GATE)]
        monkeypatch.setattr(pose_mod, "_lens_reach2", lambda *a: np.inf)
        full = [p.reason for p in estimate_gate_poses(corners, cam, GATE)]
        monkeypatch.undo()
        assert fast == full
        assert 20 < fast.count("outside calibrated radius") and 50 < fast.count("")


def test_scalar_projection_matches_opencv():
    # the per-corner distortion PnP scores candidates with, against cv2.projectPoints
    rng = np.random.default_rng(6)
    P = np.column_stack([rng.uniform(-1, 1, (200, 2)), rng.uniform(1.0, 5.0, 200)])
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), CAM.K, CAM.dist)
    cc = pose_mod._camera_constants(CAM)
    got = np.array([pose_mod._distort(x / z, y / z, cc) for x, y, z in P.tolist()])
    np.testing.assert_allclose(got, ref.reshape(-1, 2), atol=1e-9)


def test_candidate_transforms_are_rodrigues_bit_for_bit():
    # PnP's per-candidate transforms on floats: geometry.axis_angle_to_matrix's rotations exactly
    rng = np.random.default_rng(12)
    r = rng.normal(size=(300, 3)) * rng.choice([1e-14, 1e-6, 1.0, 3.0], size=(300, 1))
    r[:3] = [[0.0, 0.0, 0.0], [np.pi, 0.0, 0.0], [0.0, -1e-13, 0.0]]
    t = rng.normal(size=(300, 3))
    for n in (1, 2, 5, 300):
        T = pose_mod._transforms(r[:n].tolist(), t[:n].tolist())
        assert np.array_equal(T[:, :3, :3], axis_angle_to_matrix(r[:n]))
        assert np.array_equal(T[:, :3, 3], t[:n]) and np.array_equal(T[:, 3], np.tile([0.0, 0, 0, 1], (n, 1)))
    # and against OpenCV's Rodrigues, an independent implementation
    for v in r[3:40]:
        np.testing.assert_allclose(pose_mod._transforms([v.tolist()], [[0.0, 0, 0]])[0, :3, :3], cv2.Rodrigues(v)[0],
                                   atol=1e-12)
