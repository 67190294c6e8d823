"""Crop-model training samples on the tiny drawn-gate dataset: patches hold their corner
where the flip says, detector-centred crops target the matched label, small gates come
from the enlarged image."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.train.crop_patches import DETECTOR, LABEL, PatchConfig, collect_corner_patches


def test_patches_hold_the_corner_as_a_top_left(tiny_dataset):
    from gatepose.dataset.labels import read_labels
    from gatepose.dataset.yolo_yaml import dataset_images, label_path

    sm = collect_corner_patches(tiny_dataset.yaml_path, "train", PatchConfig(patch_px=24), progress=False)
    n_corners = sum(int(np.sum(np.asarray(lab.visibility) >= 2))
                    for p in dataset_images(tiny_dataset.yaml_path, "train")[0]
                    for lab in read_labels(label_path(p), 128, 96))
    assert len(sm) == len(sm.uv) == len(sm.group) == n_corners
    assert np.all(sm.source == LABEL) and np.all(sm.visibility == 2)
    assert sm.patches.shape[1:] == (24, 24, 3) and sm.patches.dtype == np.uint8
    # rounded corner at index 12, or 11 along a flipped axis (i -> 23 - i)
    assert np.all(np.abs(sm.uv - 11.5) <= 1.0)
    # drawn gates are dark frames on brighter noise: the opening's side (lower right of a
    # tl-looking corner) is brighter than the frame's (upper left) on average
    q = sm.patches.astype(float).mean(axis=(0, 3))
    assert q[14:20, 14:20].mean() > q[4:10, 4:10].mean()


def test_detector_centred_crops_target_the_matched_label(tiny_dataset):
    """A detector that reports every label shifted by (+5, -3) px plus one box matching
    nothing: its crops are centred on the shifted corners and target the label's corner
    (5 px left / 3 px down of the centre, mirrored by the flip), the stray box's have no
    target."""
    from gatepose.containers import Detection

    class Shifted:
        def __init__(self, labels):
            self.labels = labels

        def detect(self, img):
            labs = self.labels.pop(0)
            dets = [Detection(lab.box_xyxy, 0.9, lab.corners_px + [5.0, -3.0], np.ones(4)) for lab in labs]
            return dets + [Detection([0, 0, 5, 5], 0.5, np.full((4, 2), 2.0), np.ones(4))]

    from gatepose.dataset.labels import read_labels
    from gatepose.dataset.yolo_yaml import dataset_images, label_path

    order = np.random.default_rng(0).permutation(len(dataset_images(tiny_dataset.yaml_path, "train")[0]))
    imgs = dataset_images(tiny_dataset.yaml_path, "train")[0]
    labels = [read_labels(label_path(imgs[i]), 128, 96) for i in order]
    n_img = len(labels)
    sm = collect_corner_patches(tiny_dataset.yaml_path, "train", PatchConfig(patch_px=32), progress=False,
                                detector=Shifted(labels))
    det = sm.source == DETECTOR
    n_label = int(np.sum(~det))
    assert int(det.sum()) == n_label + 4 * n_img  # every label corner (in image) + the stray box
    has = np.isfinite(sm.uv[:, 0]) & det
    assert int(has.sum()) == n_label and np.all(sm.visibility[det & ~has] == 0)
    # the shifted centre is rounded to patch index 16, so the label sits at 16 + (-5, +3)
    # + (rounding, within 0.5 px) before the flip, at 31 - that along a flipped axis:
    # 4..5 px from the patch centre 15.5 in x, 3..4 px in y, whatever the flip
    d = np.abs(sm.uv[has] - 15.5)
    assert np.all((d[:, 0] >= 4 - 1e-9) & (d[:, 0] <= 5 + 1e-9) & (d[:, 1] >= 3 - 1e-9) & (d[:, 1] <= 4 + 1e-9))


def test_small_gates_are_cut_from_the_enlarged_image(tiny_dataset):
    """With ``zoom_below_px`` between the gates' sizes: the corners of the narrower gates
    come from the image enlarged 2x by cv2.resize (centre (c + 0.5) * 2 - 0.5, as the
    refiner maps it), the others from the image itself; the target stays on the corner."""
    import cv2

    from gatepose.dataset.labels import read_labels
    from gatepose.dataset.yolo_yaml import dataset_images, label_path
    from gatepose.runtime.refine.crop import corner_crops, to_crop

    imgs = dataset_images(tiny_dataset.yaml_path, "train")[0]
    order = np.random.default_rng(0).permutation(len(imgs))  # collect_corner_patches' order
    def span(lab):  # of the visible corners: a hidden one is stored at (0, 0)
        return np.ptp(lab.corners_px[np.asarray(lab.visibility) > 0, 0])

    want, want_uv, small = [], [], []
    below = float(np.median([span(lab) for p in imgs for lab in read_labels(label_path(p), 128, 96)]))
    for i in order:
        img = cv2.imread(str(imgs[i]))
        big = cv2.resize(img, None, fx=2, fy=2, interpolation=cv2.INTER_LINEAR)
        for lab in read_labels(label_path(imgs[i]), 128, 96):
            tiny = span(lab) < below
            for k in np.flatnonzero(np.asarray(lab.visibility) >= 2):
                c = lab.corners_px[k] * 2 + 0.5 if tiny else lab.corners_px[k]  # (c + 0.5) * 2 - 0.5
                crop, origin = corner_crops(big if tiny else img, c[None], np.array([k]), 24)
                want.append(crop[0])
                want_uv.append(to_crop(c[None], origin, np.array([k]), 24)[0])
                small.append(tiny)
    sm = collect_corner_patches(tiny_dataset.yaml_path, "train", PatchConfig(patch_px=24, zoom_below_px=below),
                                progress=False)
    small = np.array(small)
    assert 0 < small.sum() < len(small) and np.array_equal(sm.patches, np.array(want))
    np.testing.assert_allclose(sm.uv, np.array(want_uv), atol=1e-12)  # the target moved with the pixels
    plain = collect_corner_patches(tiny_dataset.yaml_path, "train", PatchConfig(patch_px=24), progress=False)
    assert np.array_equal(plain.patches[~small], sm.patches[~small])
    assert not np.array_equal(plain.patches[small], sm.patches[small])


def test_span_and_zoom_settings():
    from gatepose.errors import ConfigError
    from gatepose.runtime.refine.crop import gate_span_x

    def _span_x(c, visible=None):
        return gate_span_x(c, None if visible is None else visible[None])[0]

    c = np.array([[10.0, 5.0], [40.0, 5.0], [0.0, 0.0], [12.0, 30.0]])
    assert _span_x(c) == 40.0 and _span_x(c, np.array([2, 2, 0, 1])) == 30.0  # the hidden (0, 0) left out
    assert _span_x(np.full((4, 2), np.nan)) == np.inf  # no corner: never small, as the refiner says
    assert _span_x(c, np.zeros(4)) == np.inf
    for bad in ({"zoom_below_px": -1.0}, {"zoom": 1.0}, {"zoom": 0.5}):
        with pytest.raises(ConfigError, match="zoom"):
            PatchConfig(**bad)
