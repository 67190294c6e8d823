"""OKS mAP of gate-corner predictions, exactly as Ultralytics' PoseValidator computes it.

Definitions (Ultralytics 8.4 ``PoseValidator`` / ``ultralytics.utils.metrics``):

- OKS between a ground-truth gate and a prediction, over the GT's labelled corners
  (v > 0): ``mean_i exp(-d_i^2 / (2 * (2 sigma_i)^2 * (area + eps)))`` with ``d_i`` the
  pixel distance and ``area = box_w * box_h * 0.53`` of the GT box (the 0.53 follows
  xtcocotools; COCO itself uses the segmentation area). A GT without labelled corners
  gets OKS 0 with everything (it counts as a miss).
- Matching at each threshold t in 0.50:0.95:0.05: predictions in descending score
  order, each takes the unclaimed GT with the highest OKS, a true positive if >= t.
- AP: precision/recall over the score-sorted predictions of all images, precision
  envelope, 101-point interpolation integrated with the trapezoid rule
  (``compute_ap``). mAP50-95 = mean over the 10 thresholds; mAP50 = the first.

``evaluate_with_pycocotools`` runs COCOeval ('keypoints') on the same data with the same
sigmas and GT area (box area * 0.53) as an independent cross-check; it differs only in
COCO's AP sampling (101 recall points averaged, not integrated) and its 'maxDets'.
All coordinates are original-image pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from gatepose.boxes import box_iou_matrix  # noqa: F401  (re-exported: scoring uses it)

from gatepose.errors import MissingDependencyError
from gatepose.gate import CORNER_NAMES

__all__ = ["OKSResult", "oks_matrix", "box_iou_matrix", "evaluate_keypoints", "evaluate_boxes",
           "evaluate_with_pycocotools", "corner_errors", "THRESHOLDS", "AREA_SCALE"]

THRESHOLDS = np.linspace(0.5, 0.95, 10)
AREA_SCALE = 0.53  # Ultralytics / xtcocotools: box area * 0.53 as the OKS object scale
_AP_X = np.linspace(0, 1, 101)


@dataclass
class OKSResult:
    """mAP over thresholds 0.50:0.95:0.05 (fractions in [0, 1]).

    ``ap`` (10,) AP per threshold; ``kind`` 'oks' (keypoints) or 'box' (IoU).
    """

    map50_95: float
    map50: float
    ap: np.ndarray
    n_images: int
    n_gt: int
    n_pred: int
    kind: str = "oks"
    sigmas: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"map50_95": self.map50_95, "map50": self.map50, "ap": self.ap.tolist(),
                "n_images": self.n_images, "n_gt": self.n_gt, "n_pred": self.n_pred,
                "kind": self.kind, "sigmas": self.sigmas}

    def summary(self) -> str:
        return (f"{self.kind} mAP50-95 {100 * self.map50_95:.2f}  mAP50 {100 * self.map50:.2f}  "
                f"({self.n_images} images, {self.n_gt} gates, {self.n_pred} predictions)")


def _sigmas(sigmas) -> np.ndarray:
    s = np.asarray(sigmas, dtype=float).ravel()
    if s.size == 1:
        s = np.repeat(s, 4)
    if s.size != 4 or not np.all(s > 0):
        raise ValueError(f"sigmas must be 4 positive values (or one), got {sigmas}")
    return s


def _get(obj: Any, name: str):
    return obj[name] if isinstance(obj, dict) else getattr(obj, name)


def _pred_arrays(preds: Sequence) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(scores (M,), corners (M, 4, 2), boxes (M, 4) xyxy or NaN) from Detections/dicts."""
    m = len(preds)
    scores = np.array([float(_get(p, "score")) for p in preds], dtype=float)
    corners = np.array([np.asarray(_get(p, "corners_px"), float) for p in preds]).reshape(m, 4, 2)
    boxes = np.full((m, 4), np.nan)
    for j, p in enumerate(preds):
        try:
            b = _get(p, "box_xyxy")
        except (KeyError, AttributeError):
            b = None
        if b is not None:
            boxes[j] = np.asarray(b, float)
    return scores, corners, boxes


