"""Learned crop refinement: crop geometry (flips, padding) by hand, the ONNX contract with
a constant-output model, the refine gating, the mode dispatcher, and the committed model
on rendered gates (the ray-cast scenes of test_refine.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gatepose.containers import Detection
from gatepose.errors import ConfigError, InputError
from gatepose.runtime.refine.crop import (DEFAULT_CROP_MODEL, CropRefineConfig, CropRefiner, corner_confidence,
                                          corner_crops, crop_flips, crop_input, uncrop)
from gatepose.runtime.refine.modes import REFINE_MODES, make_refiner


def test_flips_show_every_corner_as_top_left():
    assert crop_flips([0, 1, 2, 3]).tolist() == [[False, False], [True, False], [True, True], [False, True]]
    # an L-shaped bright corner drawn as each kind, cropped around it: all four crops equal
    crops = []
    for k, (sx, sy) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)]):
        img = np.zeros((60, 60, 3), np.uint8)
        c = np.array([30, 30])
        xs = sorted([c[0], c[0] + sx * 10])
        ys = sorted([c[1], c[1] + sy * 10])
        img[c[1], xs[0]:xs[1] + 1] = 255  # the arm along x, from the corner
        img[ys[0]:ys[1] + 1, c[0]] = 255
        # a flip maps crop pixel i to 15 - i: centre the crop half a pixel over, so the
        # corner pixel lands on index 8 of every flipped crop
        centre = c + [int(sx < 0), int(sy < 0)]
        cr, origin = corner_crops(img, centre[None].astype(float), [k], 16)
        crops.append(cr[0])
        # the corner pixel itself maps back exactly
        uv = np.array([[8.0, 8.0]]) if k == 0 else None
        if uv is not None:
            np.testing.assert_allclose(uncrop(uv, origin, [k], 16), [[30.0, 30.0]])
    for cr in crops[1:]:
        np.testing.assert_array_equal(cr, crops[0])


@pytest.mark.parametrize("k", range(4))
def test_uncrop_inverts_the_flip(k):
    rng = np.random.default_rng(k)
    img = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    p = np.array([[20.0, 17.0]])
    crops, origin = corner_crops(img, p, [k], 16)
    # the image pixel (23, 19) appears in the flipped crop at (u, v): find it and map back
    q = np.array([23, 19])
    u, v = q - origin[0]
    fx, fy = crop_flips([k])[0]
    u2, v2 = (15 - u if fx else u), (15 - v if fy else v)
    np.testing.assert_array_equal(crops[0, v2, u2], img[19, 23])
    np.testing.assert_allclose(uncrop([[u2, v2]], origin, [k], 16), [q])


def test_model_input_is_the_crops_channel_first_over_255():
    # crop_input writes each crop flipped and channel-first at once: the same float32 bits as
    # the crops of corner_crops transposed and divided, at the borders and off the image too
    rng = np.random.default_rng(3)
    for trial in range(60):
        shape = (int(rng.integers(10, 90)), int(rng.integers(10, 90))) + ((3,) if trial % 4 else ())
        img = rng.integers(0, 256, shape, dtype=np.uint8)
        centres = rng.uniform(-30, 120, size=(int(rng.integers(0, 9)), 2))
        kinds = rng.integers(0, 4, len(centres))
        crops, origin = corner_crops(img, centres, kinds, 16)
        x, origin2 = crop_input(img, centres, kinds, 16)
        ref = np.ascontiguousarray(crops.transpose(0, 3, 1, 2), dtype=np.float32) / np.float32(255.0)
        assert x.dtype == np.float32 and x.flags.c_contiguous and np.array_equal(x, ref)
        assert np.array_equal(origin, origin2)
    # by hand: a br corner (both flips), its crop centred on (20, 10), so origin (12, 2): the
    # image pixel (21, 12) is crop pixel (9, 10) before the flips, (15 - 9, 15 - 10) = (6, 5) after
    img = np.zeros((40, 40, 3), np.uint8)
    img[12, 21, 1] = 255
    x, origin = crop_input(img, np.array([[20.0, 10.0]]), [2], 16)
    assert origin.tolist() == [[12, 2]] and x[0, 1, 5, 6] == 1.0 and x.sum() == 1.0


def test_crops_outside_the_image_are_zero_padded():
    img = np.full((20, 30, 3), 7, np.uint8)
    crops, origin = corner_crops(img, np.array([[1.0, 1.0], [500.0, 500.0], [np.nan, 3.0]]), [0, 1, 2], 8)
    assert crops.shape == (3, 8, 8, 3)
    assert origin[0].tolist() == [-3, -3]
    assert np.all(crops[0, :3] == 0) and np.all(crops[0, 3:, 3:] == 7)
    assert np.all(crops[1] == 0) and np.all(crops[2] == 0)
    grey = corner_crops(img[:, :, 0], np.array([[10.0, 10.0]]), [0], 8)[0]
    assert grey.shape == (1, 8, 8, 3)


def _constant_model(path, u, v, spread, crop_px=16, quality=None):
    """An ONNX model that answers (u, v, spread[, quality]) for every crop (the contract, no
    learning); with a quality, the sidecar names the fourth output like a trained one's."""
    import json

    import onnx
    from onnx import TensorProto, helper

    vals = [u, v, spread] + ([quality] if quality is not None else [])
    x = helper.make_tensor_value_info("crops", TensorProto.FLOAT, ["n", 3, crop_px, crop_px])
    y = helper.make_tensor_value_info("corner", TensorProto.FLOAT, ["n", len(vals)])
    const = helper.make_tensor("c", TensorProto.FLOAT, [1, len(vals)], vals)
    if quality is not None:
        Path(str(path) + ".json").write_text(json.dumps({"crop_px": crop_px,
                                                         "outputs": ["u", "v", "spread_px", "quality"]}))
    nodes = [helper.make_node("ReduceMean", ["crops"], ["m"], axes=[1, 2, 3], keepdims=0),  # (n,)
             helper.make_node("Unsqueeze", ["m", "ax"], ["m1"]),  # (n, 1)
             helper.make_node("Mul", ["m1", "zero"], ["z"]),
             helper.make_node("Add", ["z", "c"], ["corner"])]
    g = helper.make_graph(nodes, "const", [x], [y], initializer=[
        const, helper.make_tensor("ax", TensorProto.INT64, [1], [1]), helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0])])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 13)])
    m.ir_version = 8
    onnx.save(m, str(path))
    return path


