"""Reader of CVAT for images 1.1 XML (``annotations.xml`` of a "CVAT for images" export).

Per ``<image id name width height>``, a gate is either

- a ``<skeleton label="gate">`` with four ``<points label="tl|tr|br|bl" points="x,y"
  outside="0|1" occluded="0|1">`` (names as in :mod:`.names`; ``outside="1"`` means
  not labelled, ``occluded="1"`` visibility 1), or
- a ``<points label="gate" points="x1,y1;x2,y2;x3,y3;x4,y4">`` with 4 points in tl, tr,
  br, bl order (``occluded="1"`` makes all four visibility 1).

Shapes of other labels are ignored; ``<image>`` elements without a gate are background
images.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from gatepose.dataset.imports.names import corner_index
from gatepose.dataset.imports.records import ImageFinder, RawGate, RawImage, check_size, parse_float
from gatepose.errors import InputError

__all__ = ["read_cvat"]


def _xy(text: str | None, where: str, field: str) -> list[tuple[float, float]]:
    pts = []
    for k, pair in enumerate((text or "").split(";")):
        xy = pair.split(",")
        if len(xy) != 2:
            raise InputError(f"{where}: field {field}: point {k + 1} is not 'x,y': {pair!r}")
        pts.append((parse_float(xy[0], where, f"{field}[{k}].x"), parse_float(xy[1], where, f"{field}[{k}].y")))
    return pts


def _flag(el: ET.Element, name: str) -> bool:
    return str(el.get(name, "0")).strip().lower() in ("1", "true")


def _skeleton(sk: ET.Element, where: str) -> RawGate:
    corners, vis, seen = np.zeros((4, 2)), np.zeros(4, dtype=int), set()
    for pt in sk.findall("points"):
        i = corner_index(pt.get("label", ""))
        if i is None:
            raise InputError(f"{where}: field points label: {pt.get('label')!r} is not a corner "
                             "(tl, tr, br, bl)")
        if i in seen:
            raise InputError(f"{where}: field points label: corner {pt.get('label')!r} given twice")
        seen.add(i)
        outside, text = _flag(pt, "outside"), pt.get("points")
        if text:
            pts = _xy(text, where, f"points[{pt.get('label')}]")
            if len(pts) != 1:
                raise InputError(f"{where}: field points[{pt.get('label')}]: expected one point, got {len(pts)}")
            corners[i] = pts[0]
        elif not outside:
            raise InputError(f"{where}: field points[{pt.get('label')}]: missing")
        vis[i] = 0 if outside else (1 if _flag(pt, "occluded") else 2)
    return RawGate(corners, vis, where)


def _points(el: ET.Element, where: str) -> RawGate:
    pts = _xy(el.get("points"), where, "points")
    if len(pts) != 4:
        raise InputError(f"{where}: field points: expected 4 points (tl;tr;br;bl), got {len(pts)}")
    v = 0 if _flag(el, "outside") else (1 if _flag(el, "occluded") else 2)
    return RawGate(np.array(pts, dtype=float), np.full(4, v), where)


def _gates(image: ET.Element, label: str, where: str) -> list[RawGate]:
    out = []
    for k, el in enumerate(image):
        if str(el.get("label", "")).lower() != label.lower():
            continue
        w = f"{where}, {el.tag} {k + 1}"
        if el.tag == "skeleton":
            out.append(_skeleton(el, w))
        elif el.tag == "points":
            out.append(_points(el, w))
    return out


def read_cvat(path: str | Path, images_dir: str | Path | None = None, label: str = "gate") -> list[RawImage]:
    """Images and gates of a CVAT for images 1.1 XML (pixels; see module docstring).

    Raises InputError naming the file and the image id for a missing image, a malformed
    point or a skeleton whose points are not the four corners.
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise InputError(f"{path}: CVAT XML not found") from None
    except ET.ParseError as e:
        raise InputError(f"{path}: not an XML file ({e})") from None
    if root.tag != "annotations":
        raise InputError(f"{path}: not a CVAT XML (root <{root.tag}>, expected <annotations>)")
    finder = ImageFinder(path.parent, images_dir)
    out = []
    for k, im in enumerate(root.iter("image")):
        where = f"{path}: image id {im.get('id', f'#{k}')}"
        name = im.get("name")
        if not name:
            raise InputError(f"{where}: field name: missing")
        gates = _gates(im, label, where)
        p = finder.require(name, where)
        declared = (int(parse_float(im.get("width", "0"), where, "width")),
                    int(parse_float(im.get("height", "0"), where, "height")))
        w, h = check_size(p, declared, where)
        out.append(RawImage(p, w, h, tuple(gates), where))
    return out
