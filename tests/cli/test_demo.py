"""gatepose demo on a tiny flight: tables printed, runs/demo-like folder written."""

from __future__ import annotations

import json

import pytest

from gatepose.cli.main import main
from tests.evaluation.test_report import write_labelled


def test_demo_on_tiny_flight(tmp_path, capsys):
    flight = write_labelled(tmp_path / "f", "flight-06a-ellipse", n=40)
    out = tmp_path / "demo"
    assert main(["demo", "--flight", str(flight), "--labels", "--out", str(out), "--strip", "0"]) == 0
    text = capsys.readouterr().out
    assert "mapper `paper`" in text and "mapper `track`" in text
    data = json.loads((out / "demo.json").read_text())
    assert [r["mapper"] for r in data["results"]] == ["paper", "track"]
    assert (out / "map.png").exists()


def test_demo_falls_back_to_labels_without_model(tmp_path, capsys, monkeypatch):
    import gatepose.app.demo as report

    monkeypatch.setattr(report, "default_model", lambda models_dir=None: None)
    flight = write_labelled(tmp_path / "f", "flight-06a-ellipse", n=30)
    assert main(["demo", "--flight", str(flight), "--out", str(tmp_path / "d"), "--strip", "0"]) == 0
    assert "using the flight's labels" in capsys.readouterr().out


@pytest.mark.slow
def test_demo_simulates_a_flight(tmp_path, capsys):
    # The no-argument path on a very short simulated flight (renders ~40 frames).
    out = tmp_path / "demo"
    assert main(["demo", "--duration", "0.35", "--labels", "--out", str(out), "--strip", "2"]) == 0
    assert (out / "flight").is_dir() and (out / "demo.json").exists()
    assert "mapper `track`" in capsys.readouterr().out
