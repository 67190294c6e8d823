"""Letterbox preprocessing and its inverse, bit-for-bit as Ultralytics' predict path.

Ultralytics (8.4, ``LetterBox(auto=False, center=True)`` for a fixed-shape exported
model) scales the image by ``r = min(H_in / h, W_in / w)``, rounds each resized side with
Python's ``round`` (at least 1 px), centres it with ``round(pad / 2 -+ 0.1)`` on the two
sides and pads with 114. Mapping back (``scale_boxes`` / ``scale_coords``) uses the
*rounded* per-axis gains ``new_w / w`` and ``new_h / h``, not ``r``, and clips to
``[0, w] x [0, h]``. Doing the same here is what makes the torch-free detector agree with
Ultralytics to float precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LetterboxParams", "letterbox_params", "letterbox", "to_input_tensor",
           "boxes_to_original", "points_to_original"]

PAD_VALUE = 114


@dataclass(frozen=True)
class LetterboxParams:
    """How one image of ``orig_hw`` was placed into the network input ``input_hw``.

    ``new_wh`` is the resized image size (w, h); ``left``/``top`` the padding before it;
    ``gain_xy`` the per-axis scale (resized / original).
    """

    orig_hw: tuple[int, int]
    input_hw: tuple[int, int]
    new_wh: tuple[int, int]
    left: int
    right: int
    top: int
    bottom: int

    @property
    def gain_xy(self) -> tuple[float, float]:
        return self.new_wh[0] / self.orig_hw[1], self.new_wh[1] / self.orig_hw[0]


def letterbox_params(orig_hw: tuple[int, int], input_hw: tuple[int, int] | int) -> LetterboxParams:
    """Letterbox geometry for an image of ``orig_hw`` (h, w) into ``input_hw`` (h, w) or a square int."""
    if isinstance(input_hw, (int, np.integer)):
        input_hw = (int(input_hw), int(input_hw))
    h, w = int(orig_hw[0]), int(orig_hw[1])
    if h <= 0 or w <= 0:
        raise ValueError(f"image must be non-empty, got shape {orig_hw}")
    H, W = int(input_hw[0]), int(input_hw[1])
    r = min(H / h, W / w)
    new_w, new_h = max(round(w * r), 1), max(round(h * r), 1)
    dw, dh = (W - new_w) / 2, (H - new_h) / 2
    top, bottom = round(dh - 0.1), round(dh + 0.1)
    left, right = round(dw - 0.1), round(dw + 0.1)
    return LetterboxParams((h, w), (H, W), (new_w, new_h), left, right, top, bottom)


def letterbox(image_bgr: np.ndarray, input_hw: tuple[int, int] | int,
              out: np.ndarray | None = None) -> tuple[np.ndarray, LetterboxParams]:
    """Resize (bilinear, aspect kept) and pad an image to the network input size.

    Args:
        image_bgr: (h, w, 3) uint8 BGR image.
        input_hw: network input (H, W) or a square size.
        out: optional (H, W, 3) uint8 buffer to write into (saves an allocation per frame).

    Returns:
        ((H, W, 3) uint8 BGR letterboxed image, its LetterboxParams).
    """
    import cv2

    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        raise ValueError(f"image must be (h, w, 3) BGR, got shape {image_bgr.shape}")
    p = letterbox_params(image_bgr.shape[:2], input_hw)
    resized = image_bgr
    if (image_bgr.shape[1], image_bgr.shape[0]) != p.new_wh:
        resized = cv2.resize(image_bgr, p.new_wh, interpolation=cv2.INTER_LINEAR)
    H, W = p.input_hw
    if out is None:
        out = np.empty((H, W, 3), np.uint8)
    # same result as cv2.copyMakeBorder(..., BORDER_CONSTANT, 114) but into a reusable buffer
    nw, nh = p.new_wh
    if p.top:
        out[:p.top] = PAD_VALUE
    if p.bottom:
        out[p.top + nh:] = PAD_VALUE
    if p.left:
        out[p.top:p.top + nh, :p.left] = PAD_VALUE
    if p.right:
        out[p.top:p.top + nh, p.left + nw:] = PAD_VALUE
    out[p.top:p.top + nh, p.left:p.left + nw] = resized
    return out, p


def to_input_tensor(images_bgr: list[np.ndarray] | np.ndarray, dtype=np.float32) -> np.ndarray:
    """(B, H, W, 3) or (H, W, 3) uint8 BGR letterboxed images -> (B, 3, H, W) RGB float in [0, 1].

    One multiply per channel straight into the NCHW buffer (about 2x faster than a
    transposed ``astype``); values within 1 ulp of Ultralytics' float32 ``x / 255``.
    """
    batch = images_bgr if isinstance(images_bgr, np.ndarray) else np.asarray(images_bgr)
    if batch.ndim == 3:
        batch = batch[None]
    n, h, w, _ = batch.shape
    x = np.empty((n, 3, h, w), np.float32)
    scale = np.float32(1.0 / 255.0)
    for b in range(n):
        for c in range(3):  # BGR -> RGB
            np.multiply(batch[b, :, :, 2 - c], scale, out=x[b, c], dtype=np.float32)
    return x if dtype is np.float32 else x.astype(dtype)


def boxes_to_original(boxes_xyxy: np.ndarray, p: LetterboxParams, clip: bool = True) -> np.ndarray:
    """(N, 4) xyxy in network-input pixels -> original-image pixels (clipped to [0, w] x [0, h])."""
    gx, gy = p.gain_xy
    b = np.array(boxes_xyxy, dtype=np.float64, copy=True)
    b[:, [0, 2]] = (b[:, [0, 2]] - p.left) / gx
    b[:, [1, 3]] = (b[:, [1, 3]] - p.top) / gy
    if clip:
        h, w = p.orig_hw
        b[:, [0, 2]] = b[:, [0, 2]].clip(0, w)
        b[:, [1, 3]] = b[:, [1, 3]].clip(0, h)
    return b


def points_to_original(points_xy: np.ndarray, p: LetterboxParams, clip: bool = True) -> np.ndarray:
    """(..., 2) xy in network-input pixels -> original-image pixels (clipped like Ultralytics)."""
    gx, gy = p.gain_xy
    q = np.array(points_xy, dtype=np.float64, copy=True)
    q[..., 0] = (q[..., 0] - p.left) / gx
    q[..., 1] = (q[..., 1] - p.top) / gy
    if clip:
        h, w = p.orig_hw
        q[..., 0] = q[..., 0].clip(0, w)
        q[..., 1] = q[..., 1].clip(0, h)
    return q
