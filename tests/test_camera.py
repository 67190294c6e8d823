"""Camera model: projection equals cv2.projectPoints where valid; fold-back guard; undistort."""

import json

import cv2
import numpy as np
import pytest

from gatepose.camera import PRESETS, Camera, CameraError


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_projection_matches_opencv(name):
    cam = Camera.preset(name)
    rng = np.random.default_rng(0)
    P = rng.uniform([-4, -4, -1], [4, 4, 6], size=(5000, 3))
    pix, ok = cam.project(P, require_in_image=False)
    front = P[:, 2] > 1e-6
    ref, _ = cv2.projectPoints(P[front], np.zeros(3), np.zeros(3), cam.K, cam.dist)
    ref = ref.reshape(-1, 2)
    okf = ok[front]
    assert okf.sum() > 1000
    np.testing.assert_allclose(pix[front][okf], ref[okf], atol=1e-9)
    assert not ok[~front].any()


def test_critical_radius_of_ellipse_calibration():
    # spec: first positive root of 1 + 3 k1 u + 5 k2 u^2 + 7 k3 u^3 is u = 2.26
    cam = Camera.preset("tii-ellipse-lemniscate")
    assert cam.r2_max == pytest.approx(2.26, abs=0.01)
    k1, k2, _, _, k3 = cam.dist
    u = cam.r2_max
    assert 1 + 3 * k1 * u + 5 * k2 * u**2 + 7 * k3 * u**3 == pytest.approx(0, abs=1e-9)


def test_fold_back_guard():
    cam = Camera.preset("tii-ellipse-lemniscate")
    r = np.sqrt(cam.r2_max)
    # beyond the monotonic radius OpenCV's pixel folds back towards the centre
    P = np.array([[r * 1.3, 0, 1.0], [r * 0.9, 0, 1.0]])
    cv_pix, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), cam.K, cam.dist)
    pix, ok = cam.project(P, require_in_image=False)
    assert not ok[0] and np.isnan(pix[0]).all()
    assert ok[1]
    # the folded pixel would be closer to the principal point than a smaller angle's
    assert cv_pix[0, 0, 0] < cv_pix[1, 0, 0] or not np.isfinite(cv_pix[0, 0, 0])


def test_in_image_bounds():
    cam = Camera.preset("tii-ellipse-lemniscate")
    inside = cam.in_image(np.array([[0, 0], [639.9, 479.9], [640, 10], [-0.01, 10], [10, 480]]))
    assert inside.tolist() == [True, True, False, False, False]


def test_undistort_round_trip_and_opencv():
    cam = Camera.preset("tii-trackRATM-autonomous")
    rng = np.random.default_rng(3)
    xy = rng.uniform(-1.2, 1.2, size=(500, 2))
    xy = xy[np.sum(xy**2, 1) < cam.r2_max * 0.95]
    pix = cam.distort_normalized(xy)
    np.testing.assert_allclose(cam.undistort_points(pix), xy, atol=1e-10)
    # close to the centre, OpenCV's iterative undistortion agrees
    centre = np.sum(xy**2, 1) < 0.2
    ref = cv2.undistortPoints(pix[centre].reshape(-1, 1, 2), cam.K, cam.dist, R=None, P=None,
                              criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14))
    np.testing.assert_allclose(cam.undistort_points(pix[centre]), ref.reshape(-1, 2), atol=1e-6)
    und = cam.undistort(pix)
    np.testing.assert_allclose((und - cam.K[:2, 2]) / np.diag(cam.K)[:2], xy, atol=1e-10)
    rays = cam.rays(pix)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1)


def test_grouped_undistortion_round_trips_and_ignores_broken_neighbours():
    # group=4: each gate's corners iterate until that gate converged, whatever the others do
    cam = Camera.preset("tii-ellipse-lemniscate")
    rng = np.random.default_rng(4)
    xy = rng.uniform(-1.0, 1.0, size=(40, 2))
    xy = xy[np.sum(xy**2, 1) < cam.r2_max * 0.9][:32]
    pix = cam.distort_normalized(xy)
    together = cam.undistort_points(pix, group=4)
    np.testing.assert_allclose(together, xy, atol=1e-10)
    broken = pix.copy()
    broken[1] = np.nan  # gate 0: a missing corner
    broken[6] = (5000.0, -4000.0)  # gate 1: far outside the calibrated radius
    got = cam.undistort_points(broken, group=4)
    assert np.all(np.isnan(got[1]))
    assert np.array_equal(got[8:], together[8:])  # the other gates, bit for bit
    for g in range(2, len(pix) // 4):
        assert np.array_equal(got[4 * g:4 * g + 4], cam.undistort_points(pix[4 * g:4 * g + 4]))


def test_from_file_json_and_npz(tmp_path):
    cam = Camera.preset("tii-ellipse-lemniscate")
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"mtx": cam.K.tolist(), "dist": [cam.dist.tolist()]}))
    np.testing.assert_array_equal(Camera.from_file(p).K, cam.K)
    q = tmp_path / "c.npz"
    np.savez(q, mtx=cam.K, dist=cam.dist.reshape(1, 5))
    np.testing.assert_array_equal(Camera.from_file(q).dist, cam.dist)


@pytest.mark.parametrize(
    "content, message",
    [
        ('{"dist": [[0,0,0,0,0]]}', "missing field 'mtx'"),
        ('{"mtx": [[1,0],[0,1]], "dist": [[0,0,0,0,0]]}', "K must be 3x3"),
        ('{"mtx": [[1,0,0],[0,1,0],[0,0,1]], "dist": [[0,0,0]]}', "dist must have 5"),
        ("not json", "cannot read calibration"),
    ],
)
def test_from_file_errors(tmp_path, content, message):
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(CameraError, match=message):
        Camera.from_file(p)


def test_unknown_preset():
    with pytest.raises(CameraError, match="unknown camera preset"):
        Camera.preset("nope")


def test_few_points_undistort_on_floats_bit_for_bit_as_the_array_loop(monkeypatch):
    # up to 32 points iterate on Python floats: the same bits as the numpy loop, whatever the input
    import gatepose.camera as camera_mod

    rng = np.random.default_rng(8)
    for name in ("tii-ellipse-lemniscate", "tii-trackRATM-autonomous"):
        cam = Camera.preset(name)
        for trial in range(200):
            pix = rng.uniform(-1500, 2100, size=(int(rng.integers(1, 33)), 2))
            pix[rng.integers(len(pix))] = [(np.nan, 3.0), (np.inf, 0.0), (1e300, -3e307), (320.0, 240.0)][trial % 4]
            group, iterations = [0, 4, 2][trial % 3], [20, 5][trial % 2]
            small = cam.undistort_points(pix, iterations=iterations, group=group)
            monkeypatch.setattr(camera_mod, "_SCALAR_MAX_POINTS", -1)
            with np.errstate(all="ignore"):  # the extreme points overflow
                arrays = cam.undistort_points(pix, iterations=iterations, group=group)
            monkeypatch.setattr(camera_mod, "_SCALAR_MAX_POINTS", 32)
            assert np.array_equal(small, arrays, equal_nan=True)
