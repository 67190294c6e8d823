"""Containers check shapes and values when built, and copy their inputs."""

import numpy as np
import pytest

from gatepose.containers import Detection, Flight, GateLabel, GatePose, MapGate


def test_gate_label_valid_and_copy():
    corners = np.array([[1.0, 2], [3, 4], [5, 6], [7, 8]])
    lab = GateLabel([4, 5, 6, 7], corners, [2, 2, 1, 0])
    corners[0, 0] = 99
    assert lab.corners_px[0, 0] == 1.0  # a copy, not a view
    assert lab.n_visible == 3
    np.testing.assert_allclose(lab.box_xyxy, [1, 1.5, 7, 8.5])
    with pytest.raises(ValueError):
        lab.corners_px[0, 0] = 5  # read-only


@pytest.mark.parametrize(
    "box, corners, vis, match",
    [
        ([1, 2, 3], np.zeros((4, 2)), [2] * 4, "box_xywh must have shape"),
        ([1, 2, 3, 4], np.zeros((3, 2)), [2] * 4, "corners_px must have shape"),
        ([1, 2, 3, 4], np.zeros((4, 2)), [2, 2, 3, 2], "visibility must be in"),
        ([1, 2, np.nan, 4], np.zeros((4, 2)), [2] * 4, "finite"),
    ],
)
def test_gate_label_errors(box, corners, vis, match):
    with pytest.raises(ValueError, match=match):
        GateLabel(box, corners, vis)


def test_detection_and_pose():
    d = Detection([0, 0, 10, 10], 0.9, np.zeros((4, 2)), np.ones(4))
    assert np.isnan(d.corner_quality).all()
    d2 = d.with_corners(np.ones((4, 2)), np.full(4, 0.5))
    assert d2.corners_px[0, 0] == 1 and d.corners_px[0, 0] == 0
    rej = GatePose.rejected("collinear corners")
    assert not rej.ok and rej.reason == "collinear corners"
    with pytest.raises(ValueError):
        GatePose(np.full((4, 4), np.nan))
    assert MapGate(np.eye(4), 3).hits == 3


def test_flight_shapes():
    n, g = 5, 2
    f = Flight("flight-01a-ellipse", np.arange(n) * 8333, np.tile(np.eye(4), (n, 1, 1)),
               np.ones(n, bool), [1, 2], np.tile(np.eye(4), (n, g, 1, 1)), np.zeros((n, g, 4, 3)))
    assert len(f) == n and f.n_gates == g
    np.testing.assert_allclose(f.times_s[1], 0.008333)
    with pytest.raises(ValueError, match="T_w_g_rigid"):
        Flight("x", np.arange(n), np.tile(np.eye(4), (n, 1, 1)), np.ones(n, bool), [1, 2],
               np.tile(np.eye(4), (n, 3, 1, 1)), np.zeros((n, g, 4, 3)))
