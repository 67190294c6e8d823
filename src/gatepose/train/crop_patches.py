"""Training samples of the crop model (:mod:`gatepose.train.crop_model`): patches cut
around the labelled corners of a dataset split, and around the corners a detector reports
on it, each flipped so that its corner looks like a top-left one; small gates' patches
cut from the image enlarged as the refiner enlarges them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gatepose.errors import ConfigError, InputError

__all__ = ["CropSamples", "PatchConfig", "collect_corner_patches", "LABEL", "DETECTOR"]

#: sample source codes in :attr:`CropSamples.source`
LABEL, DETECTOR = 0, 1


@dataclass
class CropSamples:
    """Training crops: ``patches`` (N, P, P, 3) uint8 flipped to look like tl corners,
    ``uv`` (N, 2) the labelled corner in patch pixels (NaN: no corner of that kind),
    ``visibility`` (N,) its label visibility (0 with no corner), ``source`` (N,)
    :data:`LABEL` or :data:`DETECTOR`, ``group`` (N,) the image index."""

    patches: np.ndarray
    uv: np.ndarray
    visibility: np.ndarray
    source: np.ndarray
    group: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.patches)
        if self.patches.ndim != 4 or self.uv.shape != (n, 2) or not (
                len(self.visibility) == len(self.source) == len(self.group) == n):
            raise ValueError("CropSamples: patches (N, P, P, 3), uv (N, 2) and (N,) visibility, source, group")

    def __len__(self) -> int:
        return len(self.patches)


@dataclass(frozen=True)
class PatchConfig:
    """What :func:`collect_corner_patches` crops: ``patch_px`` the square patch's side;
    ``max_corners`` stop after this many label-centred samples (None: all); corners with
    visibility >= ``min_visibility``; ``seed`` of the image order; detector corners with a
    confidence of at least ``min_corner_conf``; the corners of gates spanning less than
    ``zoom_below_px`` in x cut from the image enlarged ``zoom`` x (0: none)."""

    patch_px: int = 96
    max_corners: int | None = None
    min_visibility: int = 2
    seed: int = 0
    min_corner_conf: float = 0.3
    zoom_below_px: float = 0.0
    zoom: float | None = None  # None: the refiner's (CropRefineConfig.zoom)

    def __post_init__(self) -> None:
        if not (self.zoom_below_px >= 0 and (self.zoom is None or self.zoom > 1)):
            raise ConfigError(f"zoom_below_px must be >= 0 and zoom > 1, got {self.zoom_below_px}, {self.zoom}")


def _cut(img: np.ndarray, centres, targets, kinds, small, pc: PatchConfig):
    """Patches (N, P, P, 3) and their targets in patch pixels: the ``small`` samples from
    ``img`` enlarged ``pc.zoom`` x, pixel centres mapped as the refiner maps them."""
    import cv2

    from gatepose.runtime.refine.crop import CropRefineConfig, corner_crops, to_crop, zoomed_px

    cs, ts, ks, small = np.asarray(centres), np.asarray(targets, float), np.asarray(kinds), np.asarray(small)
    patches = np.zeros((len(cs), pc.patch_px, pc.patch_px, 3), img.dtype)
    uv = np.zeros((len(cs), 2))
    for zoomed in (False, True):
        i = np.flatnonzero(small == zoomed)
        if not i.size:
            continue
        if zoomed:
            z = pc.zoom or CropRefineConfig.zoom
            src, c, t = cv2.resize(img, None, fx=z, fy=z, interpolation=cv2.INTER_LINEAR), zoomed_px(cs[i], z), \
                zoomed_px(ts[i], z)
        else:  # untouched, so that no zoom is the recipe as it was, to the bit
            src, c, t = img, cs[i], ts[i]
        crops, origin = corner_crops(src, c, ks[i], pc.patch_px)
        patches[i], uv[i] = crops, to_crop(t, origin, ks[i], pc.patch_px)
    return patches, uv


def collect_corner_patches(data_yaml: str | Path, split: str = "train", config: PatchConfig | None = None, *,
                           progress: bool = True, detector=None) -> CropSamples:
    """Crops around the labelled corners of a dataset split (and the detector's corners).

    Label-centred samples: every corner with visibility >= ``config.min_visibility``, the
    patch centred on its rounded position. With ``detector`` (a
    :class:`gatepose.runtime.detector.GateDetector`): one more sample per in-image corner
    of each detection whose corner confidence is at least ``config.min_corner_conf`` (the
    runtime's rule), centred on the detected corner; its target is the same corner of
    the label the detection's box matches (IoU >= 0.5), NaN where there is none or that
    corner lies outside the image. With ``config.max_corners`` a seeded random subset of
    the images is used (label-centred samples counted). ``config``: default ``PatchConfig()``.
    """
    pc = config if config is not None else PatchConfig()
    patch_px, max_corners, min_visibility, seed = pc.patch_px, pc.max_corners, pc.min_visibility, pc.seed
    min_corner_conf = pc.min_corner_conf
    import cv2
    from tqdm import tqdm

    from gatepose.boxes import match_boxes
    from gatepose.dataset.labels import read_labels
    from gatepose.dataset.yolo_yaml import dataset_images, label_path
    from gatepose.runtime.refine.crop import gate_span_x

    images, _ = dataset_images(data_yaml, split)
    order = np.random.default_rng(seed).permutation(len(images))
    parts: list[tuple] = []
    n = 0
    for gi in tqdm(order, desc="corner patches", unit="img", disable=not progress or None, leave=False):
        path = images[gi]
        lp = label_path(path)
        if not lp.is_file():
            continue
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(f"{path}: cannot read image")
        H, W = img.shape[:2]
        labels = read_labels(lp, W, H)
        centres, targets, kinds, vis, src, small = [], [], [], [], [], []
        for lab in labels:
            c = np.asarray(lab.corners_px, float)
            tiny = gate_span_x(c, lab.visibility)[0] < pc.zoom_below_px
            for k in range(4):
                if int(lab.visibility[k]) >= min_visibility:
                    centres.append(c[k])
                    targets.append(c[k])
                    kinds.append(k)
                    vis.append(int(lab.visibility[k]))
                    src.append(LABEL)
                    small.append(tiny)
        n += len(centres)
        if detector is not None:
            dets = detector.detect(img)
            gt_boxes = np.array([np.asarray(lab.box_xyxy, float) for lab in labels]).reshape(-1, 4)
            match = match_boxes(np.array([d.box_xyxy for d in dets]).reshape(-1, 4), gt_boxes)
            for d, g in zip(dets, match):
                tiny = gate_span_x(d.corners_px)[0] < pc.zoom_below_px
                for k in range(4):
                    p = np.asarray(d.corners_px[k], float)
                    if not (np.all(np.isfinite(p)) and 0 <= p[0] <= W - 1 and 0 <= p[1] <= H - 1
                            and float(d.corner_conf[k]) >= min_corner_conf):
                        continue
                    v = int(labels[g].visibility[k]) if g >= 0 else 0
                    centres.append(p)
                    targets.append(np.asarray(labels[g].corners_px[k], float) if v > 0 else np.full(2, np.nan))
                    kinds.append(k)
                    vis.append(v)
                    src.append(DETECTOR)
                    small.append(tiny)
        if centres:
            crops, uv = _cut(img, centres, targets, kinds, small, pc)
            parts.append((crops, uv, np.asarray(vis), np.asarray(src), np.full(len(centres), gi)))
        if max_corners is not None and n >= max_corners:
            break
    if not parts or n == 0:
        raise InputError(f"{data_yaml}: no corners with visibility >= {min_visibility} in split '{split}'")
    return CropSamples(*(np.concatenate([p[i] for p in parts]) for i in range(5)))
