"""Review of model-made labels: how doubtful each gate is, and exports for the labelling tools.

:func:`gatepose.labelling.model_assisted.label_with_model` turns every gate the detector
finds into a :class:`GateRecord`; this module ranks them and writes what a reviewer
needs (``docs/real-images.md``, "Auto-labelling with review"):

- :func:`review_rows`: one :class:`ReviewRow` per gate, most doubtful first;
- :func:`coco_review_dict`: COCO keypoints JSON (CVAT and Label Studio import it);
- :func:`cvat_xml`: CVAT for images 1.1 XML (one ``<skeleton label="gate">`` per gate);
- :func:`contact_sheet`: a grid of crops of the most doubtful gates (BGR image).

Corner quality ``q`` (4,) of a gate, in [0, 1]: the refiner's ``corner_quality`` when a
refinement ran (0 = the refiner did not place that corner, it kept the network's), else
(``--refine none``) the pose head's corner confidence ``corner_conf``.

**Doubt** of a gate, in [0, 1]: the chance that something about it is wrong if each of
these were an independent chance of error::

    doubt = 1 - (1 - d_score) * (1 - d_corner) * (1 - d_edge) * (1 - d_overlap)

    d_score   = 1 - score                       (detector score)
    d_corner  = 1 - min(q over corners in the image)   (1 when no corner is in the image)
    d_edge    = edge_doubt (0.25) when a corner lies outside the image or within
                edge_margin_px (3 px) of its border, else 0
    d_overlap = the largest box IoU with another gate of the same image

A gate is *doubtful* when ``doubt >= doubt_threshold`` (0.5). Its reasons (each listed
when it applies, so a reviewer knows what to look at): ``low score`` (score <
``low_score``), ``corner not placed (tl,...)`` (a refinement ran and left an in-image
corner where the network put it), ``low corner confidence (...)`` (0 < q < ``low_quality``),
``corner outside image (...)``, ``corner near image edge (...)``, ``overlapping gates``
(IoU > ``overlap_iou``). Rows are sorted by doubt (highest first), then score (lowest
first), image and gate index, so the order is deterministic.

Exports use the conventions ``gatepose dataset import --format coco|cvat`` reads back:
COCO ``categories[0].keypoints == ["tl", "tr", "br", "bl"]``, v = 2 visible, 1 occluded,
0 outside the image (x = y = 0), ``bbox`` [x, y, w, h] px (the detector's box), image
``file_name`` = path relative to the source folder; CVAT image ``name`` = the same
relative path, skeleton label ``gate`` with points ``tl``/``tr``/``br``/``bl``,
``outside="1"`` for corners outside the image, ``occluded="1"`` for v = 1.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence
from xml.etree import ElementTree as ET

import numpy as np

from gatepose.atomic import atomic_write_bytes, atomic_write_text
from gatepose.containers import Detection, GateLabel
from gatepose.dataset.labels import KEYPOINT_NAMES

__all__ = ["ReviewConfig", "GateRecord", "ReviewRow", "corner_quality", "gate_doubt", "review_rows",
           "write_review_csv", "coco_review_dict", "write_coco_review", "cvat_xml", "write_cvat_xml",
           "contact_sheet", "write_contact_sheet", "CORNER_COLOURS_BGR", "REVIEW_CSV_FIELDS"]

#: Corner colours of the contact sheet (BGR): tl red, tr green, br blue, bl yellow.
CORNER_COLOURS_BGR = ((0, 0, 255), (0, 200, 0), (255, 64, 0), (0, 220, 255))

REVIEW_CSV_FIELDS = ("rank", "image", "gate", "score", "min_corner_quality", "doubt", "reasons",
                     "x1", "y1", "x2", "y2")


@dataclass(frozen=True)
class ReviewConfig:
    """Thresholds of the doubt value and its reasons (module docstring).

    Attributes:
        doubt_threshold: a gate with ``doubt >= this`` is counted as doubtful.
        low_score: reason ``low score`` below this detector score.
        low_quality: reason ``low corner confidence`` for an in-image corner with
            ``0 < q < this``.
        edge_margin_px: reason ``corner near image edge`` within this many pixels of the
            border (the real labels of the shared set put corners a pixel outside).
        edge_doubt: ``d_edge`` of a gate with a corner near the edge or outside.
        overlap_iou: reason ``overlapping gates`` above this box IoU.
    """

    doubt_threshold: float = 0.5
    low_score: float = 0.5
    low_quality: float = 0.5
    edge_margin_px: float = 3.0
    edge_doubt: float = 0.25
    overlap_iou: float = 0.1

    def __post_init__(self) -> None:
        from gatepose.errors import ConfigError

        for name in ("doubt_threshold", "low_score", "low_quality", "edge_doubt", "overlap_iou"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ConfigError(f"{name} must be in [0, 1], got {v!r}")
        if not (isinstance(self.edge_margin_px, (int, float)) and self.edge_margin_px >= 0):
            raise ConfigError(f"edge_margin_px must be >= 0, got {self.edge_margin_px!r}")


@dataclass(frozen=True)
class GateRecord:
    """One gate the model found in one image.

    ``image``: path relative to the source folder (POSIX), ``gate``: index in the image
    (detector order, best first), ``width``/``height``: image size (px), ``detection``:
    the (refined) :class:`Detection` in pixels, ``label``: its :class:`GateLabel` (the
    line of the label TXT), ``refined``: whether a refinement ran (what ``q`` means).
    """

    image: str
    gate: int
    width: int
    height: int
    detection: Detection
    label: GateLabel
    refined: bool


@dataclass(frozen=True)
class ReviewRow:
    """One row of ``review.csv``: a gate, its doubt and the reasons."""

    rank: int
    image: str
    gate: int
    score: float
    min_corner_quality: float
    doubt: float
    reasons: tuple[str, ...]
    box_xyxy: tuple[float, float, float, float]
    corner_quality: tuple[float, float, float, float] = field(repr=False, default=(0.0, 0.0, 0.0, 0.0))

    def to_dict(self) -> dict:
        return {"rank": self.rank, "image": self.image, "gate": self.gate, "score": round(self.score, 6),
                "min_corner_quality": round(self.min_corner_quality, 6), "doubt": round(self.doubt, 6),
                "reasons": list(self.reasons), "box_xyxy": [round(v, 3) for v in self.box_xyxy],
                "corner_quality": [round(v, 6) for v in self.corner_quality]}


# ------------------------------------------------------------------ doubt
def corner_quality(detection: Detection, refined: bool) -> np.ndarray:
    """Corner quality ``q`` (4,) in [0, 1]: ``corner_quality`` if ``refined`` else ``corner_conf`` (NaN -> 0)."""
    q = np.asarray(detection.corner_quality if refined else detection.corner_conf, dtype=float)
    return np.clip(np.nan_to_num(q, nan=0.0), 0.0, 1.0)


def _names(mask: np.ndarray) -> str:
    return ",".join(n for n, m in zip(KEYPOINT_NAMES, mask) if m)


def gate_doubt(record: GateRecord, max_iou: float = 0.0, config: ReviewConfig | None = None
               ) -> tuple[float, tuple[str, ...], np.ndarray]:
    """``(doubt, reasons, q (4,))`` of one gate (module docstring); ``max_iou``: its largest box
    IoU with another gate of the same image."""
    cfg = config or ReviewConfig()
    det, vis = record.detection, record.label.visibility
    q = corner_quality(det, record.refined)
    c = np.asarray(det.corners_px, dtype=float)
    inside = vis > 0
    finite = np.all(np.isfinite(c), axis=1)
    m = cfg.edge_margin_px
    near = inside & finite & ((c[:, 0] < m) | (c[:, 1] < m) | (c[:, 0] > record.width - 1 - m)
                              | (c[:, 1] > record.height - 1 - m))
    outside = ~inside
    d_score = 1.0 - float(np.clip(det.score, 0.0, 1.0))
    d_corner = 1.0 - float(q[inside].min()) if inside.any() else 1.0
    d_edge = cfg.edge_doubt if (near.any() or outside.any()) else 0.0
    d_overlap = float(np.clip(max_iou, 0.0, 1.0))
    doubt = 1.0 - (1.0 - d_score) * (1.0 - d_corner) * (1.0 - d_edge) * (1.0 - d_overlap)
    reasons = []
    if det.score < cfg.low_score:
        reasons.append("low score")
    not_placed = inside & (q <= 0) if record.refined else np.zeros(4, bool)
    if not_placed.any():
        reasons.append(f"corner not placed ({_names(not_placed)})")
    low = inside & ~not_placed & (q < cfg.low_quality)
    if low.any():
        reasons.append(f"low corner confidence ({_names(low)})")
    if outside.any():
        reasons.append(f"corner outside image ({_names(outside)})")
    if near.any():
        reasons.append(f"corner near image edge ({_names(near)})")
    if max_iou > cfg.overlap_iou:
        reasons.append("overlapping gates")
    return float(np.clip(doubt, 0.0, 1.0)), tuple(reasons), q


def _max_iou_per_gate(boxes: np.ndarray) -> np.ndarray:
    """(N,) largest IoU of each box (N, 4) xyxy with another one."""
    from gatepose.boxes import box_iou_matrix

    if len(boxes) < 2:
        return np.zeros(len(boxes))
    iou = box_iou_matrix(boxes, boxes)
    np.fill_diagonal(iou, 0.0)
    return iou.max(axis=1)


def review_rows(records: Sequence[GateRecord], config: ReviewConfig | None = None) -> list[ReviewRow]:
    """One :class:`ReviewRow` per record, most doubtful first (ranks 1..N)."""
    by_image: dict[str, list[int]] = {}
    for i, r in enumerate(records):
        by_image.setdefault(r.image, []).append(i)
    max_iou = np.zeros(len(records))
    for idx in by_image.values():
        boxes = np.stack([np.asarray(records[i].label.box_xyxy, float) for i in idx])
        max_iou[idx] = _max_iou_per_gate(boxes)
    unsorted = []
    for i, r in enumerate(records):
        doubt, reasons, q = gate_doubt(r, max_iou[i], config)
        inside = r.label.visibility > 0
        qmin = float(q[inside].min()) if inside.any() else 0.0
        unsorted.append((doubt, r, reasons, q, qmin))
    unsorted.sort(key=lambda t: (-t[0], t[1].detection.score, t[1].image, t[1].gate))
    return [ReviewRow(k + 1, r.image, r.gate, float(r.detection.score), qmin, doubt, reasons,
                      tuple(float(v) for v in r.label.box_xyxy), tuple(float(v) for v in q))
            for k, (doubt, r, reasons, q, qmin) in enumerate(unsorted)]


def write_review_csv(path: str | Path, rows: Sequence[ReviewRow]) -> Path:
    """``review.csv`` (columns :data:`REVIEW_CSV_FIELDS`; reasons joined by ``"; "``), atomic."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(REVIEW_CSV_FIELDS)
    for r in rows:
        w.writerow([r.rank, r.image, r.gate, f"{r.score:.4f}", f"{r.min_corner_quality:.4f}", f"{r.doubt:.4f}",
                    "; ".join(r.reasons), *(f"{v:.2f}" for v in r.box_xyxy)])
    return atomic_write_text(path, buf.getvalue())


