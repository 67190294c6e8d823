"""OKS mAP: equal to Ultralytics' own functions, within 0.5 points of pycocotools."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.containers import Detection, GateLabel
from gatepose.evaluation.oks import (box_iou_matrix, corner_errors, evaluate_boxes,
                                     evaluate_keypoints, evaluate_with_pycocotools, oks_matrix)


def _synthetic(seed=0, n_images=150, noise_px=(0.5, 6.0), p_miss=0.1, p_fp=0.15):
    """Realistic predictions: jittered GT corners, misses, false positives, noisy scores."""
    rng = np.random.default_rng(seed)
    gts, preds = [], []
    for _ in range(n_images):
        g_img, p_img = [], []
        for _ in range(rng.integers(0, 4)):
            s = rng.uniform(30, 220)
            cx, cy = rng.uniform(s / 2, 640 - s / 2), rng.uniform(s / 2, 480 - s / 2)
            c = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * s / 2 * \
                rng.uniform(0.7, 1.0, (4, 1)) + [cx, cy]
            vis = np.where(rng.random(4) < 0.08, 0, 2)
            vis[rng.integers(4)] = 2  # at least one labelled corner
            c_lab = np.where(vis[:, None] > 0, c, 0.0)
            lo, hi = c.min(0) - 0.15 * s, c.max(0) + 0.15 * s
            g_img.append(GateLabel(np.r_[(lo + hi) / 2, hi - lo], c_lab, vis))
            if rng.random() < p_miss:
                continue
            sd = rng.uniform(*noise_px)
            pc = c + rng.normal(0, sd, (4, 2))
            score = float(np.clip(0.95 - 0.06 * sd + rng.normal(0, 0.05), 0.01, 1))
            p_img.append(Detection(np.r_[lo, hi] + rng.normal(0, sd, 4), score, pc,
                                   np.full(4, 0.9)))
        while rng.random() < p_fp:
            s = rng.uniform(20, 150)
            xy = rng.uniform([0, 0], [640 - s, 480 - s])
            pc = xy + rng.uniform(0, s, (4, 2))
            p_img.append(Detection(np.r_[xy, xy + s], float(rng.uniform(0.01, 0.6)), pc,
                                   np.full(4, 0.5)))
        gts.append(g_img)
        preds.append(p_img)
    return preds, gts


def _ultralytics_reference(preds, gts, sigmas, kind="oks"):
    """mAP through Ultralytics' own kpt_iou / box_iou, match_predictions and ap_per_class."""
    torch = pytest.importorskip("torch")
    from ultralytics.models.yolo.detect.val import DetectionValidator
    from ultralytics.utils.metrics import ap_per_class, box_iou, kpt_iou

    v = DetectionValidator.__new__(DetectionValidator)
    v.iouv = torch.linspace(0.5, 0.95, 10)
    tps, confs, n_gt = [], [], 0
    for p_img, g_img in zip(preds, gts):
        n_gt += len(g_img)
        if not p_img:
            continue
        p_img = sorted(p_img, key=lambda d: -d.score)
        conf = np.array([d.score for d in p_img])
        if g_img:
            gb = torch.tensor(np.array([g.box_xyxy for g in g_img]))
            if kind == "oks":
                gk = torch.tensor(np.array([np.column_stack([g.corners_px, g.visibility])
                                            for g in g_img]))
                pk = torch.tensor(np.array([d.corners_px for d in p_img]))
                area = (gb[:, 2] - gb[:, 0]) * (gb[:, 3] - gb[:, 1]) * 0.53
                sim = kpt_iou(gk, pk, sigma=list(sigmas), area=area)
            else:
                sim = box_iou(gb, torch.tensor(np.array([d.box_xyxy for d in p_img])))
            tp = v.match_predictions(torch.zeros(len(p_img)), torch.zeros(len(g_img)), sim).numpy()
        else:
            tp = np.zeros((len(p_img), 10), bool)
        tps.append(tp)
        confs.append(conf)
    tp, conf = np.concatenate(tps), np.concatenate(confs)
    out = ap_per_class(tp, conf, np.zeros(len(conf)), np.zeros(n_gt))
    ap = out[5][0]
    return ap.mean(), ap[0]


