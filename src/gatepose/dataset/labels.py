"""YOLO-pose label TXT files of the TII dataset: strict reader, atomic writer.

One line per gate (``docs/dataset.md``), all values normalised by the image size:

``0 cx cy w h tlx tly tlv trx try trv brx bry brv blx bly blv``

- class 0 (the only class), box centre and size, then the four inner corners tl, tr, br,
  bl **as seen in the image**, each ``x y v`` with COCO visibility (0 outside the image,
  then ``x = y = 0``; 1 occluded; 2 visible). This is Ultralytics' YOLO-pose layout with
  ``kpt_shape: [4, 3]`` and ``flip_idx: [1, 0, 3, 2]``.

The reader is strict: a wrong field count, a non-number or non-finite number, a
coordinate outside [0, 1], a non-integer class or a visibility outside {0, 1, 2} raises
:class:`gatepose.errors.InputError` naming file, line and field.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from gatepose.atomic import atomic_write_text
from gatepose.containers import GateLabel
from gatepose.errors import InputError
from gatepose.gate import CORNER_NAMES, FLIP_LR

__all__ = ["FIELD_NAMES", "N_FIELDS", "FLIP_IDX", "KEYPOINT_NAMES", "read_text_file", "read_labels", "parse_label_line",
           "format_label_line", "write_labels", "atomic_write_text"]

KEYPOINT_NAMES = CORNER_NAMES
#: Keypoint permutation of a horizontal image flip (Ultralytics ``flip_idx``).
FLIP_IDX = FLIP_LR
#: Field names of one label line, in file order.
FIELD_NAMES = ("class", "cx", "cy", "w", "h") + tuple(
    f"{k}_{c}" for k in KEYPOINT_NAMES for c in ("x", "y", "v"))
N_FIELDS = len(FIELD_NAMES)  # 17


def parse_label_line(line: str, width: int = 640, height: int = 480, *, where: str = "<line>") -> GateLabel:
    """One label line -> :class:`GateLabel` in pixels.

    ``where`` prefixes error messages (``"file:line"``). Raises InputError on any defect.
    """
    parts = line.split()
    if len(parts) != N_FIELDS:
        raise InputError(f"{where}: expected {N_FIELDS} fields "
                         f"(class cx cy w h then x y v for tl tr br bl), got {len(parts)}")
    values = []
    for i, (tok, name) in enumerate(zip(parts, FIELD_NAMES)):
        try:
            v = float(tok)
        except ValueError:
            raise InputError(f"{where}: field {i + 1} ({name}): not a number: {tok!r}") from None
        if not math.isfinite(v):
            raise InputError(f"{where}: field {i + 1} ({name}): not finite: {tok!r}")
        if name == "class":
            if v != int(v) or v < 0:
                raise InputError(f"{where}: field 1 (class): must be a non-negative integer, got {tok!r}")
        elif name.endswith("_v"):
            if v not in (0.0, 1.0, 2.0):
                raise InputError(f"{where}: field {i + 1} ({name}): visibility must be 0, 1 or 2, got {tok!r}")
        elif not 0.0 <= v <= 1.0:
            raise InputError(f"{where}: field {i + 1} ({name}): coordinate outside [0, 1]: {tok!r}")
        values.append(v)
    a = np.asarray(values)
    scale_xy = np.array([width, height], dtype=float)
    box = a[1:5] * np.array([width, height, width, height], dtype=float)
    kp = a[5:].reshape(4, 3)
    return GateLabel(box_xywh=box, corners_px=kp[:, :2] * scale_xy, visibility=kp[:, 2].astype(int),
                     class_id=int(a[0]))


def read_text_file(path: str | Path, what: str, encoding: str = "utf-8") -> str:
    """The text of ``path``; InputError naming it when it is missing or not text (``what``:
    how the message calls it, e.g. "label file")."""
    path = Path(path)
    try:
        return path.read_text(encoding=encoding)
    except FileNotFoundError:
        raise InputError(f"{path}: {what} not found") from None
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a text file ({e.reason})") from None


def read_labels(path: str | Path, width: int = 640, height: int = 480) -> list[GateLabel]:
    """Read a label TXT into a list of :class:`GateLabel` (pixels; ``gate_id`` -1).

    Blank lines are ignored. ``width``/``height`` (px) undo the normalisation.
    Raises InputError naming the file, the 1-based line and field of the first defect.
    """
    path = Path(path)
    text = read_text_file(path, "label file")
    labels = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if line.strip():
            labels.append(parse_label_line(line, width, height, where=f"{path}:{lineno}"))
    return labels


_LINE_FMT = "%d " + " ".join(["%.6f"] * 4) + " " + " ".join(["%.6f %.6f %d"] * 4)


def format_label_line(label: GateLabel, width: int = 640, height: int = 480) -> str:
    """The label line of one :class:`GateLabel` (pixels -> normalised, 6 decimals).

    Corners with visibility 0 are written as ``0 0 0``. Values are clipped to [0, 1]
    (a visible corner lies in ``[0, width)``, so clipping only removes rounding noise).
    """
    # plain Python floats: numpy on 4-element arrays costs more than it saves here
    cx, cy, w, h = label.box_xywh.tolist()
    vals = [int(label.class_id), _clip01(cx / width), _clip01(cy / height), _clip01(w / width), _clip01(h / height)]
    for (x, y), v in zip(label.corners_px.tolist(), label.visibility.tolist()):
        vals += [_clip01(x / width), _clip01(y / height), v] if v else [0.0, 0.0, 0]
    return _LINE_FMT % tuple(vals)


def _clip01(v: float) -> float:
    return 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)


def write_labels(path: str | Path, labels: Iterable[GateLabel], width: int = 640, height: int = 480) -> Path:
    """Write labels (pixels) to a YOLO-pose TXT atomically; an empty list writes an empty file.

    Returns the path. An empty file means "no gate in this image" (a background image).
    """
    lines = [format_label_line(lb, width, height) for lb in labels]
    atomic_write_text(path, "".join(line + "\n" for line in lines))
    return Path(path)


def labels_to_array(labels: Sequence[GateLabel], width: int = 640, height: int = 480) -> np.ndarray:
    """Labels as a normalised (L, 17) array in file layout (class, box, corners x y v)."""
    rows = [np.array(format_label_line(lb, width, height).split(), dtype=float) for lb in labels]
    return np.stack(rows) if rows else np.zeros((0, N_FIELDS))
