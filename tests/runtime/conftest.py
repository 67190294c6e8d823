"""Fixtures for runtime tests: the tiny 4-corner pose model and images with gates.

``tests/data/tiny-pose.pt`` / ``tiny-pose.onnx`` (+ ``tiny-pose.onnx.json`` sidecar) are
built by ``tests/data/make_tiny_model.py`` (input 128x128, kpt_shape [4, 3], class
``gate``). They are not accurate, just deterministic, and detect the drawn gates.

Fixtures (other test folders can import them with
``from tests.runtime.conftest import *`` in their own conftest, or use the helpers):

- ``tiny_pt``, ``tiny_onnx``: paths of the committed model files.
- ``tiny_imgsz``: the model's input size (128).
- ``gate_images``: list of (h, w, 3) uint8 BGR images with one drawn gate each, at
  320x240, 640x480 and an odd 500x300 shape (letterbox rounding), deterministic.
- ``gate_images_truth``: per image (box_xywh (4,), corners_px (4, 2)) of the drawn gate.
- ``tiny_detector``: a ``GateDetector`` on ``tiny_onnx`` (ONNX Runtime, 1 thread).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1] / "data"
TINY_PT = DATA / "tiny-pose.pt"
TINY_ONNX = DATA / "tiny-pose.onnx"
TINY_IMGSZ = 128
IMAGE_SHAPES_WH = ((320, 240), (640, 480), (500, 300), (320, 240), (240, 320))


def make_gate_images(seed: int = 1, shapes_wh=IMAGE_SHAPES_WH):
    """Images with one drawn gate each and their truth: (images, [(box_xywh, corners_px)])."""
    from tests.data.make_tiny_model import draw_gate_image

    rng = np.random.default_rng(seed)
    images, truth = [], []
    for w, h in shapes_wh:
        img, box, corners = draw_gate_image(rng, width=w, height=h)
        images.append(img)
        truth.append((box, corners))
    return images, truth


@pytest.fixture(scope="session")
def tiny_pt() -> Path:
    return TINY_PT


@pytest.fixture(scope="session")
def tiny_onnx() -> Path:
    return TINY_ONNX


@pytest.fixture(scope="session")
def tiny_imgsz() -> int:
    return TINY_IMGSZ


@pytest.fixture(scope="session")
def _gate_images_and_truth():
    return make_gate_images()


@pytest.fixture(scope="session")
def gate_images(_gate_images_and_truth):
    return [im.copy() for im in _gate_images_and_truth[0]]


@pytest.fixture(scope="session")
def gate_images_truth(_gate_images_and_truth):
    return _gate_images_and_truth[1]


@pytest.fixture(scope="session")
def tiny_detector(tiny_onnx):
    from gatepose.runtime.detector import GateDetector

    return GateDetector(tiny_onnx, threads=1)


@pytest.fixture(scope="session")
def yolo_offline_env(tmp_path_factory):
    """Ultralytics with a private config dir and font (no network); returns the dir."""
    from gatepose.train.offline import prepare_offline

    return prepare_offline(tmp_path_factory.mktemp("yolo_config"))
