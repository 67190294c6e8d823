"""Benchmark set: Table 3.2 conditions, names, config file, a tiny generated set, the CLI."""

import json
from pathlib import Path

import pytest

from gatepose.cli.main import main
from gatepose.dataset.tii import read_flight
from gatepose.errors import ConfigError
from gatepose.synth.benchmark import (TABLE_3_2, TEST_FLIGHTS, BenchmarkConfig, benchmark_flights, flight_name,
                                      generate_benchmark, load_benchmark_config)

REPO = Path(__file__).resolve().parents[2]


def test_names_and_conditions_follow_the_thesis():
    # spec: flight 06 = ellipse, low light, normal blur; flight 09 = lemniscate, medium light, high blur
    assert flight_name(6) == "flight-06a-ellipse" and flight_name(9) == "flight-09a-lemniscate"
    assert TABLE_3_2[6][:3] == ("ellipse", "low", "normal")
    assert TABLE_3_2[9][:3] == ("lemniscate", "medium", "high")
    assert TEST_FLIGHTS == (6, 9)
    assert [TABLE_3_2[n][0] for n in range(1, 13)] == ["ellipse"] * 6 + ["lemniscate"] * 6
    assert sum(v[3] for v in TABLE_3_2.values()) == 36985  # Table 3.2's autonomous total
    cfgs = benchmark_flights(BenchmarkConfig())
    assert sorted(c.name for c in cfgs) == [flight_name(n) for n in range(1, 13)]
    assert [c.name for c in cfgs[:2]] == ["flight-06a-ellipse", "flight-09a-lemniscate"]  # test flights first
    assert len({c.seed for c in cfgs}) == 12


def test_full_duration_is_the_real_frame_count():
    cfgs = benchmark_flights(BenchmarkConfig(duration_s="full"))
    for c in cfgs:
        n = int(c.name[7:9])
        assert round(c.duration_s * 120) == TABLE_3_2[n][3]


def test_yaml_equals_the_built_in_defaults():
    assert load_benchmark_config(REPO / "configs" / "benchmark.yaml") == BenchmarkConfig()


def test_bad_config_names_file_and_field(tmp_path):
    p = tmp_path / "b.yaml"
    p.write_text("seed: 1\nlaps: 3\n")
    with pytest.raises(ConfigError, match=r"b\.yaml.*laps"):
        load_benchmark_config(p)
    with pytest.raises(ConfigError):
        BenchmarkConfig(flights=(13,))
    with pytest.raises(ConfigError):
        BenchmarkConfig(duration_s=-2)


def test_tiny_benchmark_and_cli(tmp_path, capsys):
    res = generate_benchmark(tmp_path, BenchmarkConfig(duration_s=0.05, flights=(6, 9)), progress=False)
    assert [f.name for f in res.flights] == ["flight-06a-ellipse", "flight-09a-lemniscate"]
    for f in res.flights:
        fl = read_flight(f.flight_dir)
        assert f.flight_dir.parent == tmp_path / "autonomous"
        assert len(fl) == 6 and all(p.exists() for p in fl.image_paths)
        assert all(lab is not None for lab in fl.labels)
    man = json.loads((tmp_path / "autonomous" / "benchmark.json").read_text())
    assert man["flights"]["flight-09a-lemniscate"]["config"]["blur"] == "high"
    assert man["flights"]["flight-06a-ellipse"]["config"]["lighting"] == "low"
    # the CLI: resuming the same set renders nothing new
    rc = main(["synth", "benchmark", "--out", str(tmp_path), "--duration", "0.05", "--flights", "6", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["flights"][0]["rendered"] == 0 and out["flights"][0]["skipped"] == 6
    assert main(["synth", "benchmark", "--out", str(tmp_path), "--flights", "6,x"]) == 3
    assert main(["synth", "flight", "--out", str(tmp_path), "--duration", "-1"]) == 3
