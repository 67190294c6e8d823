"""A corpus of broken inputs through every command that reads them (issue 15's table).

For each: the documented exit code (2 bad data, 3 bad option, 4 missing extra), no
traceback, the error on one line (argparse's usage lines aside), no input file modified
and nothing left at --out.
"""

from __future__ import annotations

import hashlib
import sys

import pytest

from gatepose.cli.main import main
from gatepose.dataset.tii import FlightLayout
from gatepose.runtime.metadata import CROP_MODEL, shipped_model
from tests.factories import make_flight_dir

TINY_PT = "tests/data/tiny-pose.pt"


def _csv(d):
    return FlightLayout.from_dir(d).csv_cam


def header_only(d):
    _csv(d).write_text(_csv(d).read_text().splitlines()[0] + "\n")


def cut_mid_line(d):
    text = _csv(d).read_text().rstrip("\n")
    _csv(d).write_text(text[: len(text) - len(text.rsplit("\n", 1)[1]) // 2])


def far_drone(d):
    import pandas as pd

    df = pd.read_csv(_csv(d))
    df.loc[4, "drone_x"] = 1e9
    df.to_csv(_csv(d), index=False)


def no_images(d):
    import shutil

    shutil.rmtree(FlightLayout.from_dir(d).camera_dir)


def bad_label(d):
    lab = sorted(FlightLayout.from_dir(d).labels_dir.glob("*.txt"))[1]
    lab.write_text("0 0.5 0.5\n")


def unwritable(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    return blocker / "out"


CROP = str(shipped_model(CROP_MODEL))

# (id, command with {flight} {out} {root} placeholders, edit of the flight, exit code)
CASES = [
    ("map crop model as --model", ["map", "{flight}", "--model", CROP, "--out", "{out}"], None, 2),
    ("map header-only CSV", ["map", "{flight}", "--labels", "--out", "{out}"], header_only, 2),
    ("map CSV cut mid-line", ["map", "{flight}", "--labels", "--out", "{out}"], cut_mid_line, 2),
    ("map missing image folder", ["map", "{flight}", "--model", "tests/data/tiny-pose.onnx", "--out", "{out}"],
     no_images, 2),
    ("map --stride 0", ["map", "{flight}", "--labels", "--stride", "0", "--out", "{out}"], None, 3),
    ("map wrong flag", ["map", "{flight}", "--labels", "--strides", "2"], None, 3),
    ("map unwritable --out", ["map", "{flight}", "--labels", "--out", "{unwritable}"], None, 3),
    ("label project header-only CSV", ["label", "project", "{flight}", "--out", "{out}"], header_only, 2),
    ("label project drone_x 1e9", ["label", "project", "{flight}", "--out", "{out}"], far_drone, 2),
    ("label project over the truth", ["label", "project", "{flight}"], None, 3),
    ("bench speed --imgsz 0", ["bench", "speed", "--imgsz", "0", "--out", "{out}"], None, 3),
    ("bench speed crop model", ["bench", "speed", "--model", CROP, "--backend", "ort", "--out", "{out}",
                                "--json"], None, 2),  # --json: no progress bar on stderr
    ("dataset build malformed label", ["dataset", "build", "--flights", "{root}", "--val", "flight-06a-ellipse",
                                       "--out", "{out}"], bad_label, 2),
    ("val .pt without torch", ["val", "--model", TINY_PT, "--data", "{root}/data.yaml"], "no_torch", 4),
]


def _snapshot(root):
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("argv, edit, code", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_broken_input_is_one_line_with_the_documented_code(argv, edit, code, tmp_path, capsys, monkeypatch):
    root = tmp_path / "in"
    flights = [make_flight_dir(root, name=n, n_frames=12, with_images=True, with_labels=True)
               for n in ("flight-01a-ellipse", "flight-06a-ellipse")]
    if edit == "no_torch":
        for name in ("torch", "ultralytics"):
            monkeypatch.setitem(sys.modules, name, None)
    elif edit is not None:
        edit(flights[0])
    before = _snapshot(root)
    out = tmp_path / "out"
    args = [a.format(flight=flights[0], out=out, root=root, unwritable=unwritable(tmp_path)) for a in argv]
    try:
        got = main(args)
    except SystemExit as e:  # argparse
        got = e.code
    err = capsys.readouterr().err
    assert got == code, err
    assert "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith(("usage:", " "))]
    assert len(lines) == 1 and ": error: " in lines[0], err
    assert _snapshot(root) == before  # no input file modified
    assert not out.exists()  # nothing half-written
