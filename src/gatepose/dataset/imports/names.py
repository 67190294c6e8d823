"""Corner names as annotation tools spell them -> our order tl, tr, br, bl."""

from __future__ import annotations

import re
from typing import Sequence

__all__ = ["corner_index", "corner_order"]

_ALIASES = {
    0: ("tl", "topleft", "lefttop", "upperleft", "ul"),
    1: ("tr", "topright", "righttop", "upperright", "ur"),
    2: ("br", "bottomright", "rightbottom", "lowerright", "lr"),
    3: ("bl", "bottomleft", "leftbottom", "lowerleft", "ll"),
}
_INDEX = {a: i for i, names in _ALIASES.items() for a in names}


def corner_index(name: str) -> int | None:
    """0..3 for a corner name (``tl``, ``Top_Left``, ``top-left``, ...; case-insensitive), else None."""
    return _INDEX.get(re.sub(r"[^a-z]", "", str(name).lower()))


def corner_order(names: Sequence[str]) -> list[int]:
    """Our corner index of each of 4 keypoint names; by order (0, 1, 2, 3) unless all four
    names are known corner names, each once."""
    idx = [corner_index(n) for n in names]
    if len(idx) == 4 and None not in idx and sorted(idx) == [0, 1, 2, 3]:
        return [int(i) for i in idx]
    return [0, 1, 2, 3]
