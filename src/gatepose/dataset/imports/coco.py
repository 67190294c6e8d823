"""Reader of a COCO keypoints JSON as CVAT ("COCO Keypoints 1.0") and Label Studio export it.

A gate category has 4 keypoints. Their names map to tl, tr, br, bl case-insensitively
(``tl``, ``top_left``, ``Top-Left``, ``upper_left`` ...), else the keypoints are taken in
file order. The category named like ``label`` (default ``gate``) is used if there is
one, else every category with 4 keypoints. Label Studio (``KeyPointLabels`` inside a
parent ``RectangleLabels``, each label with a ``model_index``) writes categories without
keypoint names: then the keypoints are taken in ``model_index`` order, i.e. tl, tr, br,
bl must be model_index 0-3; its annotations without keypoints are skipped. ``keypoints`` is ``[x, y, v] * 4`` in pixels
with COCO visibility (0 not labelled, 1 labelled but occluded, 2 visible). ``bbox`` is
not used (CVAT writes the keypoints' extent there, not the outer frame). Images listed
without an annotation are imported as background images.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gatepose.dataset.imports.names import corner_order
from gatepose.dataset.imports.records import ImageFinder, RawGate, RawImage, check_size, parse_float
from gatepose.errors import InputError
from gatepose.jsonio import read_json

__all__ = ["read_coco"]


def _load(path: Path) -> dict:
    d = read_json(path, missing="COCO JSON not found", invalid="not a JSON file")
    if not isinstance(d, dict) or not isinstance(d.get("images"), list) \
            or not isinstance(d.get("annotations", []), list):
        raise InputError(f"{path}: not a COCO JSON (no 'images' / 'annotations' lists)")
    return d


def _int(value, where: str, field: str) -> int:
    try:
        return int(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: field {field}: not an integer: {value!r}") from None


def _categories(path: Path, d: dict, label: str) -> dict[int, list[int]]:
    """category id -> corner index of each of its 4 keypoints (file order without names)."""
    cats = [c for c in d.get("categories", []) if isinstance(c, dict) and "id" in c]
    with_kps = [c for c in cats if len(c.get("keypoints") or []) == 4]
    if not with_kps:  # Label Studio: no keypoint names, the order is the labels' model_index
        with_kps = [c for c in cats if not c.get("keypoints")]
    named = [c for c in with_kps if str(c.get("name", "")).lower() == label.lower()]
    use = named or with_kps
    if not use:
        raise InputError(f"{path}: field categories: no category with 4 keypoints "
                         f"(a gate has tl, tr, br, bl)")
    return {_int(c["id"], f"{path}: category", "id"): corner_order(c.get("keypoints") or [])
            for c in use}


def _gate(ann: dict, order: list[int], where: str) -> RawGate:
    k = ann.get("keypoints")
    if not isinstance(k, list) or len(k) != 12:
        n = len(k) if isinstance(k, list) else type(k).__name__
        raise InputError(f"{where}: field keypoints: expected 12 values (x, y, v for 4 corners), got {n}")
    vals = [parse_float(t, where, f"keypoints[{i}]") for i, t in enumerate(k)]
    corners, vis = np.zeros((4, 2)), np.zeros(4, dtype=int)
    for j, dst in enumerate(order):
        x, y, v = vals[3 * j: 3 * j + 3]
        if v not in (0.0, 1.0, 2.0):
            raise InputError(f"{where}: field keypoints[{3 * j + 2}]: visibility must be 0, 1 or 2, got {v:g}")
        corners[dst], vis[dst] = (x, y), int(v)
    return RawGate(corners, vis, where)


def read_coco(path: str | Path, images_dir: str | Path | None = None, label: str = "gate") -> list[RawImage]:
    """Images and gates of a COCO keypoints JSON (pixels; see module docstring).

    Raises InputError naming the file and the image or annotation id for a missing
    image, an annotation of an unknown image, a non-number or a wrong keypoint count.
    """
    path = Path(path)
    d = _load(path)
    cats = _categories(path, d, label)
    unnamed = not any(c.get("keypoints") for c in d.get("categories", []) if isinstance(c, dict))
    finder = ImageFinder(path.parent, images_dir)
    images: dict[int, dict] = {}
    for i, im in enumerate(d["images"]):
        if not isinstance(im, dict) or "id" not in im or "file_name" not in im:
            raise InputError(f"{path}: images[{i}]: needs 'id' and 'file_name'")
        images[_int(im["id"], f"{path}: images[{i}]", "id")] = im
    gates: dict[int, list[RawGate]] = {k: [] for k in images}
    for i, ann in enumerate(d.get("annotations", [])):
        if not isinstance(ann, dict):
            raise InputError(f"{path}: annotations[{i}]: not an object")
        where = f"{path}: annotation id {ann.get('id', f'#{i}')}"
        cat = _int(ann.get("category_id", -1), where, "category_id")
        if cat not in cats or ("keypoints" not in ann and unnamed):
            continue  # another category, or a Label Studio parent box without keypoints
        img_id = _int(ann.get("image_id", -1), where, "image_id")
        if img_id not in images:
            raise InputError(f"{where}: field image_id: image id {img_id} not in 'images'")
        gates[img_id].append(_gate(ann, cats[cat], where))
    out = []
    for img_id, im in images.items():
        where = f"{path}: image id {img_id}"
        p = finder.require(str(im["file_name"]), where)
        declared = (_int(im.get("width") or 0, where, "width"), _int(im.get("height") or 0, where, "height"))
        w, h = check_size(p, declared, where)
        out.append(RawImage(p, w, h, tuple(gates[img_id]), where))
    return out
