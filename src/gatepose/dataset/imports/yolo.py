"""Reader of an existing YOLO-pose dataset: a folder with ``images/`` + ``labels/`` or a data.yaml.

Label lines are ``class cx cy w h`` then ``x y v`` for tl, tr, br, bl (normalised; our
format, ``gatepose.dataset.labels``) or ``x y`` without visibility (``kpt_shape [4, 2]``,
all visible). Unlike :func:`gatepose.dataset.labels.read_labels` the reader is lenient
about coordinates outside [0, 1]: such corners become "out of image" in the import. The
boxes of the labels are kept. An image without a label file (or with an empty one) is a
background image. The images of every split of a data.yaml are pooled and re-split by
sequence. With ``--images DIR``, SRC is a bare folder of label files mirroring DIR (the
``labels/`` that ``gatepose label model`` writes).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gatepose.dataset.imports.records import (IMG_EXT, RawGate, RawImage, check_size, is_mask_name,
                                              parse_float)
from gatepose.dataset.labels import FIELD_NAMES
from gatepose.dataset.yolo_yaml import dataset_images, label_path, load_yaml_mapping
from gatepose.errors import InputError

__all__ = ["read_yolo", "yolo_images"]


def yolo_images(src: Path) -> list[Path]:
    """Images of a YOLO dataset: every split of a data.yaml, or all under ``src/images``."""
    if src.is_file():
        d = load_yaml_mapping(src)
        imgs: list[Path] = []
        for split in ("train", "val", "test"):
            if d.get(split) not in (None, ""):
                imgs += dataset_images(src, split)[0]
        return sorted(set(imgs), key=str)
    folder = src / "images" if (src / "images").is_dir() else None
    if folder is None:
        raise InputError(f"{src}: not a YOLO dataset folder (no images/ in it) and not a data.yaml")
    return sorted((p for p in folder.rglob("*") if p.suffix.lower() in IMG_EXT and p.is_file()
                   and not is_mask_name(p)), key=str)


def _line(tokens: list[str], w: int, h: int, where: str) -> RawGate:
    if len(tokens) not in (17, 13):
        raise InputError(f"{where}: expected 17 fields (class cx cy w h then x y v for tl tr br bl) "
                         f"or 13 (x y only), got {len(tokens)}")
    names = FIELD_NAMES if len(tokens) == 17 else FIELD_NAMES[:5] + tuple(
        n for n in FIELD_NAMES[5:] if not n.endswith("_v"))
    vals = [parse_float(t, where, f"{i + 1} ({n})") for i, (t, n) in enumerate(zip(tokens, names))]
    if vals[0] != 0:
        raise InputError(f"{where}: field 1 (class): a gate dataset has class 0 only, got {tokens[0]!r}")
    step = 3 if len(tokens) == 17 else 2
    kp = np.array(vals[5:]).reshape(4, step)
    vis = kp[:, 2].astype(int) if step == 3 else np.full(4, 2)
    if step == 3 and not np.all(np.isin(kp[:, 2], (0, 1, 2))):
        raise InputError(f"{where}: field visibility: must be 0, 1 or 2, got {kp[:, 2].tolist()}")
    cx, cy, bw, bh = vals[1] * w, vals[2] * h, vals[3] * w, vals[4] * h
    box = np.array([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2]) if bw > 0 and bh > 0 else None
    return RawGate(kp[:, :2] * np.array([w, h], dtype=float), vis, where, box)


def _pairs(src: Path, images_dir: str | Path | None) -> list[tuple[Path, Path]]:
    """(image, label file) pairs: by the dataset layout, or ``src/<relative path>.txt`` for
    each image under ``images_dir`` (e.g. the ``labels/`` of ``gatepose label model``)."""
    if images_dir is None:
        return [(img, label_path(img)) for img in yolo_images(src)]
    root = Path(images_dir)
    if not root.is_dir():
        raise InputError(f"{root}: --images folder not found")
    if not src.is_dir():
        raise InputError(f"{src}: with --images, SRC is the folder of label TXT files")
    imgs = sorted((p for p in root.rglob("*") if p.suffix.lower() in IMG_EXT and p.is_file()
                   and not is_mask_name(p) and not any(q.startswith(".") for q in p.relative_to(root).parts)),
                  key=str)
    return [(img, (src / img.relative_to(root)).with_suffix(".txt")) for img in imgs]


def read_yolo(src: str | Path, images_dir: str | Path | None = None) -> list[RawImage]:
    """Images and gates (pixels) of a YOLO-pose folder or data.yaml (see module docstring).

    With ``images_dir``, ``src`` is a folder of label files mirroring the image folder
    (``src/a/b.txt`` for ``images_dir/a/b.jpg``). Raises InputError "file:line: field ..."
    for a malformed label line.
    """
    src = Path(src)
    if not src.exists():
        raise InputError(f"{src}: YOLO dataset not found")
    out = []
    for img, lab in _pairs(src, images_dir):
        w, h = check_size(img, None, str(img))
        gates = []
        if lab.is_file():
            for lineno, line in enumerate(lab.read_text(encoding="utf-8").splitlines(), start=1):
                if line.strip():
                    gates.append(_line(line.split(), w, h, f"{lab}:{lineno}"))
        out.append(RawImage(img, w, h, tuple(gates), str(lab if lab.is_file() else img)))
    if not out:
        raise InputError(f"{src}: no images found")
    return out
