"""YOLO-pose label TXT: hand-computed parse, round trip, every parser error (file, line, field)."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.containers import GateLabel
from gatepose.dataset.labels import FIELD_NAMES, read_labels, write_labels
from gatepose.errors import InputError

GOOD = "0 0.5 0.5 0.25 0.5 0.4 0.3 2 0.6 0.3 2 0.6 0.7 1 0 0 0"


def test_parse_hand_computed(tmp_path):
    p = tmp_path / "f.txt"
    p.write_text(GOOD + "\n\n")
    (lb,) = read_labels(p, width=640, height=480)
    np.testing.assert_allclose(lb.box_xywh, [320, 240, 160, 240])
    np.testing.assert_allclose(lb.corners_px, [[256, 144], [384, 144], [384, 336], [0, 0]])
    assert lb.visibility.tolist() == [2, 2, 1, 0]
    assert lb.class_id == 0


def test_round_trip(tmp_path):
    labels = [GateLabel([100.5, 200.25, 50, 60], [[80, 175], [120.125, 175], [120, 225], [80, 225]], [2, 2, 1, 2]),
              GateLabel([600, 400, 80, 160], [[590, 330], [0, 0], [0, 0], [590, 470]], [2, 0, 0, 1])]
    p = write_labels(tmp_path / "sub" / "x.txt", labels)
    back = read_labels(p)
    assert len(back) == 2
    for a, b in zip(labels, back):
        np.testing.assert_allclose(b.box_xywh, a.box_xywh, atol=1e-3)
        np.testing.assert_allclose(b.corners_px, a.corners_px, atol=1e-3)
        np.testing.assert_array_equal(b.visibility, a.visibility)
    lines = p.read_text().splitlines()
    assert lines[1].split()[8:11] == ["0.000000", "0.000000", "0"]  # v = 0 -> x = y = 0
    assert [q.name for q in p.parent.iterdir()] == ["x.txt"]  # atomic: no temp file left
    write_labels(tmp_path / "empty.txt", [])
    assert (tmp_path / "empty.txt").read_text() == "" and read_labels(tmp_path / "empty.txt") == []


def _with(field: str, value: str) -> str:
    parts = GOOD.split()
    parts[FIELD_NAMES.index(field)] = value
    return " ".join(parts)


@pytest.mark.parametrize("line, field, what", [
    (" ".join(GOOD.split()[:-1]), None, "expected 17 fields"),
    (GOOD + " 0.5", None, "expected 17 fields"),
    ("", None, None),  # blank lines are fine: handled by the caller below
    (_with("cx", "abc"), "cx", "not a number"),
    (_with("tr_y", "nan"), "tr_y", "not finite"),
    (_with("w", "inf"), "w", "not finite"),
    (_with("cy", "-0.01"), "cy", "outside [0, 1]"),
    (_with("h", "1.2"), "h", "outside [0, 1]"),
    (_with("tl_x", "1.0001"), "tl_x", "outside [0, 1]"),
    (_with("bl_y", "-1"), "bl_y", "outside [0, 1]"),
    (_with("tl_v", "3"), "tl_v", "visibility"),
    (_with("br_v", "-1"), "br_v", "visibility"),
    (_with("tr_v", "1.5"), "tr_v", "visibility"),
    (_with("class", "0.5"), "class", "integer"),
    (_with("class", "-1"), "class", "integer"),
])
def test_parser_errors(tmp_path, line, field, what):
    p = tmp_path / "frame_000007.txt"
    p.write_text(GOOD + "\n" + GOOD + "\n" + line + "\n")
    if what is None:
        assert len(read_labels(p)) == 2
        return
    with pytest.raises(InputError) as e:
        read_labels(p)
    msg = str(e.value)
    assert f"{p}:3:" in msg  # file and 1-based line
    assert what in msg
    if field is not None:
        assert f"({field})" in msg
        assert f"field {FIELD_NAMES.index(field) + 1} " in msg


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_labels(tmp_path / "nope.txt")
    (tmp_path / "b.txt").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InputError, match="b.txt"):
        read_labels(tmp_path / "b.txt")