def test_refiner_maps_model_output_back_per_corner(tmp_path):
    # the model always says "the corner is 2 px right and 1 px below the crop centre" (as a tl)
    model = _constant_model(tmp_path / "c.onnx", 8 + 2.0, 8 + 1.0, 1.0)
    ref = CropRefiner(model, config=CropRefineConfig(max_shift_px=5, max_spread_px=4, min_corner_conf=0.3))
    img = np.zeros((100, 120, 3), np.uint8)
    c = np.array([[30.0, 30.0], [80.0, 30.0], [80.0, 70.0], [30.0, 70.0]])
    det = Detection([20, 20, 90, 80], 0.9, c, np.array([1.0, 1.0, 0.1, 1.0]))
    out = ref.refine(img, [det])[0]
    # crops start at round(c) - 8; a flipped axis reads 15 - u. tl: (22 + 10, 22 + 9); tr
    # (mirrored in x): (72 + 15 - 10, 31); br: kept (low corner conf); bl: (32, 62 + 15 - 9)
    np.testing.assert_allclose(out.corners_px, [[32, 31], [77, 31], [80, 70], [32, 68]])
    assert out.corner_quality[2] == 0 and np.all(out.corner_quality[[0, 1, 3]] > 0)
    assert det.corners_px[0].tolist() == [30.0, 30.0]  # input untouched
    # too far / too uncertain: everything kept
    far = CropRefiner(_constant_model(tmp_path / "f.onnx", 15.0, 15.0, 1.0), config=CropRefineConfig(max_shift_px=5))
    np.testing.assert_array_equal(far.refine(img, [det])[0].corners_px, c)
    vague = CropRefiner(_constant_model(tmp_path / "v.onnx", 9.0, 9.0, 9.0))
    assert np.all(vague.refine(img, [det])[0].corner_quality == 0)
    assert ref.refine(img, []) == []