# ------------------------------------------------------------------ COCO
def coco_review_dict(images: Sequence[dict], records: Sequence[GateRecord],
                     rows: Sequence[ReviewRow] | None = None) -> dict:
    """COCO keypoints dict (:func:`gatepose.dataset.coco.coco_keypoints_dict`) of ``records``.

    ``images``: ``{"file_name", "width", "height"}`` per image (ids 1..N in this order;
    every image, with gates or not). Each annotation carries the extra fields ``score``,
    ``corner_quality`` (4 floats, the ``q`` of the module docstring) and, with ``rows``,
    ``doubt`` and ``reasons``.
    """
    from gatepose.dataset.coco import coco_keypoints_dict

    index = {im["file_name"]: i for i, im in enumerate(images)}
    per_image: list[list[GateRecord]] = [[] for _ in images]
    for r in records:
        per_image[index[r.image]].append(r)
    d = coco_keypoints_dict([{"id": i + 1, **im} for i, im in enumerate(images)],
                            [[r.label for r in recs] for recs in per_image])
    info = {(r.image, r.gate): r for r in rows or ()}
    flat = [r for recs in per_image for r in recs]
    for ann, rec in zip(d["annotations"], flat):
        ann["score"] = round(float(rec.detection.score), 6)
        ann["corner_quality"] = [round(float(v), 6) for v in corner_quality(rec.detection, rec.refined)]
        row = info.get((rec.image, rec.gate))
        if row is not None:
            ann["doubt"] = round(row.doubt, 6)
            ann["reasons"] = list(row.reasons)
    d["info"] = {"description": "gatepose auto labels (gatepose label model): review before training",
                 "version": "1.0"}
    return d


