"""Gate-consistent completion: the fourth corner from three, against cv2.projectPoints of
seeded gate poses (front and back views, the distorted TII lens), the error cases, and the
crop refiner's second look (constant-output model)."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.camera import Camera
from gatepose.containers import Detection
from gatepose.gate import GateModel
from gatepose.geometry import axis_angle_to_matrix
from gatepose.labelling.projection import image_corner_order
from gatepose.runtime.refine.complete import complete_corners, corner_candidates, predict_missing_corner
from gatepose.runtime.refine.crop import PREDICTED_QUALITY, CropRefineConfig, CropRefiner

CAM = Camera.preset("tii-ellipse-lemniscate")
GATE = GateModel()


def _view(seed: int):
    """A seeded gate pose T_c_g 2-9 m ahead, seen from the front or the back (~40 % each
    way within +-60 deg), with its 4 corners (4, 2) named as they look (cv2.projectPoints)."""
    import cv2

    rng = np.random.default_rng(seed)
    yaw = rng.uniform(-60, 60) + (180 if seed % 2 else 0)
    R_c_g0 = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # gate x along camera z
    R = R_c_g0 @ axis_angle_to_matrix(np.deg2rad([rng.uniform(-20, 20), rng.uniform(-20, 20), yaw]))
    t = np.array([rng.uniform(-1.0, 1.0), rng.uniform(-0.6, 0.6), rng.uniform(2.0, 9.0)])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    rvec, _ = cv2.Rodrigues(R)
    px, _ = cv2.projectPoints(GATE.inner_corners(), rvec, t, CAM.K, CAM.dist)
    perm = image_corner_order(T)
    return T, px.reshape(4, 2)[perm]


@pytest.mark.parametrize("seed", range(12))
def test_fourth_corner_from_three_matches_opencv(seed):
    _, corners = _view(seed)
    assert np.all(CAM.in_image(corners))
    for k in range(4):
        broken = corners.copy()
        broken[k] = np.nan
        # the true corner is one of P3P's candidates, whatever the hint
        cands = corner_candidates(broken, k, CAM, GATE, hint_px=None)
        assert 1 <= len(cands) <= 4
        assert np.min(np.linalg.norm(cands - corners[k], axis=1)) < 1e-5
        hint = corners[k] + np.array([0.2, -0.15])  # a hint near the truth picks it (seed 6: candidates 0.5 px apart)
        np.testing.assert_allclose(predict_missing_corner(broken, k, CAM, GATE, hint), corners[k], atol=1e-5)
        out = complete_corners(broken, np.arange(4) != k, CAM, GATE, hint_px=np.where(np.isnan(broken), hint, broken))
        np.testing.assert_allclose(out[k], corners[k], atol=1e-5)
        assert np.all(np.isnan(np.delete(out, k, axis=0)))


def test_sub_pixel_input_gives_a_close_prediction():
    # corners 0.3 px off: the fourth from the other three stays within a couple of pixels
    rng = np.random.default_rng(5)
    errs = []
    for seed in range(20):
        _, corners = _view(seed)
        noisy = corners + rng.normal(0, 0.3, corners.shape)
        errs.append(np.linalg.norm(predict_missing_corner(noisy, 2, CAM, GATE, corners[2] + 10) - corners[2]))
    assert np.median(errs) < 1.5


@pytest.mark.parametrize("case", ["two placed", "four placed", "nan corner", "collinear", "outside lens"])
def test_no_prediction_cases(case):
    _, corners = _view(0)
    placed = np.array([True, True, True, False])
    c = corners.copy()
    if case == "two placed":
        placed[1] = False
    elif case == "four placed":
        placed[:] = True
    elif case == "nan corner":
        c[0] = np.nan
    elif case == "collinear":
        c[:3] = CAM.distort_normalized(np.array([[-0.3, 0.1], [0.0, 0.1], [0.3, 0.1]]))  # collinear rays
    elif case == "outside lens":
        c[0] = [-5000.0, -5000.0]
    assert np.all(np.isnan(complete_corners(c, placed, CAM, GATE)))


def test_crop_refiner_second_look(tmp_path):
    """Three corners placed by the (constant) crop model, the fourth rejected by the gate's
    visibility score: it is predicted from the three, then crop-refined at the prediction."""
    from tests.runtime.test_refine_crop import _constant_model

    model = _constant_model(tmp_path / "c.onnx", 8.0, 8.0, 1.0)  # "the corner is at the crop centre"
    _, corners = _view(2)
    # every corner on an integer pixel, so the crop centre is exact
    corners = np.round(corners)
    img = np.zeros((CAM.height, CAM.width, 3), np.uint8)
    conf = np.array([1.0, 1.0, 0.05, 1.0])
    coarse = corners.copy()
    coarse[2] += [9.0, -7.0]
    det = Detection([0, 0, 10, 10], 0.9, coarse, conf)
    on = CropRefiner(model, config=CropRefineConfig(complete=True), camera=CAM, gate_model=GATE).refine(img, [det])[0]
    off = CropRefiner(model, camera=CAM).refine(img, [det])[0]  # default: no completion
    # without completion corner 2 keeps the network's position
    np.testing.assert_allclose(off.corners_px[2], coarse[2])
    assert off.corner_quality[2] == 0
    # with it: the crop centred on round(prediction); a br crop is flipped both ways, so the
    # model's (8, 8) is image round(prediction) - 8 + (15 - 8)
    pred = predict_missing_corner(off.corners_px, 2, CAM, GATE, coarse[2])  # from the placed three
    assert np.linalg.norm(pred - corners[2]) < 3.0  # they moved by up to 1 px
    np.testing.assert_allclose(on.corners_px[2], np.round(pred) - 1, atol=1e-9)
    assert on.corner_quality[2] > 0
    np.testing.assert_allclose(on.corners_px[[0, 1, 3]], off.corners_px[[0, 1, 3]])
    # a second look that moves too far leaves the prediction, marked as such
    far = CropRefiner(model, config=CropRefineConfig(complete=True, complete_max_shift_px=0.1), camera=CAM).refine(img, [det])[0]
    np.testing.assert_allclose(far.corners_px[2], pred)
    assert far.corner_quality[2] == PREDICTED_QUALITY
    coarse_fb = CropRefiner(model, config=CropRefineConfig(complete=True, complete_max_shift_px=0.1, complete_fallback="coarse"),
                            camera=CAM).refine(img, [det])[0]
    np.testing.assert_allclose(coarse_fb.corners_px[2], coarse[2])
    with pytest.raises(ValueError, match="complete_fallback"):
        CropRefineConfig(complete_fallback="guess")


def test_rescore_leaves_predicted_corners_out(tmp_path):
    """A corner completion predicted (quality PREDICTED_QUALITY, its second look too far) is
    no corner the model placed: the rescored score is 0.9 x the three placed corners' 0.7."""
    from tests.runtime.test_refine_crop import _constant_model

    model = _constant_model(tmp_path / "c.onnx", 8.0, 8.0, 1.0, quality=0.7)
    _, corners = _view(2)
    corners = np.round(corners)
    img = np.zeros((CAM.height, CAM.width, 3), np.uint8)
    det = Detection([0, 0, 10, 10], 0.9, corners, np.array([1.0, 1.0, 0.05, 1.0]))
    cfg = CropRefineConfig(complete=True, complete_max_shift_px=0.1, rescore=True)
    out = CropRefiner(model, config=cfg, camera=CAM, gate_model=GATE).refine(img, [det])[0]
    assert out.corner_quality[2] == PREDICTED_QUALITY
    np.testing.assert_allclose(out.corner_quality[[0, 1, 3]], 0.7, rtol=1e-6)
    assert out.score == pytest.approx(0.9 * 0.7, rel=1e-6)


