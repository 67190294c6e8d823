"""Model-assisted labelling (gatepose.labelling.model_assisted, cli label model)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gatepose.cli.main import main
from gatepose.containers import Detection
from gatepose.dataset.labels import read_labels
from gatepose.labelling.model_assisted import detections_to_labels, label_flight_with_model
from tests.runtime.test_refine import SCENES, TOL_PX, perturb, render_gate, true_corners

NAME = "flight-01a-ellipse"


class FakeDetector:
    """Returns the true corners perturbed by up to 3 px (the network's typical error)."""

    def __init__(self, gt):
        self.gt = gt
        self.calls = 0

    def detect(self, image):
        self.calls += 1
        c = perturb(self.gt, seed=self.calls, max_px=3.0)
        box = np.r_[c.min(0) - 5, c.max(0) + 5]
        return [Detection(box, 0.9, c, np.array([0.9, 0.9, 0.9, 0.2]))]


@pytest.fixture(scope="module")
def scene():
    T = SCENES["close-rolled"]
    return render_gate(T, seed=5), true_corners(T)


def _flight(tmp_path, img, n=2):
    cam_dir = tmp_path / NAME / f"camera_{NAME}"
    cam_dir.mkdir(parents=True)
    for i in range(n):
        cv2.imwrite(str(cam_dir / f"image_{i:05d}.png"), img)  # PNG: lossless, so corners stay exact
    return tmp_path / NAME


def test_refined_labels_match_truth(tmp_path, scene):
    img, gt = scene
    d = _flight(tmp_path, img)
    det = FakeDetector(gt)
    res = label_flight_with_model(d, detector=det, refine="edge")
    assert res.n_written == 2 and res.n_gates == 2 and res.n_corners_refined == 8
    labels = read_labels(d / f"labels_{NAME}" / "image_00000.txt")
    assert len(labels) == 1
    # Label files store 6 decimals of the normalised coordinate (<= 0.0005 px here).
    err = np.linalg.norm(labels[0].corners_px - gt, axis=1)
    assert err.max() < TOL_PX["close-rolled"], err
    assert labels[0].visibility.tolist() == [2, 2, 2, 1]
    # Without refinement the labels keep the detector's (perturbed) corners.
    out2 = tmp_path / "plain"
    label_flight_with_model(d, detector=FakeDetector(gt), refine="none", out_dir=out2)
    lab2 = read_labels(out2 / "image_00000.txt")[0]
    np.testing.assert_allclose(lab2.corners_px, perturb(gt, seed=1, max_px=3.0), atol=1e-3)


def test_resumable_keeps_existing(tmp_path, scene):
    img, gt = scene
    d = _flight(tmp_path, img)
    det = FakeDetector(gt)
    label_flight_with_model(d, detector=det, refine="none")
    assert det.calls == 2
    res = label_flight_with_model(d, detector=det, refine="none")
    assert det.calls == 2 and res.n_skipped_existing == 2 and res.n_written == 0
    res = label_flight_with_model(d, detector=det, refine="none", overwrite=True)
    assert det.calls == 4 and res.n_written == 2


def test_detections_to_labels_visibility_and_clipping():
    c = np.array([[-5.0, 10.0], [100.0, 10.0], [100.0, 90.0], [10.0, 90.0]])
    det = Detection(np.array([-10.0, 0.0, 120.0, 100.0]), 0.8, c, np.array([0.9, 0.9, 0.3, 0.9]))
    (lab,) = detections_to_labels([det], 640, 480)
    assert lab.visibility.tolist() == [0, 2, 1, 2]
    np.testing.assert_array_equal(lab.corners_px[0], [0, 0])
    np.testing.assert_allclose(lab.box_xywh, [60.0, 50.0, 120.0, 100.0])
    empty = Detection(np.array([700.0, 0, 800, 10]), 0.8, c, np.ones(4))
    assert detections_to_labels([empty], 640, 480) == []


def test_cli_errors(tmp_path, capsys, scene):
    img, _ = scene
    d = _flight(tmp_path, img, n=1)
    rc = main(["label", "model", str(d), "--model", str(tmp_path / "missing.onnx")])
    assert rc == 2
    assert "missing.onnx" in capsys.readouterr().err
    rc = main(["label", "model", str(tmp_path / "nope"), "--model", "x.onnx"])
    assert rc == 2