def write_coco_review(path: str | Path, images: Sequence[dict], records: Sequence[GateRecord],
                      rows: Sequence[ReviewRow] | None = None) -> Path:
    """Write :func:`coco_review_dict` as JSON (atomic)."""
    return atomic_write_text(path, json.dumps(coco_review_dict(images, records, rows)))


# ------------------------------------------------------------------ CVAT
_SVG_XY = ((25.0, 25.0), (75.0, 25.0), (75.0, 75.0), (25.0, 75.0))  # tl tr br bl on a 100 x 100 canvas


def _skeleton_svg() -> str:
    """The label's ``<svg>`` text as CVAT's skeleton constructor writes it: edges, then nodes."""
    parts = []
    for a in range(4):
        b = (a + 1) % 4
        (x1, y1), (x2, y2) = _SVG_XY[a], _SVG_XY[b]
        parts.append(f'<line x1="{x1}" y1="{y1}" x2="{x2}" y2="{y2}" stroke="black" data-type="edge" '
                     f'data-node-from="{a + 1}" stroke-width="0.5" data-node-to="{b + 1}"></line>')
    for k, name in enumerate(KEYPOINT_NAMES):
        x, y = _SVG_XY[k]
        parts.append(f'<circle r="1.5" stroke="black" fill="#b3b3b3" cx="{x}" cy="{y}" stroke-width="0.1" '
                     f'data-type="element node" data-element-id="{k + 1}" data-node-id="{k + 1}" '
                     f'data-label-name="{name}"></circle>')
    return "".join(parts)


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib) -> ET.Element:
    e = ET.SubElement(parent, tag, {k: str(v) for k, v in attrib.items()})
    if text is not None:
        e.text = str(text)
    return e