def _brightness_model(path, crop_px=8):
    """ONNX: corner at the crop centre, spread 6 - 60 * mean(crop): bright crops are sure."""
    import onnx
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("crops", TensorProto.FLOAT, ["n", 3, crop_px, crop_px])
    y = helper.make_tensor_value_info("corner", TensorProto.FLOAT, ["n", 3])
    c = (crop_px - 1) / 2
    nodes = [helper.make_node("ReduceMean", ["crops"], ["m"], axes=[1, 2, 3], keepdims=0),
             helper.make_node("Unsqueeze", ["m", "ax"], ["m1"]),  # (n, 1)
             helper.make_node("Mul", ["m1", "w"], ["z"]),  # (n, 3) = m * (0, 0, -60)
             helper.make_node("Add", ["z", "b"], ["corner"])]
    init = [helper.make_tensor("ax", TensorProto.INT64, [1], [1]),
            helper.make_tensor("w", TensorProto.FLOAT, [1, 3], [0.0, 0.0, -60.0]),
            helper.make_tensor("b", TensorProto.FLOAT, [1, 3], [c, c, 6.0])]  # centre of the flipped crop
    m = helper.make_model(helper.make_graph(nodes, "bright", [x], [y], initializer=init),
                          opset_imports=[helper.make_opsetid("", 13)])
    m.ir_version = 8
    onnx.save(m, str(path))
    return path


def test_the_image_picks_among_candidates(tmp_path):
    """Two P3P candidates; the network's corner is nearer the wrong one, but only the true
    one has a (bright) corner in its crop: the second look takes the true one."""
    import cv2

    _, corners = _view(2)
    k = 2
    cands = corner_candidates(corners, k, CAM, GATE)
    assert len(cands) == 2
    wrong = cands[np.argmax(np.linalg.norm(cands - corners[k], axis=1))]
    assert np.linalg.norm(wrong - corners[k]) > 10
    img = np.zeros((CAM.height, CAM.width, 3), np.uint8)
    cv2.circle(img, tuple(int(round(v)) for v in corners[k]), 2, (255, 255, 255), -1)
    coarse = corners.copy()
    coarse[k] = wrong + 0.7 * (wrong - corners[k]) / np.linalg.norm(wrong - corners[k])
    det = Detection([0, 0, 10, 10], 0.9, coarse, np.array([1.0, 1.0, 0.0, 1.0]))
    # first pass: the three dark corners pass only with a lenient spread; use a constant
    # model for them by giving the refiner pre-placed corners through a first refine
    ref = CropRefiner(_brightness_model(tmp_path / "b.onnx"), camera=CAM, gate_model=GATE,
                      config=CropRefineConfig(max_spread_px=6.5, complete=True))
    out = ref.refine(img, [det])[0]
    assert out.corner_quality[k] > 0
    assert np.linalg.norm(out.corners_px[k] - corners[k]) < 2.0  # crop centres are whole pixels
    # the network's hint alone would have taken the wrong candidate
    assert np.linalg.norm(predict_missing_corner(out.corners_px, k, CAM, GATE, coarse[k]) - wrong) < 1.5