@pytest.mark.parametrize("quality, min_quality, moved", [(0.8, 0.5, True), (0.5, 0.5, True), (0.3, 0.5, False),
                                                         (0.06, None, True), (0.04, None, False)])
def test_learned_quality_gates_the_corner(tmp_path, quality, min_quality, moved):
    """A model with a quality output: a corner moves only where the quality reaches
    ``min_quality`` (default 0.05), whatever the spread (9 px here, over the 6 px limit of
    models without a quality), and the quality becomes its corner_quality."""
    model = _constant_model(tmp_path / "q.onnx", 8 + 2.0, 8 + 1.0, 9.0, quality=quality)
    cfg = CropRefineConfig() if min_quality is None else CropRefineConfig(min_quality=min_quality)
    ref = CropRefiner(model, config=cfg)
    assert ref.has_quality
    img = np.zeros((100, 120, 3), np.uint8)
    c = np.array([[30.0, 30.0], [80.0, 30.0], [80.0, 70.0], [30.0, 70.0]])
    out = ref.refine(img, [Detection([20, 20, 90, 80], 0.9, c, np.ones(4))])[0]
    if moved:
        np.testing.assert_allclose(out.corners_px[0], [32, 31])
        np.testing.assert_allclose(out.corner_quality, quality, rtol=1e-6)
    else:
        np.testing.assert_array_equal(out.corners_px, c)
        assert np.all(out.corner_quality == 0)
    pred, spread, q = ref.predict(img, np.zeros((0, 2)), np.zeros(0, int))
    assert pred.shape == (0, 2) and q.shape == (0,)


def test_refiner_errors(tmp_path):
    with pytest.raises(InputError, match="crop model not found"):
        CropRefiner(tmp_path / "missing.onnx")
    with pytest.raises(ConfigError, match="refine must be one of"):
        make_refiner("sharpen", None)
    assert REFINE_MODES == ("none", "edge", "crop", "crop+edge")


def test_crop_then_edge_prefers_clean_edges(tmp_path, monkeypatch):
    """crop+edge: the edge result where it refined (quality > 0), the crop result elsewhere."""
    import gatepose.runtime.refine.edge as edge_mod

    model = _constant_model(tmp_path / "c.onnx", 9.0, 8.0, 1.0)  # crop: +1 px in x (as a tl)

    def fake_edge(image, d, camera, gm, cfg=None):  # edge: refines corner 0 only, to (0, 0)
        c = np.array(d.corners_px, float)
        c[0] = 0.0
        return d.with_corners(c, np.array([0.9, 0.0, 0.0, 0.0]))

    monkeypatch.setattr(edge_mod, "refine_detection", fake_edge)
    fn = make_refiner("crop+edge", camera=None, crop_model=model)
    img = np.zeros((100, 120, 3), np.uint8)
    c = np.array([[30.0, 30.0], [80.0, 30.0], [80.0, 70.0], [30.0, 70.0]])
    out = fn(img, [Detection([20, 20, 90, 80], 0.9, c, np.ones(4))])[0]
    np.testing.assert_allclose(out.corners_px, [[0, 0], [78, 30], [78, 69], [31, 69]])
    assert out.corner_quality[0] == pytest.approx(0.9)
    assert make_refiner("none", None)(img, []) == []