def _fmt(v: float) -> str:
    return f"{float(v):.3f}"


def cvat_xml(images: Sequence[dict], records: Sequence[GateRecord], task_name: str = "gatepose auto labels") -> str:
    """CVAT for images 1.1 XML of ``records`` (``images`` as in :func:`coco_review_dict`).

    Image ids are 0..N-1 in the order of ``images`` (give them sorted by name: CVAT's
    ids are the lexical order). Each gate: ``<skeleton label="gate" source="auto">`` with
    four ``<points label="tl|tr|br|bl" points="x,y" outside occluded>`` (an outside
    corner keeps the detector's position clipped into the image, so a reviewer who
    switches it back on finds it near the border) and ``<attribute name="score">``.
    """
    root = ET.Element("annotations")
    _sub(root, "version", "1.1")
    meta = _sub(root, "meta")
    task = _sub(meta, "task")
    _sub(task, "id", 0)
    _sub(task, "name", task_name)
    _sub(task, "size", len(images))
    _sub(task, "mode", "annotation")
    _sub(task, "overlap", 0)
    _sub(task, "bugtracker", "")
    _sub(task, "flipped", "False")
    labels = _sub(task, "labels")
    gate = _sub(labels, "label")
    _sub(gate, "name", "gate")
    _sub(gate, "type", "skeleton")
    attrs = _sub(gate, "attributes")
    a = _sub(attrs, "attribute")
    _sub(a, "name", "score")
    _sub(a, "mutable", "False")
    _sub(a, "input_type", "text")
    _sub(a, "default_value", "")
    _sub(a, "values", "")
    _sub(gate, "svg", _skeleton_svg())
    for name in KEYPOINT_NAMES:
        lb = _sub(labels, "label")
        _sub(lb, "name", name)
        _sub(lb, "type", "points")
        _sub(lb, "attributes")
        _sub(lb, "parent", "gate")
    per_image: dict[str, list[GateRecord]] = {}
    for r in records:
        per_image.setdefault(r.image, []).append(r)
    for i, im in enumerate(images):
        e = _sub(root, "image", id=i, name=im["file_name"], width=int(im["width"]), height=int(im["height"]))
        for r in per_image.get(im["file_name"], ()):
            sk = _sub(e, "skeleton", label="gate", source="auto", z_order=0)
            c = np.nan_to_num(np.asarray(r.detection.corners_px, float))
            c = np.clip(c, 0.0, [r.width - 1, r.height - 1])
            for k, name in enumerate(KEYPOINT_NAMES):
                v = int(r.label.visibility[k])
                xy = r.label.corners_px[k] if v > 0 else c[k]
                _sub(sk, "points", label=name, source="auto", outside=int(v == 0), occluded=int(v == 1),
                     points=f"{_fmt(xy[0])},{_fmt(xy[1])}", z_order=0)
            _sub(sk, "attribute", f"{float(r.detection.score):.4f}", name="score")
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_cvat_xml(path: str | Path, images: Sequence[dict], records: Sequence[GateRecord],
                   task_name: str = "gatepose auto labels") -> Path:
    """Write :func:`cvat_xml` (atomic)."""
    return atomic_write_text(path, cvat_xml(images, records, task_name))


