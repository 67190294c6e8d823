"""Outer-frame boxes of gates from their inner corners, with or without a gate mask.

A label carries the four *inner* corners; the detector's box is the gate's *outer*
frame. Two ways to get it, per gate:

- **mask** (``box_source = "mask"``): the bounding box of the mask's connected component
  (8-connected, mask > 127) that surrounds the gate's opening, i.e. the component with
  the most pixels in a band just outside the inner quad (the quad scaled about its
  centre from 1.0 to :data:`BAND_SCALE`, which lies on the frame for these gates whose
  frame spans 1.0-1.40 of the opening). A component must cover at least
  :data:`MIN_BAND_FRACTION` of the band and contain the inner corners, else the gate
  falls back to the corners.
- **corners** (``box_source = "corners"``): the inner corners' extent scaled by
  ``box_scale`` (default :data:`DEFAULT_BOX_SCALE` = 1.40, the outer/inner ratio
  measured in ``../shared/data/real/washington-ob-race/README.md``), centred on the
  extent's centre, clipped to the image.

Overlapping gates merge into one mask component, and a component whose band is claimed
by several gates is no one gate's box: those gates fall back to the corners
(``box_source = "shared"``).

Measured on the 359 gates of ``../shared/data/real/washington-ob-race`` (masks
``mask_N.png``): 149 boxes from the mask, 210 fall back because their component is shared
(gates seen behind or beside another whose frame touches theirs: 86 of the 156 images),
none for want of a component. The 137 mask boxes not cut by the image edge all lie within
10 % of the 1.40 rule in width and in height (mask/rule median 1.00 / 1.01, 10-90 %
0.99-1.03 / 0.99-1.04, median IoU 0.95), and the 12 cut by the edge have IoU 0.89-0.99
with the clipped rule box. On this venue the rule is as good as the mask; masks matter
for gates with another outer/inner ratio (or pass ``--box-scale``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DEFAULT_BOX_SCALE", "BAND_SCALE", "MIN_BAND_FRACTION", "GateBox", "corner_box_xyxy",
           "mask_boxes", "xyxy_to_xywh"]

DEFAULT_BOX_SCALE = 1.40  # outer/inner extent ratio, washington-ob-race README (174 gates)
BAND_SCALE = 1.20  # band just outside the opening: halfway into the 1.0-1.40 frame
MIN_BAND_FRACTION = 0.25  # a component must cover this much of the band to be the frame


@dataclass(frozen=True)
class GateBox:
    """One gate's box: ``box_xyxy`` (4,) pixels, ``source`` "mask" | "corners" | "shared"."""

    box_xyxy: np.ndarray
    source: str


def xyxy_to_xywh(box_xyxy) -> np.ndarray:
    """(x1, y1, x2, y2) -> (cx, cy, w, h), pixels."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    return np.array([(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1])


def corner_box_xyxy(corners_px: np.ndarray, width: int, height: int,
                    box_scale: float = DEFAULT_BOX_SCALE) -> np.ndarray:
    """Box (x1, y1, x2, y2) px: the extent of ``corners_px`` (N, 2) scaled by ``box_scale``
    about its centre, clipped to the image ``[0, width] x [0, height]``."""
    c = np.asarray(corners_px, dtype=float).reshape(-1, 2)
    lo, hi = c.min(axis=0), c.max(axis=0)
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * float(box_scale)
    return np.array([max(0.0, mid[0] - half[0]), max(0.0, mid[1] - half[1]),
                     min(float(width), mid[0] + half[0]), min(float(height), mid[1] + half[1])])


def _quad_fill(shape: tuple[int, int], quad: np.ndarray, scale: float) -> np.ndarray:
    import cv2

    mid = quad.mean(axis=0)
    pts = np.round((mid + (quad - mid) * scale) * 8).astype(np.int32)  # 3 fractional bits
    out = np.zeros(shape, dtype=np.uint8)
    cv2.fillPoly(out, [pts.reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=3)
    return out.astype(bool)


def _frame_component(labels: np.ndarray, quad: np.ndarray) -> int:
    """Label of the component that surrounds ``quad`` (4, 2) px, 0 if none qualifies."""
    band = _quad_fill(labels.shape, quad, BAND_SCALE) & ~_quad_fill(labels.shape, quad, 1.0)
    n_band = int(band.sum())
    if n_band == 0:
        return 0
    counts = np.bincount(labels[band], minlength=1)
    counts[0] = 0
    best = int(np.argmax(counts))
    return best if counts[best] >= MIN_BAND_FRACTION * n_band else 0


def _contains(box: np.ndarray, quad: np.ndarray, tol: float = 2.0) -> bool:
    lo, hi = quad.min(axis=0), quad.max(axis=0)
    return bool(box[0] <= lo[0] + tol and box[1] <= lo[1] + tol and box[2] >= hi[0] - tol
                and box[3] >= hi[1] - tol)


def mask_boxes(mask: np.ndarray | None, corners_px: list[np.ndarray], width: int, height: int,
               box_scale: float = DEFAULT_BOX_SCALE) -> list[GateBox]:
    """Boxes of the gates of one image (see module docstring).

    Args:
        mask: (H, W) gate-frame mask (> 127 on the frame) or None (all boxes from corners).
        corners_px: per gate the labelled inner corners, (4, 2) px tl, tr, br, bl, or
            (N, 2) with N < 4 when corners are missing (then no mask box is tried).
        width, height: image size in pixels.
        box_scale: outer/inner ratio of the corner fallback.
    Returns one :class:`GateBox` per gate, in order.
    """
    fallback = [corner_box_xyxy(c, width, height, box_scale) for c in corners_px]
    if mask is None:
        return [GateBox(b, "corners") for b in fallback]
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats((mask > 127).astype(np.uint8), connectivity=8)
    comp = [(_frame_component(labels, np.asarray(c, float)) if len(c) == 4 else 0) for c in corners_px]
    claimed = np.bincount(np.asarray([k for k in comp if k], dtype=int), minlength=n)
    out = []
    for c, k, fb in zip(corners_px, comp, fallback):
        if k and claimed[k] > 1:
            out.append(GateBox(fb, "shared"))
            continue
        if k:
            x, y, w, h = (int(v) for v in stats[k, :4])
            box = np.array([x, y, x + w, y + h], dtype=float)
            if _contains(box, np.asarray(c, float)):
                out.append(GateBox(box, "mask"))
                continue
        out.append(GateBox(fb, "corners"))
    return out