def _gt_arrays(gts: Sequence) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(corners (N, 4, 2), visibility (N, 4), boxes (N, 4) xyxy) from GateLabels/dicts."""
    n = len(gts)
    corners = np.array([np.asarray(_get(g, "corners_px"), float) for g in gts]).reshape(n, 4, 2)
    vis = np.array([np.asarray(_get(g, "visibility"), float) for g in gts]).reshape(n, 4)
    boxes = np.zeros((n, 4))
    for i, g in enumerate(gts):
        if isinstance(g, dict) and "box_xyxy" in g:
            boxes[i] = np.asarray(g["box_xyxy"], float)
        elif isinstance(g, dict):
            cx, cy, w, h = np.asarray(g["box_xywh"], float)
            boxes[i] = [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]
        else:
            boxes[i] = g.box_xyxy
    return corners, vis, boxes


def oks_matrix(gt_corners: np.ndarray, gt_vis: np.ndarray, gt_area: np.ndarray,
               pred_corners: np.ndarray, sigmas, eps: float = 1e-7) -> np.ndarray:
    """OKS (N, M) between N GT gates (corners (N, 4, 2) px, visibility (N, 4), area (N,)
    px^2 = box area * 0.53) and M predictions (corners (M, 4, 2) px); Ultralytics' kpt_iou."""
    s = _sigmas(sigmas)
    d2 = ((gt_corners[:, None] - pred_corners[None]) ** 2).sum(-1)  # (N, M, 4)
    e = d2 / ((2 * s) ** 2 * (gt_area[:, None, None] + eps) * 2)
    mask = (gt_vis != 0)[:, None, :]
    return (np.exp(-e) * mask).sum(-1) / (mask.sum(-1) + eps)


def _match(sim: np.ndarray) -> np.ndarray:
    """Correct (M, 10) for predictions (columns of sim (N, M), in descending score order)."""
    n, m = sim.shape
    correct = np.zeros((m, len(THRESHOLDS)), dtype=bool)
    if n == 0 or m == 0:
        return correct
    matched = np.zeros((n, len(THRESHOLDS)), dtype=bool)
    cols = range(len(THRESHOLDS))
    for j in np.flatnonzero((sim >= THRESHOLDS.min()).any(0)):
        avail = np.where(matched, 0.0, sim[:, j, None])
        k = avail.argmax(0)
        correct[j] = avail[k, cols] >= THRESHOLDS
        matched[k, cols] |= correct[j]
    return correct


def _compute_ap(recall: np.ndarray, precision: np.ndarray) -> float:
    mrec = np.concatenate(([0.0], recall, [recall[-1] if len(recall) else 1.0], [1.0]))
    mpre = np.concatenate(([1.0], precision, [0.0], [0.0]))
    mpre = np.flip(np.maximum.accumulate(np.flip(mpre)))
    return float(np.trapezoid(np.interp(_AP_X, mrec, mpre), _AP_X))


def _ap_from(tp: np.ndarray, conf: np.ndarray, n_gt: int) -> np.ndarray:
    ap = np.zeros(len(THRESHOLDS))
    if n_gt == 0 or len(conf) == 0:
        return ap
    order = np.argsort(-conf, kind="stable")
    tp = tp[order].astype(float)
    tpc = tp.cumsum(0)
    fpc = (1 - tp).cumsum(0)
    recall = tpc / (n_gt + 1e-16)
    precision = tpc / (tpc + fpc)
    for t in range(len(THRESHOLDS)):
        ap[t] = _compute_ap(recall[:, t], precision[:, t])
    return ap