# ------------------------------------------------------------------ contact sheet
def _tile(image: np.ndarray, row: ReviewRow, record: GateRecord, tile_px: int, margin: float) -> np.ndarray:
    import cv2

    band = 34
    out = np.full((tile_px + band, tile_px, 3), 40, np.uint8)
    H, W = image.shape[:2]
    x1, y1, x2, y2 = row.box_xyxy
    mw, mh = margin * (x2 - x1) + 4, margin * (y2 - y1) + 4
    cx1, cy1 = int(max(0, math.floor(x1 - mw))), int(max(0, math.floor(y1 - mh)))
    cx2, cy2 = int(min(W, math.ceil(x2 + mw))), int(min(H, math.ceil(y2 + mh)))
    if cx2 > cx1 and cy2 > cy1:
        crop = image[cy1:cy2, cx1:cx2]
        s = tile_px / max(crop.shape[0], crop.shape[1])
        nw, nh = max(1, round(crop.shape[1] * s)), max(1, round(crop.shape[0] * s))
        interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
        small = cv2.resize(crop, (nw, nh), interpolation=interp)
        ox, oy = (tile_px - nw) // 2, band + (tile_px - nh) // 2
        out[oy:oy + nh, ox:ox + nw] = small
        c = np.asarray(record.detection.corners_px, float)
        vis = record.label.visibility
        area = out[band:]  # a view: drawing is clipped to the crop area, the text band stays clean
        pts = (c - [cx1, cy1]) * s + [ox, oy - band]
        poly = np.round(pts[np.isfinite(pts).all(1)]).astype(np.int32)
        if len(poly) >= 2:
            cv2.polylines(area, [poly], True, (255, 255, 255), 1, cv2.LINE_AA)
        for k in range(4):
            if not np.all(np.isfinite(pts[k])):
                continue
            p = tuple(int(round(v)) for v in pts[k])
            if vis[k] == 0:
                cv2.drawMarker(area, p, CORNER_COLOURS_BGR[k], cv2.MARKER_TILTED_CROSS, 9, 1, cv2.LINE_AA)
            else:
                cv2.circle(area, p, 4, CORNER_COLOURS_BGR[k], -1 if vis[k] == 2 else 1, cv2.LINE_AA)
    cv2.putText(out, f"{row.rank}. doubt {row.doubt:.2f} score {row.score:.2f}", (3, 13),
                cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 1, cv2.LINE_AA)
    name = f"{row.image} #{row.gate}"
    if len(name) > 34:
        name = "..." + name[-31:]
    cv2.putText(out, name, (3, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.36, (200, 200, 200), 1, cv2.LINE_AA)
    return out


def contact_sheet(rows: Sequence[ReviewRow], records: Sequence[GateRecord], read_image, n: int = 24,
                  cols: int = 6, tile_px: int = 192, margin: float = 0.2) -> np.ndarray | None:
    """(H, W, 3) uint8 BGR grid of the first ``n`` ``rows`` (most doubtful first), or None if none.

    Each tile: the gate's box plus ``margin`` of its size on each side, scaled to
    ``tile_px``, corners in :data:`CORNER_COLOURS_BGR` (filled: visible, ring: occluded,
    cross: outside the image, at the detector's position) joined by a white outline, and
    a band with rank, doubt, score, image and gate index. ``read_image(name) -> BGR or
    None`` loads an image by its relative name (each one read once).
    """
    import cv2

    rows = list(rows)[: max(0, int(n))]
    if not rows:
        return None
    rec = {(r.image, r.gate): r for r in records}
    cache: dict[str, np.ndarray | None] = {}
    tiles = []
    for row in rows:
        if row.image not in cache:
            cache[row.image] = read_image(row.image)
        img = cache[row.image]
        if img is None:
            img = np.zeros((max(1, rec[(row.image, row.gate)].height), max(1, rec[(row.image, row.gate)].width), 3),
                           np.uint8)
        tiles.append(_tile(img, row, rec[(row.image, row.gate)], tile_px, margin))
    cols = max(1, min(cols, len(tiles)))
    th, tw = tiles[0].shape[:2]
    nrows = -(-len(tiles) // cols)
    legend_h = 22
    sheet = np.full((legend_h + nrows * (th + 4) + 4, cols * (tw + 4) + 4, 3), 20, np.uint8)
    x = 6
    for k, name in enumerate(KEYPOINT_NAMES):
        cv2.circle(sheet, (x + 5, 11), 5, CORNER_COLOURS_BGR[k], -1, cv2.LINE_AA)
        cv2.putText(sheet, name, (x + 14, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
        x += 44
    cv2.putText(sheet, "filled visible, ring occluded, x outside", (x + 6, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                (200, 200, 200), 1, cv2.LINE_AA)
    for i, t in enumerate(tiles):
        r, c = divmod(i, cols)
        y0, x0 = legend_h + 4 + r * (th + 4), 4 + c * (tw + 4)
        sheet[y0:y0 + th, x0:x0 + tw] = t
    return sheet


def write_contact_sheet(path: str | Path, sheet: np.ndarray) -> Path:
    """Write a contact sheet image as PNG (atomic)."""
    import cv2

    ok, buf = cv2.imencode(".png", sheet)
    if not ok:  # pragma: no cover - OpenCV always encodes uint8 BGR
        raise RuntimeError("PNG encoding failed")
    return atomic_write_bytes(path, buf.tobytes())
