"""gatepose report: tables for flights 06/09 with the thesis numbers, model discovery."""

from __future__ import annotations

import dataclasses
import json

import pytest

from gatepose.errors import InputError
from gatepose.evaluation.report import THESIS_TABLES, build_report, find_models
from tests.evaluation.test_map_error import project_flight_labels


def write_labelled(root, name, n=60):
    from gatepose.dataset.tii import load_T_b_c, write_flight
    from tests.factories import make_flight

    f = make_flight(n, name=name)
    f = dataclasses.replace(f, labels=project_flight_labels(f, load_T_b_c(flight_name=name), noise_px=0.5))
    return write_flight(f, root, write_500hz=False).dir


def test_report_label_columns_and_thesis_numbers(tmp_path):
    bench = tmp_path / "bench" / "autonomous"
    write_labelled(bench, "flight-06a-ellipse")
    write_labelled(bench, "flight-09a-lemniscate")
    res = build_report(tmp_path / "bench", models_dir=tmp_path / "no-models", out_dir=tmp_path / "out")
    assert set(res.flights) == {"06", "09"}
    for num in ("06", "09"):
        lab = res.flights[num]["label"]
        assert set(lab) == {"paper", "track"}
        assert lab["track"][0] is not None and lab["track"][0] < 20.0
    md = (tmp_path / "out" / "report.md").read_text()
    assert "13.02 +- 5.48" in md and "28.05 +- 20.73" in md and "35.10 +- 24.05" in md
    assert "| 640^2 |" in md and "| 192^2 |" in md
    data = json.loads((tmp_path / "out" / "report.json").read_text())
    assert data["flights"]["06"]["name"] == "flight-06a-ellipse"
    assert any("no .onnx model" in n for n in res.notes)


def test_report_missing_flights(tmp_path):
    (tmp_path / "b").mkdir()
    with pytest.raises(InputError):
        build_report(tmp_path / "b", models_dir=tmp_path)
    with pytest.raises(InputError):
        build_report(tmp_path / "nope")


def test_find_models_by_name(tmp_path):
    (tmp_path / "gate-pose-224.onnx").write_bytes(b"")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "gate-pose-640.onnx").write_bytes(b"")
    (tmp_path / "readme.txt").write_text("x")
    got = find_models(tmp_path)
    assert sorted(got) == [224, 640]


def test_thesis_tables_as_published():
    assert THESIS_TABLES["06"]["prediction"][224] == (15.35, 6.35)
    assert THESIS_TABLES["09"]["prediction"][640] == (27.77, 20.36)


def test_report_reads_localize_results(tmp_path):
    from gatepose.app.localize import LocalizeResult
    from gatepose.evaluation.report import ReportResult, localization_rows
    from gatepose.jsonio import write_json

    rows = [{"name": "filter", "ape_rms_m": 0.061, "ape_max_m": 0.2, "rpe_rms_m": 0.03, "coverage": 0.99,
             "ape_mean_m": 0.05, "frames": 10, "rpe_delta_m": 1.0},
            {"name": "imu only", "ape_rms_m": 4.5, "ape_max_m": 9.0, "rpe_rms_m": 0.4, "coverage": 0.99,
             "ape_mean_m": 4.0, "frames": 10, "rpe_delta_m": 1.0}]
    res = LocalizeResult(flight="flight-06a-ellipse", map="mocap (rigid-body)", source="m.onnx", refine="crop",
                         frames=10, rows=rows, tracking={}, update_ms_mean=0.5, update_ms_p99=1.0, seconds=1.0)
    (tmp_path / "run").mkdir()
    write_json(tmp_path / "run" / "localize.json", res.to_dict())
    got = localization_rows([tmp_path / "run"])  # the folder or the file
    assert [(r["method"], r["ape_rms_m"], r["corners"]) for r in got] == [
        ("filter", 0.061, "detector (crop)"), ("imu only", 4.5, "detector (crop)")]
    md = ReportResult("b", localization=got).to_markdown()
    assert "| flight-06a-ellipse | mocap (rigid-body) | detector (crop) | filter | 0.061 | 0.200 |" in md
    assert "ADR-VINS (KAIST 2026) | 0.134" in md
    (tmp_path / "bad.json").write_text('{"rows": [{"name": "filter"}]}')
    with pytest.raises(InputError, match="bad.json: rows.0.: field 'ape_rms_m'"):
        localization_rows([tmp_path / "bad.json"])
    with pytest.raises(InputError, match="not found"):
        localization_rows([tmp_path / "none.json"])