def _evaluate(pred_per_image, gt_per_image, sim_fn, kind: str, sigmas=()) -> OKSResult:
    if len(pred_per_image) != len(gt_per_image):
        raise ValueError(f"{len(pred_per_image)} prediction lists for {len(gt_per_image)} images")
    tps, confs, n_gt, n_pred = [], [], 0, 0
    for preds, gts in zip(pred_per_image, gt_per_image):
        n_gt += len(gts)
        n_pred += len(preds)
        if not len(preds):
            continue
        scores, pc, pb = _pred_arrays(preds)
        order = np.argsort(-scores, kind="stable")  # matching goes in score order
        scores, pc, pb = scores[order], pc[order], pb[order]
        if len(gts):
            gc, gv, gb = _gt_arrays(gts)
            correct = _match(sim_fn(gc, gv, gb, pc, pb))
        else:
            correct = np.zeros((len(preds), len(THRESHOLDS)), dtype=bool)
        tps.append(correct)
        confs.append(scores)
    tp = np.concatenate(tps) if tps else np.zeros((0, len(THRESHOLDS)), bool)
    conf = np.concatenate(confs) if confs else np.zeros(0)
    ap = _ap_from(tp, conf, n_gt)
    return OKSResult(float(ap.mean()), float(ap[0]), ap, len(gt_per_image), n_gt, n_pred, kind,
                     [float(s) for s in sigmas])


def evaluate_keypoints(pred_per_image: Sequence[Sequence], gt_per_image: Sequence[Sequence],
                       sigmas=0.025) -> OKSResult:
    """Pose (OKS) mAP50-95 / mAP50 as Ultralytics computes it.

    Args:
        pred_per_image: per image, the predictions: ``Detection`` objects or dicts with
            ``score`` and ``corners_px`` (4, 2) px (tl, tr, br, bl).
        gt_per_image: per image, the ground truth: ``GateLabel`` objects or dicts with
            ``corners_px`` (4, 2), ``visibility`` (4,) and ``box_xywh`` or ``box_xyxy``.
        sigmas: OKS sigma per corner (4,) or one for all.
    """
    s = _sigmas(sigmas)

    def sim(gc, gv, gb, pc, pb):
        area = (gb[:, 2] - gb[:, 0]) * (gb[:, 3] - gb[:, 1]) * AREA_SCALE
        return oks_matrix(gc, gv, area, pc, s)

    return _evaluate(pred_per_image, gt_per_image, sim, "oks", s)


def evaluate_boxes(pred_per_image: Sequence[Sequence], gt_per_image: Sequence[Sequence]) -> OKSResult:
    """Box (IoU) mAP50-95 / mAP50 as Ultralytics computes it (predictions need ``box_xyxy``)."""
    def sim(gc, gv, gb, pc, pb):
        if np.isnan(pb).any():
            raise ValueError("evaluate_boxes: every prediction needs box_xyxy")
        return box_iou_matrix(gb, pb)

    return _evaluate(pred_per_image, gt_per_image, sim, "box")


