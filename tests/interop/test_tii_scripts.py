"""TII's own dataset scripts, unchanged, on flights gatepose simulates: what each prints or
writes must be what it gives on a released flight (``../shared/tools/README.md``).

- ``label_visualization.py`` draws our labels (read from ``label_<flight>/``);
- ``data_plotting.py`` plots every panel of our camera CSV;
- ``data_interpolation.py`` regenerates our two sync CSVs from ``csv_raw/`` (equal to
  float rounding);
- ``measure_dtw.py`` prints a finite DTW and the distances flown of our 500 Hz CSVs.

They run in a venv built from their pinned requirements (``conftest.py``): slow the first
time (a pip install), seconds after.
"""

from __future__ import annotations

import re
import shutil

import numpy as np
import pandas as pd
import pytest

from .conftest import run_script

pytestmark = pytest.mark.slow

F1, F2 = "flight-01a-ellipse", "flight-02a-ellipse"


def _ok(r):
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    return r


def _red_pixels(png) -> int:
    """Pixels of the pure red (matplotlib 'red') the script draws the first gate's box in."""
    import cv2

    img = cv2.imread(str(png))
    b, g, r = (img[..., k].astype(int) for k in range(3))
    return int(np.sum((r > 200) & (g < 40) & (b < 40)))


def test_label_visualization_draws_our_labels(tii_python, tii_workspace, tmp_path):
    flight = tii_workspace / "data" / "autonomous" / F1
    with_labels, without = tmp_path / "with", tmp_path / "without"
    with_labels.mkdir()
    without.mkdir()
    _ok(run_script(tii_python, tii_workspace, ["label_visualization.py", "--flight", F1], with_labels,
                   {"SHIM_MAX": "3"}))
    pngs = sorted(with_labels.glob("*.png"))
    assert len(pngs) == 3  # one figure per frame, in frame order
    lines = (flight / f"label_{F1}" / (sorted((flight / f"camera_{F1}").glob("*.jpg"))[0].stem + ".txt")).read_text()
    assert lines.strip(), "the first frame has labels"
    drawn = [_red_pixels(p) for p in pngs]
    # the README's spelling labels_<flight>/ is not what the script reads: no labels, no error
    shutil.move(flight / f"label_{F1}", flight / f"labels_{F1}")
    try:
        _ok(run_script(tii_python, tii_workspace, ["label_visualization.py", "--flight", F1], without,
                       {"SHIM_MAX": "3"}))
    finally:
        shutil.move(flight / f"labels_{F1}", flight / f"label_{F1}")
    bare = [_red_pixels(p) for p in sorted(without.glob("*.png"))]
    assert min(drawn) > 50 and max(bare) < min(drawn) / 10, (drawn, bare)


def test_data_plotting_plots_every_panel(tii_python, tii_workspace, tmp_path):
    csv = f"../data/autonomous/{F1}/{F1}_cam_ts_sync.csv"
    r = _ok(run_script(tii_python, tii_workspace, ["data_plotting.py", "--csv-file", csv], tmp_path))
    (png,) = sorted(tmp_path.glob("*.png"))
    assert png.stat().st_size > 20_000 and "saved" in r.stderr
    # the script drops a panel whose columns are missing; ours has them all
    cols = set(pd.read_csv(tii_workspace / "data" / "autonomous" / F1 / f"{F1}_cam_ts_sync.csv", nrows=1).columns)
    assert {"drone_x", "accel_x", "gyro_x", "thrust[0]", "vbat", "drone_roll", "channels_roll"} <= cols


def test_data_interpolation_regenerates_our_csvs(tii_python, tii_workspace, tmp_path):
    flight = tii_workspace / "data" / "autonomous" / F2
    ours = {k: pd.read_csv(flight / f"{F2}_{k}.csv") for k in ("cam_ts_sync", "500hz_freq_sync")}
    for opt in ("2", "1"):
        r = _ok(run_script(tii_python, tii_workspace, ["data_interpolation.py", "--flight", F2, "--sync-option", opt],
                           tmp_path))
        assert "Final CSV saved." in r.stdout
    for kind, mine in ours.items():
        theirs = pd.read_csv(flight / f"{F2}_{kind}.csv")
        if kind == "cam_ts_sync":  # the script merges the camera table with itself: two name columns
            assert (theirs["img_filename_x"] == theirs["img_filename_y"]).all()
            theirs = theirs.drop(columns="img_filename_y").rename(columns={"img_filename_x": "img_filename"})
        else:  # its 500 Hz CSV has no img_filename; the released ones (and ours) do
            assert "img_filename" not in theirs.columns
            mine = mine.drop(columns="img_filename")
        assert list(theirs.columns) == list(mine.columns) and len(theirs) == len(mine) > 10
        assert (theirs.select_dtypes(object) == mine.select_dtypes(object)).all().all()
        num = mine.select_dtypes("number").columns
        diff = (theirs[num] - mine[num]).abs().to_numpy() / (1.0 + mine[num].abs().to_numpy())
        assert diff.max() < 1e-9, (kind, num[np.argmax(diff.max(axis=0))], diff.max())
        for c in ("channels_roll", "channels_thrust", "aux1"):
            assert (theirs[c] == mine[c]).all()


def test_measure_dtw_is_finite(tii_python, tii_workspace, tmp_path):
    r = _ok(run_script(tii_python, tii_workspace, ["measure_dtw.py", "--mode", "autonomous", "--shape", "ellipse"],
                       tmp_path))
    m = re.search(r"Mean Dynamic Time Warping for Autonomous Ellipse: (\S+)", r.stdout)
    assert m, r.stdout
    dtw = float(m.group(1))
    assert np.isfinite(dtw) and dtw > 0
    flown = sorted(float(x) for x in re.findall(r"Distance Flown: (\S+) meters", r.stdout)[:2])
    expect = []
    for f in (F1, F2):
        p = pd.read_csv(tii_workspace / "data" / "autonomous" / f / f"{f}_500hz_freq_sync.csv")[
            ["drone_x", "drone_y", "drone_z"]].to_numpy()
        expect.append(float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()))
    np.testing.assert_allclose(flown, sorted(expect), rtol=1e-9)
