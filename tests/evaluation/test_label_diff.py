"""Machine labels against corrected labels: the counts a reviewer works through (hand-built case)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from gatepose.containers import GateLabel
from gatepose.dataset.labels import write_labels
from gatepose.errors import InputError
from gatepose.boxes import match_boxes as match_gates
from gatepose.evaluation.label_diff import compare_labels

W, H = 200, 100


def gate(x0: float, y0: float, s: float = 40.0, move: dict | None = None, vis=(2, 2, 2, 2)) -> GateLabel:
    c = np.array([[x0, y0], [x0 + s, y0], [x0 + s, y0 + s], [x0, y0 + s]], float)
    for k, d in (move or {}).items():
        c[k] += d
    m = 0.2 * s
    box = np.array([x0 - m + (s + 2 * m) / 2, y0 - m + (s + 2 * m) / 2, s + 2 * m, s + 2 * m])
    v = np.array(vis)
    c[v == 0] = 0.0
    return GateLabel(box_xywh=box, corners_px=c, visibility=v)


def dataset(root: Path, truth: dict[str, list[GateLabel]]) -> Path:
    for split in ("val",):
        (root / "images" / split).mkdir(parents=True)
        (root / "labels" / split).mkdir(parents=True)
    for stem, gates in truth.items():
        cv2.imwrite(str(root / "images" / "val" / f"{stem}.png"), np.zeros((H, W, 3), np.uint8))
        write_labels(root / "labels" / "val" / f"{stem}.txt", gates, W, H)
    y = root / "data.yaml"
    y.write_text(f"path: {root}\ntrain: images/val\nval: images/val\nkpt_shape: [4, 3]\nnames: {{0: gate}}\n")
    return y


def test_counts_of_a_hand_built_case(tmp_path):
    truth = {"a": [gate(20, 20), gate(120, 30)], "b": [gate(30, 30)], "c": []}
    machine = {
        # a: gate 1 exact (ok), gate 2 with two corners 4 and 5 px off (fix, 2 corners)
        "a": [gate(20.5, 20), gate(120, 30, move={1: (4.0, 0.0), 2: (0.0, -5.0)})],
        # b: the true gate missed (add), a gate where there is none (delete)
        "b": [gate(140, 40)],
        # c: a false gate (delete)
        "c": [gate(50, 20)],
    }
    y = dataset(tmp_path / "truth", truth)
    mdir = tmp_path / "machine" / "labels"
    mdir.mkdir(parents=True)
    for stem, gates in machine.items():
        write_labels(mdir / f"{stem}.txt", gates, W, H)
    review = tmp_path / "review.csv"
    # most doubtful first: the false gate of c, then a's good gate, then a's bad one, then b's
    review.write_text("rank,image,gate\n1,c.png,0\n2,a.png,0\n3,a.png,1\n4,b.png,0\n")
    d = compare_labels(tmp_path / "machine", y, tol_px=3.0, review_csv=review, ks=(1, 2, 3, 4))
    assert (d.n_images, d.n_truth, d.n_machine) == (3, 3, 4)
    assert (d.ok, d.fix, d.add, d.delete, d.n_corners_to_move) == (1, 1, 1, 2, 2)
    assert d.corrections == 4
    assert d.review_found == {1: 1, 2: 1, 3: 2, 4: 3}
    # corner errors of the matched gates: 0.5 x4 and 0, 4, 5, 0
    assert d.corner_median_px == pytest.approx(0.5)


def test_a_corner_labelled_on_one_side_only_is_a_fix(tmp_path):
    y = dataset(tmp_path / "t", {"a": [gate(20, 20, vis=(2, 2, 2, 0))]})
    (tmp_path / "m").mkdir()
    write_labels(tmp_path / "m" / "a.txt", [gate(20, 20)], W, H)
    d = compare_labels(tmp_path / "m", y)
    assert (d.ok, d.fix, d.n_corners_to_move) == (0, 1, 1)


def test_matching_is_one_to_one_best_first():
    t = np.array([[0, 0, 10, 10], [20, 0, 30, 10]], float)
    m = np.array([[1, 0, 11, 10], [0, 0, 10, 10], [50, 50, 60, 60]], float)
    assert match_gates(m, t).tolist() == [-1, 0, -1]


def test_missing_folder_is_an_input_error(tmp_path):
    y = dataset(tmp_path / "t", {"a": []})
    with pytest.raises(InputError, match="machine label folder not found"):
        compare_labels(tmp_path / "nope", y)