def evaluate_with_pycocotools(pred_per_image: Sequence[Sequence], gt_per_image: Sequence[Sequence],
                              sigmas=0.025, max_dets: int = 100) -> OKSResult:
    """The same OKS mAP through pycocotools' COCOeval ('keypoints'), for cross-checking.

    COCO ground truth: bbox from the GT box, ``area = box area * 0.53`` (as Ultralytics),
    ``iscrowd 0``, ``num_keypoints`` = labelled corners (COCO ignores GTs with none);
    detections: keypoints with v = 1 and their score. ``max_dets`` per image.
    """
    try:
        from pycocotools.coco import COCO
        from pycocotools.cocoeval import COCOeval
    except ImportError as e:
        raise MissingDependencyError("pycocotools is needed: pip install 'gatepose[eval]'") from e
    import contextlib
    import io

    s = _sigmas(sigmas)
    images, anns, dets = [], [], []
    for img_id, (preds, gts) in enumerate(zip(pred_per_image, gt_per_image), start=1):
        images.append({"id": img_id, "width": 640, "height": 480, "file_name": f"{img_id}.jpg"})
        if len(gts):
            gc, gv, gb = _gt_arrays(gts)
            for c, v, b in zip(gc, gv, gb):
                w, h = b[2] - b[0], b[3] - b[1]
                kp = np.column_stack([c, v]).ravel()
                anns.append({"id": len(anns) + 1, "image_id": img_id, "category_id": 1,
                             "bbox": [float(b[0]), float(b[1]), float(w), float(h)],
                             "area": float(w * h * AREA_SCALE), "iscrowd": 0,
                             "num_keypoints": int((v > 0).sum()), "keypoints": kp.tolist()})
        if len(preds):
            scores, pc, _ = _pred_arrays(preds)
            for sc, c in zip(scores, pc):
                kp = np.column_stack([c, np.ones(4)]).ravel()
                dets.append({"image_id": img_id, "category_id": 1, "keypoints": kp.tolist(),
                             "score": float(sc)})
    n_gt, n_pred = len(anns), len(dets)
    if not anns or not dets:
        return OKSResult(0.0, 0.0, np.zeros(10), len(images), n_gt, n_pred, "oks-coco", s.tolist())
    gt = COCO()
    gt.dataset = {"images": images, "annotations": anns,
                  "categories": [{"id": 1, "name": "gate",
                                  "keypoints": list(CORNER_NAMES), "skeleton": []}]}
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        dt = gt.loadRes(dets)
        ev = COCOeval(gt, dt, "keypoints")
        ev.params.kpt_oks_sigmas = s
        ev.params.maxDets = [int(max_dets)]
        ev.evaluate()
        ev.accumulate()
    # precision [T, R, K, A, M]: area 'all', our maxDets (summarize() hard-codes 20 for kps)
    prec = ev.eval["precision"][:, :, 0, 0, -1]
    ap = np.array([p[p > -1].mean() if np.any(p > -1) else 0.0 for p in prec])
    return OKSResult(float(ap.mean()), float(ap[0]), ap, len(images), n_gt, n_pred,
                     "oks-coco", s.tolist())


def corner_errors(pred_per_image: Sequence[Sequence], gt_per_image: Sequence[Sequence],
                  conf: float = 0.25, min_iou: float = 0.5) -> dict:
    """Pixel errors of the labelled corners of GT gates matched to a detection.

    Each image: predictions with score >= ``conf`` in score order take the unclaimed GT
    with the highest box IoU (>= ``min_iou``; predictions need ``box_xyxy``). Returns
    ``errors_px`` (K,) per labelled corner of matched gates, ``n_gt``, ``n_matched``,
    ``median_px``, ``p90_px``, ``mean_px`` (NaN when nothing matched).
    """
    errs: list[np.ndarray] = []
    n_gt = n_matched = 0
    for preds, gts in zip(pred_per_image, gt_per_image):
        n_gt += len(gts)
        keep = [p for p in preds if float(_get(p, "score")) >= conf]
        if not keep or not len(gts):
            continue
        scores, pc, pb = _pred_arrays(keep)
        order = np.argsort(-scores, kind="stable")
        pc, pb = pc[order], pb[order]
        gc, gv, gb = _gt_arrays(gts)
        iou = box_iou_matrix(gb, pb)
        claimed = np.zeros(len(gts), bool)
        for j in range(len(pc)):
            cand = np.where(claimed, -1.0, iou[:, j])
            i = int(cand.argmax())
            if cand[i] < min_iou:
                continue
            claimed[i] = True
            n_matched += 1
            vis = gv[i] > 0
            errs.append(np.linalg.norm(pc[j][vis] - gc[i][vis], axis=1))
    e = np.concatenate(errs) if errs else np.zeros(0)
    stat = (lambda f: float(f(e)) if e.size else float("nan"))
    return {"errors_px": e, "n_gt": n_gt, "n_matched": n_matched,
            "median_px": stat(np.median), "p90_px": stat(lambda x: np.percentile(x, 90)),
            "mean_px": stat(np.mean)}