@pytest.mark.skipif(not DEFAULT_CROP_MODEL.is_file(), reason="no committed crop model")
def test_committed_crop_model_on_rendered_gates():
    """The committed crop model (trained on simulated flights and scenes) on the ray-cast
    test scenes: corners 4 px off come back to a median under 1 px."""
    from tests.runtime.test_refine import SCENES, perturb, render_gate, true_corners

    ref = CropRefiner()
    errs, coarse_errs = [], []
    for name, T in SCENES.items():
        img = render_gate(T)
        gt = true_corners(T)
        for seed in range(3):
            c = perturb(gt, seed)
            out = ref.refine(img, [Detection([0, 0, 10, 10], 0.9, c, np.ones(4))])[0]
            errs.append(np.linalg.norm(out.corners_px - gt, axis=1))
            coarse_errs.append(np.linalg.norm(c - gt, axis=1))
    e, ce = np.concatenate(errs), np.concatenate(coarse_errs)
    print(f"crop model on ray-cast scenes: coarse median {np.median(ce):.2f} -> {np.median(e):.2f} px")
    assert np.median(e) < 1.0 < np.median(ce)


@pytest.mark.skipif(not DEFAULT_CROP_MODEL.is_file(), reason="no committed crop model")
def test_committed_crop_model_knows_when_no_corner_is_there():
    """Its learned quality (never trained on these ray-cast scenes): high at the gate's
    corners (4 px off), low on crops of the opening's middle and of a blank image, where
    the refiner then keeps the coarse corners."""
    from tests.runtime.test_refine import SCENES, perturb, render_gate, true_corners

    ref = CropRefiner()
    assert ref.has_quality
    for name, T in SCENES.items():
        img = render_gate(T)
        gt = true_corners(T)
        c = perturb(gt, 0)
        _, _, q_corner = ref.predict(img, c, np.arange(4))
        _, _, q_middle = ref.predict(img, np.repeat(gt.mean(0, keepdims=True), 4, 0), np.arange(4))
        _, _, q_blank = ref.predict(np.zeros_like(img), c, np.arange(4))
        assert np.all(q_corner > 0.5), name
        assert np.all(q_middle < ref.config.min_quality) and np.all(q_blank < ref.config.min_quality), name
        blank = ref.refine(np.zeros_like(img), [Detection([0, 0, 10, 10], 0.9, c, np.ones(4))])[0]
        np.testing.assert_array_equal(blank.corners_px, c)


@pytest.mark.parametrize("quality, expected", [
    ([0.25, 1.0, 0.0, np.nan], 0.5),      # sqrt(0.25 * 1): unplaced corners (0, NaN) left out
    ([0.5, 0.5, 0.5, 0.5], 0.5),
    ([0.1, 0.2, 0.4, 0.8], 0.2828427124746190),  # (0.1 * 0.2 * 0.4 * 0.8) ** 0.25
    ([0.0, 0.0, 0.0, 0.0], 1.0),           # nothing placed: the score stays
    ([np.nan] * 4, 1.0),
])
def test_corner_confidence_is_the_geometric_mean_of_placed_corners(quality, expected):
    assert corner_confidence(np.array(quality)) == pytest.approx(expected, rel=1e-12)


