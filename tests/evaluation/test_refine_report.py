"""The refinement report (gatepose.evaluation.refine_report) on a tiny rendered flight."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gatepose.containers import GateLabel
from gatepose.dataset.labels import write_labels
from gatepose.dataset.tii import FlightLayout, read_flight
from gatepose.errors import InputError
from gatepose.evaluation.refine_report import (NoisyLabelDetector, RefineReportOptions, evaluate_refinement,
                                               find_test_flights)
from tests.factories import make_flight_dir
from tests.runtime.test_refine import SCENES, render_gate, true_corners


@pytest.fixture(scope="module")
def flight_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("bench")
    d = make_flight_dir(root, name="flight-06a-ellipse", n_frames=4, with_images=True)
    fl = read_flight(d, read_labels=False)
    layout = FlightLayout.from_dir(d)
    layout.labels_dir.mkdir(exist_ok=True)
    for k, path in enumerate(fl.image_paths):
        T = SCENES["close-rolled" if k % 2 else "near-border-curved"]
        gt = true_corners(T)
        cv2.imwrite(str(path), render_gate(T, seed=k), [cv2.IMWRITE_JPEG_QUALITY, 98])
        box = np.r_[(gt.min(0) + gt.max(0)) / 2, gt.max(0) - gt.min(0)]  # tight: a strict OKS scale
        write_labels(layout.label_path(path), [GateLabel(box, gt, np.full(4, 2))])
    return d


def test_refinement_improves_the_table(flight_dir):
    rep = evaluate_refinement([flight_dir], options=RefineReportOptions(noise_px=3.0, map_errors=False))
    none, edge = rep.rows
    assert (none.refine, edge.refine) == ("none", "edge")
    assert none.n_images == edge.n_images == 4 and none.n_gt == 4
    assert 2.0 < none.corner_median_px < 4.5           # the stand-in's 3 px median
    assert edge.corner_median_px < 0.3                  # JPEG q98 of the ray-cast scenes
    # OKS at sigma 0.025 (object scale ~ the gate box): 3 px costs points, 0.2 px none.
    assert none.map50_95_s0025 < 80 and edge.map50_95_s0025 > 99
    assert edge.refined_frac == 1.0 and np.isfinite(edge.ms_per_gate)
    md = rep.to_markdown()
    assert "flight-06a-ellipse" in md and "labels + noise 3 px" in md


def test_noisy_detector_is_deterministic(flight_dir):
    fl = read_flight(flight_dir, read_labels=True)
    det = NoisyLabelDetector(fl.image_paths, fl.labels, 3.0, seed=1)
    img = cv2.imread(str(fl.image_paths[1]))
    a, b = det.detect(img), det.detect(img)
    np.testing.assert_array_equal(a[0].corners_px, b[0].corners_px)
    err = np.linalg.norm(a[0].corners_px - fl.labels[1][0].corners_px, axis=1)
    assert 0 < err.max() < 15
    assert det.detect(np.zeros((480, 640, 3), np.uint8)) == []  # an unknown image


def test_find_test_flights_and_errors(flight_dir, tmp_path):
    assert find_test_flights(flight_dir.parent) == [flight_dir]
    assert find_test_flights(flight_dir.parent, ("flight-09",)) == []
    with pytest.raises(InputError):
        find_test_flights(tmp_path / "missing")
    with pytest.raises(InputError):
        evaluate_refinement([flight_dir])  # neither a model nor noise


def test_outside_corners_completed_from_the_mocap_projection():
    from gatepose.evaluation.refine_report import _complete

    true = np.array([[-20.0, 100.0], [100.0, 100.0], [100.0, 220.0], [-20.0, 220.0]])
    lab = GateLabel(np.array([40.0, 160.0, 120.0, 120.0]), np.where([[0], [1], [1], [0]], true, 0.0),
                    np.array([0, 2, 2, 0]))
    proj = np.stack([true + 7.0, true + 300.0])  # gate 0 matches, off by a shift of 7 px
    np.testing.assert_allclose(_complete(lab, proj), true)
    far = np.stack([true + 300.0])
    np.testing.assert_array_equal(_complete(lab, far), lab.corners_px)  # no match: unchanged
