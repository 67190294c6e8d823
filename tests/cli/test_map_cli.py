"""gatepose map / report on the command line: tables, --json, one-line user errors."""

from __future__ import annotations

import json

import pytest

from gatepose.cli.main import main
from tests.evaluation.test_report import write_labelled


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    return write_labelled(tmp_path_factory.mktemp("bench") / "autonomous", "flight-06a-ellipse", n=60)


def test_map_labels_table(flight, tmp_path, capsys):
    assert main(["map", str(flight), "--labels", "--mapper", "both", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "mapper `paper`" in out and "mapper `track`" in out and "| **all** |" in out
    assert (tmp_path / "map.png").exists() and (tmp_path / "map_track.json").exists()


def test_map_json(flight, capsys):
    assert main(["map", str(flight), "--labels", "--mapper", "track", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["mapper"] == "track" and data["source"] == "labels" and len(data["gates"]) == 4


def test_map_user_errors(tmp_path, capsys):
    assert main(["map", str(tmp_path / "missing"), "--labels"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err
    with pytest.raises(SystemExit):
        main(["map", str(tmp_path), "--labels", "--model", "x.onnx"])  # mutually exclusive


def test_report_cli(flight, tmp_path, capsys):
    bench = flight.parent.parent
    assert main(["report", "--benchmark", str(bench), "--models-dir", str(tmp_path), "--flights", "06",
                 "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "Flight 06" in out and "13.02 +- 5.48" in out
    assert (tmp_path / "r" / "report.json").exists()


def test_map_unwritable_out_fails_before_the_flight_is_processed(flight, tmp_path, capsys, monkeypatch):
    import gatepose.evaluation.map_error as map_error
    from tests.test_atomic import unwritable_out

    def never(*a, **k):
        raise AssertionError("the flight was processed before --out was checked")

    monkeypatch.setattr(map_error, "map_flight_all", never)
    out = unwritable_out(tmp_path)
    try:
        assert main(["map", str(flight), "--labels", "--out", str(out)]) == 3
    finally:
        (tmp_path / "ro").chmod(0o700)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and str(out) in err