def test_rescore_multiplies_the_score_by_the_corners_quality(tmp_path):
    """A constant model of quality 0.7: a gate with its four corners placed scores 0.9 * 0.7;
    one with a corner off the image (not placed) too; off, or for a model without a learned
    quality, the score stays; unset, the sidecar's ``inference.rescore`` decides."""
    import json

    model = _constant_model(tmp_path / "c.onnx", 8 + 2.0, 8 + 1.0, 1.0, quality=0.7)
    img = np.zeros((100, 120, 3), np.uint8)
    inside = np.array([[30.0, 30.0], [80.0, 30.0], [80.0, 70.0], [30.0, 70.0]])
    cut = inside.copy()
    cut[1, 0] = 130.0  # tr off the image: kept coarse, quality 0
    dets = [Detection([20, 20, 90, 80], 0.9, c, np.ones(4)) for c in (inside, cut)]
    on = CropRefiner(model, config=CropRefineConfig(max_shift_px=5, rescore=True))
    a, b = on.refine(img, dets)
    assert a.score == pytest.approx(0.9 * 0.7, rel=1e-6) and b.score == pytest.approx(0.9 * 0.7, rel=1e-6)
    assert b.corner_quality[1] == 0 and on.describe()["rescore"] is True
    off = CropRefiner(model, config=CropRefineConfig(max_shift_px=5, rescore=False)).refine(img, dets)
    assert [d.score for d in off] == [0.9, 0.9]
    np.testing.assert_allclose(off[0].corners_px, a.corners_px)  # the corners do not change
    assert CropRefiner(model, config=CropRefineConfig(max_shift_px=5)).refine(img, dets)[0].score == 0.9
    side = Path(str(model) + ".json")
    meta = json.loads(side.read_text())
    side.write_text(json.dumps({**meta, "inference": {"rescore": True}}))
    assert CropRefiner(model, config=CropRefineConfig(max_shift_px=5)).refine(img, dets)[0].score == pytest.approx(0.63)
    side.write_text(json.dumps({**meta, "inference": {"rescore": "yes"}}))
    with pytest.raises(InputError, match=r"c.onnx.json: inference.rescore must be true or false"):
        CropRefiner(model)
    three = _constant_model(tmp_path / "s.onnx", 8 + 2.0, 8 + 1.0, 1.0)  # no learned quality
    assert CropRefiner(three, config=CropRefineConfig(max_shift_px=5, max_spread_px=4, rescore=True)
                       ).refine(img, dets)[0].score == 0.9


def test_second_look_is_centred_on_the_first_answer(tmp_path):
    """A constant model answers "+2, +1 px from the crop centre" (as a tl; mirrored for the
    other kinds: tr -3 / +1, br -3 / -2, bl +2 / -2, test above). The second look starts
    from the first answer and moves as far again, so the mean of the two is 1.5 x the first
    move; a corner the first look did not place is not looked at again."""
    import json

    model = _constant_model(tmp_path / "c.onnx", 8 + 2.0, 8 + 1.0, 1.0, quality=0.7)
    img = np.zeros((100, 120, 3), np.uint8)
    c = np.array([[30.0, 30.0], [80.0, 30.0], [80.0, 70.0], [30.0, 70.0]])
    cut = c.copy()
    cut[1, 0] = 130.0  # off the image: never looked at
    ref = CropRefiner(model, config=CropRefineConfig(max_shift_px=5, looks=2))
    a, b = ref.refine(img, [Detection([20, 20, 90, 80], 0.9, x, np.ones(4)) for x in (c, cut)])
    move = np.array([[2, 1], [-3, 1], [-3, -2], [2, -2]], float)
    np.testing.assert_allclose(a.corners_px, c + 1.5 * move)
    np.testing.assert_allclose(b.corners_px[[0, 2, 3]], cut[[0, 2, 3]] + 1.5 * move[[0, 2, 3]])
    np.testing.assert_array_equal(b.corners_px[1], cut[1])
    np.testing.assert_allclose(a.corner_quality, 0.7, rtol=1e-6)  # the first look's quality
    # a first answer off the image (tr moved 3 px left of x = 2) is not looked at again
    edge = np.array([[10.0, 30.0], [2.0, 30.0], [2.0, 70.0], [10.0, 70.0]])
    e = ref.refine(img, [Detection([0, 20, 10, 80], 0.9, edge, np.ones(4))])[0]
    np.testing.assert_allclose(e.corners_px[[1, 2]], edge[[1, 2]] + move[[1, 2]])  # one move: x = -1
    np.testing.assert_allclose(e.corners_px[[0, 3]], edge[[0, 3]] + 1.5 * move[[0, 3]])  # in the image: two
    one = CropRefiner(model, config=CropRefineConfig(max_shift_px=5, looks=1))
    once = one.refine(img, [Detection([20, 20, 90, 80], 0.9, c, np.ones(4))])[0]
    np.testing.assert_allclose(once.corners_px, c + move)
    for bad in ({"looks": 3}, {"looks": True}, {"rescore": "no"}):
        with pytest.raises(ConfigError, match="looks must be 1 or 2|rescore must be true or false"):
            CropRefineConfig(**bad)
    side = Path(str(model) + ".json")  # unset: the sidecar's inference.looks, else 1
    meta = json.loads(side.read_text())
    assert CropRefiner(model).looks == 1
    side.write_text(json.dumps({**meta, "inference": {"looks": 2}}))
    own = CropRefiner(model, config=CropRefineConfig(max_shift_px=5))
    assert own.looks == 2 and own.describe()["looks"] == 2
    np.testing.assert_allclose(own.refine(img, [Detection([20, 20, 90, 80], 0.9, c, np.ones(4))])[0].corners_px,
                               a.corners_px)
    for bad in (3, True):
        side.write_text(json.dumps({**meta, "inference": {"looks": bad}}))
        with pytest.raises(InputError, match=r"c.onnx.json: inference.looks must be 1 or 2"):
            CropRefiner(model)


