"""Axis-aligned image boxes: IoU and one-to-one matching (numpy only).

One home for what scoring (:mod:`gatepose.evaluation.oks`), crop-model training,
review lists and label comparisons all need. Boxes are (N, 4) ``x1 y1 x2 y2`` pixels.
"""

from __future__ import annotations

import numpy as np

__all__ = ["box_iou_matrix", "match_boxes"]


def box_iou_matrix(a_xyxy: np.ndarray, b_xyxy: np.ndarray, eps: float = 1e-7) -> np.ndarray:
    """IoU (N, M) of boxes (N, 4) and (M, 4) in xyxy pixels."""
    a_xyxy, b_xyxy = np.asarray(a_xyxy, float).reshape(-1, 4), np.asarray(b_xyxy, float).reshape(-1, 4)
    lt = np.maximum(a_xyxy[:, None, :2], b_xyxy[None, :, :2])
    rb = np.minimum(a_xyxy[:, None, 2:], b_xyxy[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(-1)
    area_a = (a_xyxy[:, 2:] - a_xyxy[:, :2]).prod(-1)
    area_b = (b_xyxy[:, 2:] - b_xyxy[:, :2]).prod(-1)
    return inter / (area_a[:, None] + area_b[None] - inter + eps)


def match_boxes(a_xyxy: np.ndarray, b_xyxy: np.ndarray, min_iou: float = 0.5) -> np.ndarray:
    """Greedy one-to-one matching, best IoU first: (N,) index into ``b`` of each box of
    ``a`` (-1: none with IoU >= ``min_iou``)."""
    a_xyxy, b_xyxy = np.asarray(a_xyxy, float).reshape(-1, 4), np.asarray(b_xyxy, float).reshape(-1, 4)
    out = np.full(len(a_xyxy), -1)
    if not len(a_xyxy) or not len(b_xyxy):
        return out
    iou = box_iou_matrix(a_xyxy, b_xyxy)
    taken = np.zeros(len(b_xyxy), bool)
    for i, j in zip(*np.unravel_index(np.argsort(-iou, axis=None, kind="stable"), iou.shape)):
        if iou[i, j] < min_iou:
            break
        if out[i] < 0 and not taken[j]:
            out[i], taken[j] = j, True
    return out
