"""The demo's simulated flight: every option reaches the simulator, unknown ones are errors."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

import gatepose.synth.flight as flight
from gatepose.app.demo import DEMO_FLIGHT, simulate_demo_flight
from gatepose.errors import ConfigError


@pytest.fixture
def captured(monkeypatch, tmp_path):
    seen = {}

    def fake_simulate(out_root, cfg):
        seen["out_root"], seen["cfg"] = out_root, cfg
        return SimpleNamespace(flight_dir=tmp_path / "sim" / cfg.flight_name)

    monkeypatch.setattr(flight, "simulate_flight", fake_simulate)
    return seen


def test_the_fast_blur_reaches_the_simulator(captured, tmp_path):
    out = simulate_demo_flight(tmp_path / "sim", duration_s=0.5, seed=3)
    cfg = captured["cfg"]
    assert isinstance(cfg, flight.FlightSimConfig)
    # one render per frame, the exposure's motion as a line kernel (physical blur stays on)
    assert cfg.max_subframes == 1 and cfg.physical_blur and cfg.blur == "normal"
    assert (cfg.trajectory, cfg.lighting, cfg.duration_s, cfg.seed) == ("ellipse", "low", 0.5, 3)
    assert cfg.write_500hz is False
    assert out == tmp_path / "sim" / DEMO_FLIGHT["name"]


def test_options_override_the_demo_flight(captured, tmp_path):
    simulate_demo_flight(tmp_path, 1.0, 0, lighting="high", max_subframes=4)
    assert captured["cfg"].lighting == "high" and captured["cfg"].max_subframes == 4


@pytest.mark.parametrize("options", [{"blur_method": "warp"}, {"nonsense": 1, "blur": "normal"}])
def test_an_unknown_option_is_an_error_not_dropped(captured, tmp_path, options):
    with pytest.raises(ConfigError, match="unknown simulator option"):
        simulate_demo_flight(tmp_path, 1.0, 0, **options)
    assert "cfg" not in captured


def test_every_demo_flight_key_is_a_simulator_field():
    import dataclasses

    assert set(DEMO_FLIGHT) <= {f.name for f in dataclasses.fields(flight.FlightSimConfig)}
