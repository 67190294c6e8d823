"""Reader of a corners CSV: ``image,tl_x,tl_y,tr_x,tr_y,br_x,br_y,bl_x,bl_y`` (pixels).

One row per gate, an image may have several rows; a header line is optional (a first
line whose coordinates are not numbers); blank lines are skipped. Only the images named
in the rows are imported (an image without a row is not known to have no gate).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from gatepose.dataset.labels import read_text_file
from gatepose.dataset.imports.records import ImageFinder, RawGate, RawImage, check_size, parse_float
from gatepose.errors import InputError

__all__ = ["CSV_FIELDS", "read_corners_csv"]

CSV_FIELDS = ("image", "tl_x", "tl_y", "tr_x", "tr_y", "br_x", "br_y", "bl_x", "bl_y")


def _is_header(row: list[str]) -> bool:
    def num(t: str) -> bool:
        try:
            float(t)
            return True
        except ValueError:
            return False

    return len(row) > 1 and not any(num(t) for t in row[1:])


def _rows(path: Path) -> list[tuple[int, list[str]]]:
    text = read_text_file(path, "corners CSV", encoding="utf-8-sig")
    out = []
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        row = [t.strip() for t in row]
        if not any(row) or (lineno == 1 and _is_header(row)) or row[0].startswith("#"):
            continue
        out.append((lineno, row))
    return out


def read_corners_csv(path: str | Path, images_dir: str | Path | None = None) -> list[RawImage]:
    """The images and gates of a corners CSV (all corners visibility 2, pixels).

    Images are looked up in ``images_dir`` or next to the CSV (see ``ImageFinder``).
    Raises InputError "file:line: ..." for a wrong field count, a non-number (naming
    the field) or a row whose image is missing.
    """
    path = Path(path)
    finder = ImageFinder(path.parent, images_dir)
    gates: dict[Path, list[RawGate]] = {}
    for lineno, row in _rows(path):
        where = f"{path}:{lineno}"
        if len(row) != len(CSV_FIELDS):
            raise InputError(f"{where}: expected {len(CSV_FIELDS)} fields ({','.join(CSV_FIELDS)}), "
                             f"got {len(row)}")
        vals = [parse_float(t, where, name) for t, name in zip(row[1:], CSV_FIELDS[1:])]
        img = finder.require(row[0], where)
        gates.setdefault(img, []).append(RawGate(np.array(vals).reshape(4, 2), np.full(4, 2), where))
    out = []
    for img, gs in gates.items():
        w, h = check_size(img, None, gs[0].where)
        out.append(RawImage(img, w, h, tuple(gs), gs[0].where))
    return out
