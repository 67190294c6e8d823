"""Letterbox geometry and pixels against Ultralytics' own LetterBox / scale_boxes / scale_coords."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.runtime.letterbox import (boxes_to_original, letterbox, letterbox_params,
                                        points_to_original, to_input_tensor)

SHAPES_HW = [(480, 640), (240, 320), (300, 500), (640, 480), (97, 211), (1, 50), (224, 224),
             (1080, 1920), (33, 1000)]
INPUTS = [128, 192, 224, 640, (192, 256)]


@pytest.fixture(scope="module")
def ultra(yolo_offline_env):
    pytest.importorskip("torch")
    from ultralytics.data.augment import LetterBox
    from ultralytics.utils import ops

    return LetterBox, ops


@pytest.mark.parametrize("shape_hw", SHAPES_HW)
@pytest.mark.parametrize("imgsz", INPUTS)
def test_pixels_identical_to_ultralytics(ultra, shape_hw, imgsz):
    LetterBox, _ = ultra
    rng = np.random.default_rng(sum(shape_hw))
    img = rng.integers(0, 256, (*shape_hw, 3), dtype=np.uint8)
    ref = LetterBox(imgsz, auto=False)(image=img)
    ours, p = letterbox(img, imgsz)
    assert ours.shape == ref.shape
    np.testing.assert_array_equal(ours, ref)
    # padding is exactly the complement of the resized image
    H, W = p.input_hw
    assert p.left + p.new_wh[0] + p.right == W and p.top + p.new_wh[1] + p.bottom == H


@pytest.mark.parametrize("shape_hw", SHAPES_HW)
@pytest.mark.parametrize("imgsz", INPUTS)
def test_inverse_mapping_matches_ultralytics(ultra, shape_hw, imgsz):
    _, ops = ultra
    import torch

    p = letterbox_params(shape_hw, imgsz)
    H, W = p.input_hw
    rng = np.random.default_rng(7)
    xy = rng.uniform(-10, max(H, W) + 10, (20, 2))
    boxes = np.concatenate([xy, xy + rng.uniform(1, 60, (20, 2))], 1)
    ref_b = ops.scale_boxes((H, W), torch.tensor(boxes, dtype=torch.float64), shape_hw).numpy()
    np.testing.assert_allclose(boxes_to_original(boxes, p), ref_b, atol=1e-9)
    kpts = np.concatenate([rng.uniform(-10, max(H, W) + 10, (20, 4, 2)), np.ones((20, 4, 1))], -1)
    ref_k = ops.scale_coords((H, W), torch.tensor(kpts, dtype=torch.float64), shape_hw).numpy()
    np.testing.assert_allclose(points_to_original(kpts[..., :2], p), ref_k[..., :2], atol=1e-9)


def test_hand_case_640x480_into_224():
    p = letterbox_params((480, 640), 224)
    # r = 0.35: 224 x 168, 56 px of vertical padding split 28 / 28
    assert p.new_wh == (224, 168) and (p.top, p.bottom, p.left, p.right) == (28, 28, 0, 0)
    pt = points_to_original(np.array([[112.0, 112.0]]), p)
    np.testing.assert_allclose(pt, [[320.0, 240.0]])  # the input centre is the image centre
    # a point outside the image is clipped to [0, w] x [0, h], like Ultralytics
    np.testing.assert_allclose(points_to_original(np.array([[-5.0, 0.0]]), p), [[0.0, 0.0]])
    np.testing.assert_allclose(points_to_original(np.array([[-5.0, 0.0]]), p, clip=False),
                               [[-5 / 0.35, -28 / 0.35]])


def test_input_tensor_layout():
    img = np.zeros((2, 3, 3), np.uint8)
    img[..., 0] = 255  # blue in BGR
    x = to_input_tensor(img)
    assert x.shape == (1, 3, 2, 3) and x.dtype == np.float32
    assert x[0, 2].max() == 1.0 and x[0, 0].max() == 0.0  # RGB: blue is channel 2


def test_bad_input():
    with pytest.raises(ValueError):
        letterbox(np.zeros((10, 10), np.uint8), 64)
    with pytest.raises(ValueError):
        letterbox_params((0, 10), 64)
