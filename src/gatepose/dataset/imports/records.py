"""What every label reader returns: images with their gates as labelled (pixels, raw).

The readers (``corners_csv``, ``coco``, ``cvat``, ``yolo``) only parse; everything that
judges a label (corners outside the image, duplicates, boxes) happens once, in
``gatepose.dataset.imports.build``, on these records.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.errors import InputError

__all__ = ["RawGate", "RawImage", "ImageFinder", "image_size", "parse_float", "IMG_EXT",
           "is_mask_name"]

IMG_EXT = (".jpg", ".jpeg", ".png", ".bmp")
_LS_PREFIX = re.compile(r"^[0-9a-f]{8}-")  # Label Studio prefixes uploads with 8 hex digits


@dataclass(frozen=True)
class RawGate:
    """One gate as the source labelled it.

    ``corners_px`` (4, 2) tl, tr, br, bl in pixels, possibly outside the image;
    ``visibility`` (4,) 2 visible, 1 occluded, 0 not labelled (then the coordinates are
    meaningless); ``where`` names the source ("corners.csv:12", "ann.json: annotation
    id 7"); ``box_xyxy`` (4,) px when the source carries a box that is kept (YOLO).
    """

    corners_px: np.ndarray
    visibility: np.ndarray
    where: str
    box_xyxy: np.ndarray | None = None


@dataclass(frozen=True)
class RawImage:
    """One labelled image: the source file, its size (px) and its gates (maybe none)."""

    path: Path
    width: int
    height: int
    gates: tuple[RawGate, ...]
    where: str


def parse_float(token: str, where: str, field: str) -> float:
    """``float(token)``, or InputError "where: field <field>: not a number: 'x'"."""
    try:
        v = float(token)
    except (TypeError, ValueError):
        raise InputError(f"{where}: field {field}: not a number: {token!r}") from None
    if not np.isfinite(v):
        raise InputError(f"{where}: field {field}: not finite: {token!r}")
    return v


def is_mask_name(path: Path) -> bool:
    """True for mask files (``mask_<stem>.*``, ``<stem>_mask.*``), never dataset images."""
    s = path.stem.lower()
    return s.startswith("mask_") or s.endswith("_mask")


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) px of an image file, read from its header where Pillow can."""
    try:
        from PIL import Image

        with Image.open(path) as im:
            return int(im.size[0]), int(im.size[1])
    except ImportError:
        pass
    except Exception:  # not an image Pillow reads: let OpenCV try
        pass
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: cannot read image")
    return int(img.shape[1]), int(img.shape[0])


class ImageFinder:
    """Finds the image a label names: in ``images_dir`` if given, else next to the label
    file, in its ``images/`` folder or in ``../images/`` (CVAT / Label Studio exports).

    A name is tried as given (relative or absolute), then by its base name, then without
    a Label Studio upload prefix (``1a2b3c4d-``).
    """

    def __init__(self, label_dir: Path, images_dir: str | Path | None = None):
        if images_dir is not None:
            images_dir = Path(images_dir)
            if not images_dir.is_dir():
                raise InputError(f"{images_dir}: --images folder not found")
            self.roots: Sequence[Path] = (images_dir,)
        else:
            self.roots = (label_dir, label_dir / "images", label_dir.parent / "images")

    def find(self, name: str) -> Path | None:
        """The image file for ``name``, or None."""
        p = Path(name.replace("\\", "/"))
        if p.is_absolute():
            return p if p.is_file() else None
        base = p.name
        tries = [p, Path(base)]
        if _LS_PREFIX.match(base):
            tries.append(Path(_LS_PREFIX.sub("", base)))
        for root in self.roots:
            for t in tries:
                q = root / t
                if q.is_file():
                    return q
        return None

    def require(self, name: str, where: str) -> Path:
        """:meth:`find`, or InputError "where: image 'name' not found (looked in ...)"."""
        p = self.find(name)
        if p is None:
            roots = ", ".join(str(r) for r in self.roots if r.is_dir()) or str(self.roots[0])
            raise InputError(f"{where}: image {name!r} not found (looked in {roots})")
        return p


def check_size(path: Path, declared: tuple[int, int] | None, where: str) -> tuple[int, int]:
    """The image's real size; InputError if the label file declares another one."""
    wh = image_size(path)
    if declared and all(declared) and tuple(declared) != wh:
        raise InputError(f"{where}: declares {declared[0]}x{declared[1]} px but {path.name} is "
                         f"{wh[0]}x{wh[1]}")
    return wh
