"""``gatepose label project``: smoke run, JSON output, dropouts skipped, malformed flights exit non-zero."""

from __future__ import annotations

import json
import sys
import types

import pandas as pd

from gatepose.cli.main import build_parser, main
from gatepose.dataset.labels import read_labels
from gatepose.dataset.tii import FlightLayout
from tests.factories import make_flight_dir


def test_label_project_smoke(tmp_path, capsys):
    d = make_flight_dir(tmp_path, n_frames=40, with_images=True, nan_rows=[3], frozen_rows=[7, 8])
    assert main(["label", "project", str(d), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 40 and out["labelled"] == 37 and out["skipped_invalid"] == 3
    assert (out["dropouts_nan"], out["dropouts_frozen"]) == (1, 2)
    layout = FlightLayout.from_dir(d)
    txts = sorted(p.name for p in layout.labels_dir.glob("*.txt"))
    assert len(txts) == 37 and "frame_000003.txt" not in txts and "frame_000007.txt" not in txts
    n_gates = sum(len(read_labels(layout.labels_dir / t)) for t in txts)
    assert n_gates == out["gates"] > 0
    assert out["corners_v2"] + out["corners_v1"] + out["corners_v0"] == 4 * out["gates"]
    coco = json.loads(open(out["coco_path"]).read())
    assert len(coco["images"]) == 37 and len(coco["annotations"]) == out["gates"]
    assert coco["images"][0]["file_name"].startswith(f"camera_{d.name}/")


def test_label_project_options(tmp_path, capsys):
    d = make_flight_dir(tmp_path, n_frames=20)
    out_dir = tmp_path / "labels"
    rc = main(["label", "project", str(d), "--out", str(out_dir), "--gate-source", "markers",
               "--time-offset-ms", "2.5", "--min-corners", "2", "--extrinsics-key", "lemniscate",
               "--inner-side", "1.5", "--outer-side", "2.7", "--no-coco", "--corner-order", "upright"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "labelled" in text and str(out_dir) in text
    assert len(list(out_dir.glob("*.txt"))) == 19  # the last frame + 2.5 ms has no MoCap row
    for t in out_dir.glob("*.txt"):
        for lb in read_labels(t):
            assert lb.n_visible >= 2


def _one_line_error(capsys):
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "error:" in err and "Traceback" not in err
    return err


def test_malformed_flight_exits_non_zero(tmp_path, capsys):
    d = make_flight_dir(tmp_path, n_frames=5)
    csv = FlightLayout.from_dir(d).csv_cam
    pd.read_csv(csv).drop(columns=["drone_rot[2]", "gate1_int_z"]).to_csv(csv, index=False)
    assert main(["label", "project", str(d)]) != 0
    err = _one_line_error(capsys)
    assert "drone_rot[2]" in err and "gate1_int_z" in err
    csv.write_text("")
    assert main(["label", "project", str(d)]) != 0
    _one_line_error(capsys)
    assert main(["label", "project", str(tmp_path / "nope")]) != 0
    _one_line_error(capsys)


def test_bad_options_exit_non_zero(tmp_path, capsys):
    d = make_flight_dir(tmp_path, n_frames=5)
    (tmp_path / "cam.json").write_text('{"mtx": [[1, 0]]}')
    for extra in (["--camera", str(tmp_path / "cam.json")], ["--camera", str(tmp_path / "none.json")],
                  ["--extrinsics-key", "sideways"], ["--min-corners", "7"], ["--inner-side", "3"]):
        assert main(["label", "project", str(d), *extra]) != 0, extra
        _one_line_error(capsys)
    # a flight name that says nothing about the kind needs --camera and --extrinsics-key
    d2 = make_flight_dir(tmp_path / "b", name="my-flight", n_frames=5)
    assert main(["label", "project", str(d2)]) != 0
    assert "--camera" in _one_line_error(capsys)
    from gatepose.camera import Camera

    good = tmp_path / "good.json"
    good.write_text(json.dumps(Camera.preset("tii-ellipse-lemniscate").to_dict()))
    assert main(["label", "project", str(d2), "--camera", str(good)]) != 0
    assert "--extrinsics-key" in _one_line_error(capsys)
    assert main(["label", "project", str(d2), "--camera", str(good), "--extrinsics-key", "ellipse"]) == 0


def test_label_model_hook(monkeypatch):
    calls = []
    mod = types.ModuleType("gatepose.cli.label_model")
    mod.register_into = lambda sub: calls.append(sub.add_parser("assist"))
    monkeypatch.setitem(sys.modules, "gatepose.cli.label_model", mod)
    parser = build_parser()
    assert len(calls) == 1
    args = parser.parse_args(["label", "assist"])
    assert args.command == "label"


def test_label_project_never_overwrites_the_flights_labels_silently(tmp_path, capsys):
    """A flight that has labels (a simulated flight's truth): without --out, refused with
    the flags to pass; --overwrite replaces all of them, the dropout frames' included."""
    d = make_flight_dir(tmp_path, n_frames=20, with_images=True, with_labels=True, nan_rows=[3])
    lab = FlightLayout.from_dir(d).labels_dir
    for t in lab.glob("*.txt"):
        t.write_text("truth\n")
    (lab / "frame_000003.txt").write_text("truth\n")  # an old label of a frame now a dropout
    before = {t.name: t.read_text() for t in lab.glob("*.txt")}
    assert main(["label", "project", str(d)]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "--overwrite" in err and str(lab) in err
    assert {t.name: t.read_text() for t in lab.glob("*.txt")} == before  # untouched
    assert main(["label", "project", str(d), "--out", str(tmp_path / "mine")]) == 0
    assert {t.name: t.read_text() for t in lab.glob("*.txt")} == before
    assert main(["label", "project", str(d), "--overwrite", "--json"]) == 0
    after = sorted(lab.glob("*.txt"))
    assert len(after) == 19 and "frame_000003.txt" not in {t.name for t in after}  # one source
    assert all(t.read_text() != "truth\n" for t in after)


def test_label_project_mocap_smoothing_flag(tmp_path, capsys):
    d = make_flight_dir(tmp_path, n_frames=30)
    assert main(["label", "project", str(d), "--out", str(tmp_path / "a"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mocap_smoothing_ms"] == 90.0  # the default
    assert main(["label", "project", str(d), "--out", str(tmp_path / "b"), "--json",
                 "--mocap-smoothing-ms", "0"]) == 0
    assert json.loads(capsys.readouterr().out)["mocap_smoothing_ms"] == 0.0
    assert main(["label", "project", str(d), "--out", str(tmp_path / "c"), "--mocap-smoothing-ms", "-5"]) != 0
    assert "--mocap-smoothing-ms" in _one_line_error(capsys)
    assert not (tmp_path / "c").exists()