@pytest.mark.parametrize("sigma", [0.025, 0.05, 0.25])
def test_matches_ultralytics(sigma):
    preds, gts = _synthetic(seed=1)
    r = evaluate_keypoints(preds, gts, sigma)
    ref = _ultralytics_reference(preds, gts, [sigma] * 4)
    assert r.map50_95 == pytest.approx(ref[0], abs=1e-9)
    assert r.map50 == pytest.approx(ref[1], abs=1e-9)
    assert 0.02 < r.map50_95 < 0.98  # the data exercise the metric (not all 0 or 1)


def test_box_map_matches_ultralytics():
    preds, gts = _synthetic(seed=2)
    r = evaluate_boxes(preds, gts)
    ref = _ultralytics_reference(preds, gts, None, kind="box")
    assert r.map50_95 == pytest.approx(ref[0], abs=1e-9)
    assert r.map50 == pytest.approx(ref[1], abs=1e-9)


@pytest.mark.parametrize("seed,sigma", [(3, 0.025), (4, 0.05), (5, 0.25), (6, 0.025)])
def test_agrees_with_pycocotools(seed, sigma):
    pytest.importorskip("pycocotools")
    preds, gts = _synthetic(seed=seed)
    ours = evaluate_keypoints(preds, gts, sigma)
    coco = evaluate_with_pycocotools(preds, gts, sigma)
    assert abs(ours.map50_95 - coco.map50_95) * 100 < 0.5, (ours.map50_95, coco.map50_95)
    assert abs(ours.map50 - coco.map50) * 100 < 0.5, (ours.map50, coco.map50)
    assert 0.02 < coco.map50_95 < 0.98


def test_oks_hand_computed():
    gt = np.array([[[0, 0], [10, 0], [10, 10], [0, 10]]], float)
    vis = np.array([[2, 2, 2, 0]])
    area = np.array([100.0 * 0.53])
    pred = gt.copy()
    pred[0, 0] += [3, 4]  # 5 px off on corner 0; corner 3 unlabelled (ignored)
    pred[0, 3] += [50, 50]
    s = 0.1
    expect = (np.exp(-25 / (2 * (2 * s) ** 2 * area[0])) + 2) / 3
    assert oks_matrix(gt, vis, area, pred, s)[0, 0] == pytest.approx(expect, rel=1e-6)


def test_perfect_and_empty():
    preds, gts = _synthetic(seed=7, p_miss=0, p_fp=0, noise_px=(0, 0))
    # Ultralytics' AP integrates to 0.995 for a perfect curve (its trapezoid sentinels).
    assert evaluate_keypoints(preds, gts, 0.025).map50_95 == pytest.approx(0.995, abs=1e-9)
    empty = evaluate_keypoints([[] for _ in gts], gts, 0.025)
    assert empty.map50_95 == 0 and empty.n_pred == 0
    with pytest.raises(ValueError):
        evaluate_keypoints(preds, gts, [0.1, 0.1])
    with pytest.raises(ValueError):
        evaluate_keypoints(preds[:-1], gts, 0.1)


def test_box_iou_and_corner_errors():
    a = np.array([[0, 0, 10, 10]], float)
    b = np.array([[5, 0, 15, 10], [20, 20, 30, 30]], float)
    np.testing.assert_allclose(box_iou_matrix(a, b)[0], [50 / 150, 0], atol=1e-6)
    g = GateLabel([5, 5, 10, 10], [[1, 1], [9, 1], [9, 9], [1, 9]], [2, 2, 2, 0])
    d = Detection([0, 0, 10, 10], 0.9, [[1, 2], [9, 1], [12, 13], [0, 0]], np.ones(4))
    ce = corner_errors([[d]], [[g]])
    np.testing.assert_allclose(ce["errors_px"], [1, 0, 5])
    assert ce["n_matched"] == 1 and ce["median_px"] == pytest.approx(1.0)
