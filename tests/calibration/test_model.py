"""The measurement model against independent references: OpenCV's projectPoints, SciPy's
Slerp, a hand-built parameter layout."""

import numpy as np
import pytest

from gatepose import geometry as geo
from gatepose.calibration.model import ParamLayout, PoseTrack, T_b_c_of, camera_of, project_points
from gatepose.camera import Camera
from gatepose.containers import Flight


def _flight(n=50, seed=0, valid=None):
    rng = np.random.default_rng(seed)
    t_us = 1_000_000 + np.round(np.arange(n) * 1e6 / 120).astype(np.int64)
    rv = np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0)
    p = np.cumsum(rng.normal(0, 0.02, (n, 3)), axis=0) + [0, 0, 1.5]
    T = geo.se3(geo.axis_angle_to_matrix(rv), p)
    v = np.ones(n, bool) if valid is None else valid
    return Flight("flight-01a-ellipse", t_us, T, v, np.array([1]), np.tile(np.eye(4), (n, 1, 1, 1)),
                  np.full((n, 1, 4, 3), np.nan))


def test_pose_track_matches_scipy_slerp():
    from scipy.spatial.transform import Rotation, Slerp

    fl = _flight()
    tr = PoseTrack(fl)
    tq = np.linspace(0.001, fl.times_s[-1] - 0.001, 97)
    R, p = tr.at(tq)
    ref = Slerp(fl.times_s, Rotation.from_matrix(fl.T_w_b[:, :3, :3]))(tq).as_matrix()
    assert np.abs(R - ref).max() < 1e-9
    ref_p = np.stack([np.interp(tq, fl.times_s, fl.T_w_b[:, k, 3]) for k in range(3)], axis=1)
    assert np.abs(p - ref_p).max() < 1e-12


def test_usable_rows_avoid_dropouts_and_ends():
    valid = np.ones(60, bool)
    valid[30:36] = False  # a 6-row dropout: longer than 3 periods
    tr = PoseTrack(_flight(60, valid=valid))
    rows = np.arange(60)
    ok = tr.usable(rows, 0.01)  # +-10 ms = 1.2 rows
    assert not ok[0] and not ok[59]  # the window leaves the valid range
    assert not ok[29] and not ok[36]  # the window reaches into the gap
    assert ok[5] and ok[27] and ok[39]


def test_project_points_equals_opencv():
    import cv2

    fl = _flight()
    tr = PoseTrack(fl)
    cam0 = Camera.preset("tii-ellipse-lemniscate")
    R0 = geo.axis_angle_to_matrix(np.array([0.3, -1.2, 0.4]))
    full = np.array([0.01, -0.02, 0.005, 0.09, 0.02, 0.05, 0.0, 0.01, -0.02, 1.5, -2.0])
    rows = np.array([3, 3, 10, 20])
    T_b_c = T_b_c_of(full, R0)
    cam = camera_of(full, cam0)
    assert cam.K[0, 0] == pytest.approx(cam0.K[0, 0] * np.exp(0.01))
    assert cam.K[1, 2] == pytest.approx(cam0.K[1, 2] - 2.0)
    pts = []
    for r in rows:  # a point 3 m in front of each frame's camera
        T_w_c = fl.T_w_b[r] @ T_b_c
        pts.append(geo.transform_points(T_w_c, np.array([[0.4, -0.3, 3.0]]))[0])
    pix = project_points(full, R0, cam0, tr, rows, np.array(pts))
    for r, X, px in zip(rows, pts, pix):
        T_c_w = geo.invert(fl.T_w_b[r] @ T_b_c)
        ref, _ = cv2.projectPoints(X[None], cv2.Rodrigues(T_c_w[:3, :3])[0], T_c_w[:3, 3], cam.K, cam.dist)
        assert np.abs(px - ref.ravel()).max() < 1e-6


def test_param_layout_common_focal():
    lay = ParamLayout.make(time_offset=False, focal="common", principal_point=False)
    assert lay.names == ("rot_x", "rot_y", "rot_z", "t_x", "t_y", "t_z", "focal_scale")
    full = lay.expand(np.arange(7.0), np.zeros(11))
    assert full[7] == full[8] == 6.0 and full[6] == 0.0
    assert np.array_equal(lay.pick(full), np.arange(7.0))
