"""COCO keypoints JSON for gate labels (one category ``gate`` with keypoints tl, tr, br, bl).

Layout follows the COCO "person keypoints" format that pycocotools reads: ``images``,
``annotations`` (``bbox`` = [x, y, w, h] top-left pixels, ``keypoints`` = flat
[x, y, v] * 4, ``num_keypoints`` = corners with v > 0, ``area`` = box area) and
``categories`` (``keypoints`` names and a 1-based ``skeleton``: the square tl-tr-br-bl).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping, Sequence

from gatepose.containers import GateLabel
from gatepose.dataset.labels import KEYPOINT_NAMES, atomic_write_text

__all__ = ["GATE_CATEGORY", "coco_keypoints_dict", "write_coco_keypoints", "read_coco_keypoints"]

GATE_CATEGORY = {
    "id": 1,
    "name": "gate",
    "supercategory": "gate",
    "keypoints": list(KEYPOINT_NAMES),
    "skeleton": [[1, 2], [2, 3], [3, 4], [4, 1]],
}


def _image_entry(img: Any, index: int, width: int, height: int) -> dict:
    if isinstance(img, Mapping):
        e = {"id": int(img.get("id", index + 1)), "file_name": str(img["file_name"]),
             "width": int(img.get("width", width)), "height": int(img.get("height", height))}
        return e
    return {"id": index + 1, "file_name": str(img), "width": width, "height": height}


def coco_keypoints_dict(images: Sequence[Any], labels_per_image: Sequence[Sequence[GateLabel]],
                        width: int = 640, height: int = 480) -> dict:
    """The COCO keypoints dict for ``images`` and their labels (pixels).

    ``images``: file names (ids 1..N, size ``width`` x ``height``) or dicts with
    ``file_name`` and optional ``id``, ``width``, ``height``. ``labels_per_image``: one
    list of :class:`GateLabel` per image. Corners with v = 0 are written as (0, 0, 0).
    """
    if len(images) != len(labels_per_image):
        raise ValueError(f"{len(images)} images but {len(labels_per_image)} label lists")
    imgs, anns = [], []
    for i, (img, labels) in enumerate(zip(images, labels_per_image)):
        e = _image_entry(img, i, width, height)
        imgs.append(e)
        for lb in labels:
            x1, y1, x2, y2 = (float(v) for v in lb.box_xyxy)
            kps: list[float] = []
            for (x, y), v in zip(lb.corners_px, lb.visibility):
                kps += [0.0, 0.0, 0] if v == 0 else [float(x), float(y), int(v)]
            w, h = x2 - x1, y2 - y1
            anns.append({"id": len(anns) + 1, "image_id": e["id"], "category_id": GATE_CATEGORY["id"],
                         "bbox": [x1, y1, w, h], "area": w * h, "iscrowd": 0,
                         "keypoints": kps, "num_keypoints": int(lb.n_visible)})
    return {"info": {"description": "gatepose gate corner keypoints", "version": "1.0"},
            "images": imgs, "annotations": anns, "categories": [dict(GATE_CATEGORY)]}


def write_coco_keypoints(path: str | Path, images: Sequence[Any], labels_per_image: Sequence[Sequence[GateLabel]],
                         width: int = 640, height: int = 480) -> Path:
    """Write :func:`coco_keypoints_dict` to ``path`` (atomic); returns the path."""
    d = coco_keypoints_dict(images, labels_per_image, width, height)
    atomic_write_text(path, json.dumps(d))
    return Path(path)


def read_coco_keypoints(path: str | Path) -> tuple[list[dict], dict[int, list[GateLabel]]]:
    """Read a COCO keypoints JSON: ``(images, {image_id: [GateLabel, ...]})`` (pixels)."""
    from gatepose.errors import InputError

    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        out: dict[int, list[GateLabel]] = {int(im["id"]): [] for im in d["images"]}
        for a in d["annotations"]:
            x, y, w, h = a["bbox"]
            k = a["keypoints"]
            out.setdefault(int(a["image_id"]), []).append(GateLabel(
                box_xywh=[x + w / 2, y + h / 2, w, h], corners_px=[[k[0], k[1]], [k[3], k[4]], [k[6], k[7]],
                                                                    [k[9], k[10]]],
                visibility=[k[2], k[5], k[8], k[11]]))
        return d["images"], out
    except FileNotFoundError:
        raise InputError(f"{path}: COCO file not found") from None
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise InputError(f"{path}: malformed COCO keypoints JSON ({e!r})") from None