@pytest.mark.skipif(not DEFAULT_CROP_MODEL.is_file(), reason="no committed crop model")
def test_rescore_with_the_committed_model_uses_its_own_qualities():
    """Independent reference: SciPy's geometric mean of the qualities the refiner reports
    without rescoring, on the ray-cast scenes (qualities differ per corner there)."""
    from scipy.stats import gmean

    from tests.runtime.test_refine import SCENES, perturb, render_gate, true_corners

    plain = CropRefiner(config=CropRefineConfig(rescore=False))
    rescored = CropRefiner(config=CropRefineConfig(rescore=True))
    for name, T in SCENES.items():
        img = render_gate(T)
        det = Detection([0, 0, 10, 10], 0.8, perturb(true_corners(T), 1), np.ones(4))
        q = plain.refine(img, [det])[0].corner_quality
        placed = q > 0
        assert placed.any(), name
        assert rescored.refine(img, [det])[0].score == pytest.approx(0.8 * gmean(q[placed]), rel=1e-6), name


@pytest.mark.skipif(not DEFAULT_CROP_MODEL.is_file(), reason="no committed crop model")
def test_openvino_backend_agrees_with_onnx_runtime():
    pytest.importorskip("openvino")
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    pts = rng.uniform(40, 400, (8, 2))
    kinds = np.arange(8) % 4
    a, sa, _ = CropRefiner().predict(img, pts, kinds)
    b, sb, _ = CropRefiner(backend="openvino", precision="f32").predict(img, pts, kinds)
    np.testing.assert_allclose(b, a, atol=1e-3)
    c, _, _ = CropRefiner(backend="openvino").predict(img, pts, kinds)  # bf16 on AMX CPUs
    assert np.abs(c - a).max() < 0.5


def test_crops_equal_padded_slices():
    """Every crop == the slice of a zero-padded image, flipped as its corner says."""
    rng = np.random.default_rng(3)
    img = rng.integers(0, 255, (61, 83, 3), np.uint8)
    S = 16
    centres = np.concatenate([rng.uniform(-20, 100, (40, 2)), [[np.nan, 5.0], [0.0, 0.0], [82.0, 60.0]]])
    kind = rng.integers(0, 4, len(centres))
    crops, origin = corner_crops(img, centres, kind, S)
    pad = 12 * S
    padded = np.pad(img, ((pad, pad), (pad, pad), (0, 0)))
    for c, o, k in zip(crops, origin, kind):
        want = padded[o[1] + pad:o[1] + pad + S, o[0] + pad:o[0] + pad + S]
        if k in (1, 2):  # tr, br: mirrored left-right
            want = want[:, ::-1]
        if k in (2, 3):  # br, bl: mirrored top-bottom
            want = want[::-1]
        np.testing.assert_array_equal(c, want)
    assert corner_crops(img, np.zeros((0, 2)), np.zeros(0, int), S)[0].shape == (0, S, S, 3)
