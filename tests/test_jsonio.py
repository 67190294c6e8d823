"""jsonio: one sanitiser (numpy, paths, NaN, result objects) and an atomic JSON writer."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gatepose.jsonio import to_jsonable, write_json


@dataclass
class _Result:
    values: np.ndarray
    path: Path
    extra: dict = field(default_factory=dict)
    _private: int = 0


class _WithToDict:
    def to_dict(self):
        return {"a": (np.float32(1.5), float("nan"))}


def test_to_jsonable_matches_a_hand_written_reference():
    r = _Result(np.array([[1, 2]], np.int64), Path("/x/y"), {3: np.bool_(True), "inf": -math.inf})
    assert to_jsonable(r) == {"values": [[1, 2]], "path": "/x/y", "extra": {"3": True, "inf": None}}
    assert to_jsonable([_WithToDict()]) == [{"a": [1.5, None]}]
    assert to_jsonable("s") == "s" and to_jsonable(None) is None


def test_write_json_is_atomic_and_strict_json(tmp_path):
    out = write_json(tmp_path / "sub" / "r.json", {"x": np.nan, "y": np.arange(2)})
    text = out.read_text()
    assert text.endswith("\n") and json.loads(text) == {"x": None, "y": [0, 1]}
    assert sorted(p.name for p in out.parent.iterdir()) == ["r.json"]  # no temp file left
