"""Map figure and detection strip: the view fits the track, frames are picked by what they show."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose import geometry as geo
from gatepose.camera import Camera
from gatepose.containers import GatePose
from gatepose.evaluation import strip as st
from gatepose.evaluation.plots import MapPlot, _view_box, draw_detections, image_strip, plot_map
from gatepose.gate import GateModel

CAM = Camera.preset("tii-ellipse-lemniscate")
R_C_G = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # gate x axis along the optical axis


def _gates(xs):
    return np.stack([geo.se3(np.eye(3), [x, 0.0, 1.5]) for x in xs])


def test_view_fits_the_mocap_gates_not_a_far_spurious_gate(tmp_path):
    true = _gates([-4.0, 4.0])
    far = np.concatenate([true, _gates([80.0])])
    plot = MapPlot(true, {"track mapper": far}, errors={"track mapper": {0: (3.0, 1.0), 1: (4.0, 0.5)}},
                   spurious={"track mapper": [2]}, trajectory_w=np.array([[-5.0, -2.0, 1.0], [5.0, 2.0, 1.0]]))
    box = _view_box(plot)
    assert box[1, 0] < 10 and box[0, 0] > -10 and box[0, 2] <= 0 < 3 <= box[1, 2]
    png = plot_map(tmp_path / "m.png", plot)
    import cv2

    h, w = cv2.imread(str(png)).shape[:2]
    assert w > 600 and h > 300


def _frame_with_gate(d_m=6.0, pose_err_m=None):
    """A camera at the origin (world = camera here) looking at one gate ``d_m`` ahead."""
    T_w_c = np.eye(4)
    T_w_g = geo.se3(R_C_G, [0.0, 0.0, d_m])
    poses = []
    if pose_err_m is not None:
        T = T_w_g.copy()
        T[0, 3] += pose_err_m
        poses.append(GatePose(T, 0.5, True, ""))
    return st.frame_info(st.StripFrame(0, [], poses), CAM, GateModel(), T_w_c, T_w_g[None]), T_w_g


def test_frame_info_against_a_hand_placed_gate():
    f, T_w_g = _frame_with_gate(pose_err_m=0.25)
    assert (f.n_visible, f.n_missed) == (1, 0) and f.worst_cm == pytest.approx(25.0)
    px_ref, _ = CAM.project(GateModel().inner_corners() @ R_C_G.T + T_w_g[:3, 3])
    np.testing.assert_allclose(f.truth_px[0], px_ref)
    missed, _ = _frame_with_gate(pose_err_m=None)
    assert (missed.n_visible, missed.n_missed) == (1, 1)
    far, _ = _frame_with_gate(d_m=st.MAX_VIEW_M + 1, pose_err_m=0.0)
    assert far.n_visible == 0
    # a second gate straight behind the first hides behind its frame: not in view
    both = np.stack([geo.se3(R_C_G, [0, 0, 5.0]), geo.se3(R_C_G, [0, 0, 9.0])])
    f2 = st.frame_info(st.StripFrame(0, [], []), CAM, GateModel(), np.eye(4), both)
    assert f2.n_visible == 1


def test_pick_strip_frames_shows_gates_and_the_hardest():
    frames = [st.StripFrame(r, [], [], n_visible=int(r % 3 != 0), n_missed=int(r == 7), worst_cm=float(r))
              for r in range(30)]
    picked = st.pick_strip_frames(frames, 6)
    assert len(picked) == 6 and all(f.n_visible for f in picked)
    assert [f.row for f in picked] == sorted(f.row for f in picked)
    hard = [f.row for f in picked if f.hard]
    assert hard == [7, 26, 29]  # the miss first, then the largest errors, more than 28/24 rows apart
    assert [f.row for f in st.pick_strip_frames([st.StripFrame(0, [], [])], 4)] == [0]  # nothing shows a gate
    assert st.pick_strip_frames(frames, 0) == []


def test_overlay_and_strip_with_legend():
    from gatepose.containers import Detection

    img = np.zeros((480, 640, 3), np.uint8)
    c = np.array([[100.0, 100], [200, 100], [200, 200], [100, 200]])
    out = draw_detections(img, [Detection([90, 90, 210, 210], 0.9, c, np.ones(4))],
                          [GatePose(np.eye(4), 0.4, True, "")], text="#1", truth_px=[c + 3])
    assert out[100, 100].tolist() == [0, 0, 255]  # tl corner red (BGR)
    assert out[103, 150].tolist() != [0, 0, 0]  # the MoCap outline
    s = image_strip([out] * 3, cols=2, scale=0.5, legend=True)
    assert s.shape == (2 * 240 + 40, 2 * 320, 3)