@pytest.mark.parametrize("tta, shift", [(1, [0.0, 0.0]), (2, [0.5, 0.0]), (4, [0.5, 0.5])])
def test_tta_averages_the_crops_one_pixel_over(tmp_path, tta, shift):
    """A constant model answers the same crop position for every view; the views' crops
    start 0 or 1 px over (TTA_OFFSETS_PX), so mapped back they lie 0 or 1 px apart and
    their mean moves by half a pixel per offset axis, for every corner kind alike."""
    model = _constant_model(tmp_path / "c.onnx", 8 + 2.0, 8 + 1.0, 1.0, quality=0.7)
    ref = CropRefiner(model, config=CropRefineConfig(max_shift_px=5, tta=tta))
    img = np.zeros((100, 120, 3), np.uint8)
    c = np.array([[30.0, 30.0], [80.0, 30.0], [80.0, 70.0], [30.0, 70.0]])
    out = ref.refine(img, [Detection([20, 20, 90, 80], 0.9, c, np.ones(4))])[0]
    # one view (test above): tl (32, 31), tr (77, 31), br (77, 68), bl (32, 68)
    np.testing.assert_allclose(out.corners_px, np.array([[32, 31], [77, 31], [77, 68], [32, 68]]) + shift)
    np.testing.assert_allclose(out.corner_quality, 0.7, rtol=1e-6)
    assert ref.predict(img, np.zeros((0, 2)), np.zeros(0, int))[0].shape == (0, 2)
    with pytest.raises(ConfigError, match="tta must be one of"):
        CropRefineConfig(tta=3)


def test_small_gates_are_refined_enlarged(tmp_path):
    """A constant model answers "2 px right, 1 px below the crop centre" (as a tl). A gate
    narrower than ``zoom_below_px`` is looked at enlarged 2x, so the answer is 1 and 0.5
    image px from its crop centre; a wider gate is looked at as it is."""
    model = _constant_model(tmp_path / "c.onnx", 8 + 2.0, 8 + 1.0, 1.0, quality=0.7)
    cfg = CropRefineConfig(max_shift_px=5, zoom_below_px=40, zoom=2.0)
    img = np.zeros((100, 120, 3), np.uint8)
    small = np.array([[40.25, 30.25], [70.25, 30.25], [70.25, 60.25], [40.25, 60.25]])  # 30 px wide
    wide = small * [1.5, 1.0] - [20, 0]                                              # 45 px wide
    ref = CropRefiner(model, config=cfg)
    out_s, out_w = ref.refine(img, [Detection([0, 0, 99, 99], 0.9, c, np.ones(4)) for c in (small, wide)])
    # unzoomed the answer is +2 / +1 px from the corner, mirrored -3 / -2 (the flip is about the
    # crop's pixel centres: 15 - u); enlarged 2x (the part from x 30, y 20 on: 10 px around the
    # corners), the corners sit on whole pixels of it (2 * 10.25 + 0.5 = 21) and every answer
    # is half as far in the image: tl +1 / +0.5, tr -1.5 / +0.5, br -1.5 / -1, bl +1 / -1
    np.testing.assert_allclose(out_s.corners_px, small + [[1.0, 0.5], [-1.5, 0.5], [-1.5, -1.0], [1.0, -1.0]])
    plain_ref = CropRefiner(model, config=CropRefineConfig(max_shift_px=5))
    plain = plain_ref.refine(img, [Detection([0, 0, 99, 99], 0.9, wide, np.ones(4))])[0]
    np.testing.assert_allclose(out_w.corners_px, plain.corners_px)  # wide gate: as without zoom
    for bad in ({"zoom": 1.0}, {"zoom_below_px": -1}):
        with pytest.raises(ConfigError, match="zoom"):
            CropRefineConfig(**bad)
    # unset, the model's own setting holds (its sidecar's inference.zoom_below_px); 0 is off
    import json

    side = Path(str(model) + ".json")
    side.write_text(json.dumps({**json.loads(side.read_text()), "inference": {"zoom_below_px": 40}}))
    own = CropRefiner(model, config=CropRefineConfig(max_shift_px=5))
    assert own.zoom_below_px == 40 and own.describe()["zoom_below_px"] == 40
    np.testing.assert_allclose(own.refine(img, [Detection([0, 0, 99, 99], 0.9, small, np.ones(4))])[0].corners_px,
                               out_s.corners_px)
    side.write_text(json.dumps({**json.loads(side.read_text()), "inference": {"zoom_below_px": "big"}}))
    with pytest.raises(InputError, match=r"c.onnx.json: inference.zoom_below_px must be a number >= 0"):
        CropRefiner(model)
    off = CropRefiner(model, config=CropRefineConfig(max_shift_px=5, zoom_below_px=0))
    np.testing.assert_allclose(off.refine(img, [Detection([0, 0, 99, 99], 0.9, small, np.ones(4))])[0].corners_px,
                               small + [[2.0, 1.0], [-3.0, 1.0], [-3.0, -2.0], [2.0, -2.0]], atol=0.5)


@pytest.mark.skipif(not DEFAULT_CROP_MODEL.is_file(), reason="no committed crop model")
def test_zoomed_refinement_is_the_refinement_of_the_enlarged_image():
    """The independent reference: OpenCV's resize of the whole image and the plain refiner
    on it, corners mapped back by the pixel-centre rule."""
    import cv2

    from tests.runtime.test_refine import SCENES, perturb, render_gate, true_corners

    T = next(iter(SCENES.values()))
    img = render_gate(T)
    c = perturb(true_corners(T), 0)
    det = Detection([0, 0, 10, 10], 0.9, c, np.ones(4))
    span = c[:, 0].max() - c[:, 0].min()
    got = CropRefiner(config=CropRefineConfig(zoom_below_px=span + 1)).refine(img, [det])[0]
    big = cv2.resize(img, None, fx=2, fy=2, interpolation=cv2.INTER_LINEAR)
    ref = CropRefiner().refine(big, [det.with_corners((c + 0.5) * 2 - 0.5, det.corner_quality)])[0]
    np.testing.assert_allclose(got.corners_px, (ref.corners_px + 0.5) / 2 - 0.5, atol=1e-4)
    np.testing.assert_allclose(got.corner_quality, ref.corner_quality, atol=1e-6)


@pytest.mark.parametrize("zoom", [2.0, 1.5])
def test_zoomed_corners_map_back_as_from_the_whole_enlarged_image(tmp_path, zoom):
    """The constant model (answer u, v = 10, 9 in a 16-px crop) on the whole image enlarged
    ``zoom`` x, by hand: centre (c + 0.5) z - 0.5, crop origin round() - 8, answer (mirrored
    for tr / br in x, br / bl in y: 15 - u), back (X + 0.5) / z - 0.5. The refiner enlarges
    only the part around the gate (from x 40, y 20 here: whole pixels of the enlarged image
    at 1.5x too), which must land on the same image points."""
    model = _constant_model(tmp_path / "c.onnx", 10.0, 9.0, 1.0, quality=0.7)
    ref = CropRefiner(model, config=CropRefineConfig(max_shift_px=8, zoom_below_px=40, zoom=zoom))
    img = np.zeros((100, 120, 3), np.uint8)
    c = np.array([[53.0, 33.0], [83.0, 33.0], [83.0, 63.0], [53.0, 63.0]])
    got = ref.refine(img, [Detection([0, 0, 99, 99], 0.9, c, np.ones(4))])[0].corners_px
    flip = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], bool)
    origin = np.round((c + 0.5) * zoom - 0.5) - 8
    answer = np.where(flip, 15 - np.array([10.0, 9.0]), np.array([10.0, 9.0]))
    np.testing.assert_allclose(got, (origin + answer + 0.5) / zoom - 0.5, atol=1e-9)
