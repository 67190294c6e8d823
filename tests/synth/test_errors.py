"""FlightErrors' YAML file, its mount error, and sim_truth.json against the flight's plan."""

import json
from dataclasses import replace

import numpy as np
import pytest

from gatepose import geometry as geo
from gatepose.cli.main import main
from gatepose.errors import ConfigError
from gatepose.synth.errors import FlightErrors, load_flight_errors
from gatepose.synth.flight import FlightSimConfig, plan_flight, simulate_flight


def test_yaml_sets_every_source(tmp_path):
    p = tmp_path / "errors.yaml"
    p.write_text("time_offset_s: 0.012\nextrinsic_rot_deg_ellipse: 1.5\nextrinsic_trans_m: 0.02\n"
                 "focal_error: 0.02\ncalibration_seed: 7\nmocap_seed: 3\n"
                 "mocap:\n  drone_rot_sigma_deg: 0.1\n  dropout_rate_hz: 0.0\n")
    e = load_flight_errors(p)
    assert (e.time_offset_s, e.extrinsic_rot_deg_ellipse, e.extrinsic_trans_m, e.focal_error) == (0.012, 1.5, 0.02, 0.02)
    assert (e.calibration_seed, e.mocap_seed) == (7, 3)
    assert e.mocap.drone_rot_sigma_deg == 0.1 and e.mocap.dropout_rate_hz == 0.0
    assert e.principal_point_px == FlightErrors().principal_point_px  # left out: the default


@pytest.mark.parametrize("text, key", [("time_ofset_s: 0.01\n", "time_ofset_s"),
                                       ("mocap:\n  drone_noise: 1\n", "drone_noise"),
                                       ("focal_error: -0.1\n", "focal_error")])
def test_bad_keys_name_file_and_key(tmp_path, text, key):
    p = tmp_path / "e.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_flight_errors(p)
    assert str(p) in str(ei.value) and key in str(ei.value) and "\n" not in str(ei.value)


def test_mount_error_is_the_asked_magnitude():
    e = replace(FlightErrors.none(), extrinsic_trans_m=0.015, mount_tilt_deg=10.0)
    T = e.mount_error("ellipse", np.eye(3))
    assert np.linalg.norm(T[:3, 3]) == pytest.approx(0.015)
    z = T[:3, :3] @ [0.0, 0.0, 1.0]  # optical axis turned up (camera y is down)
    assert np.degrees(np.arctan2(-z[1], z[2])) == pytest.approx(10.0)
    assert np.allclose(T, e.mount_error("ellipse", np.eye(3)))  # same mount every flight


def test_sim_truth_is_the_plans_truth(tmp_path):
    err = replace(FlightErrors(), extrinsic_trans_m=0.01, time_offset_s=0.007)
    cfg = FlightSimConfig(duration_s=0.2, start_s=5.0, speed_scale=0.3, seed=2, render=False, errors=err,
                          write_500hz=False, progress=False)
    res = simulate_flight(tmp_path, cfg)
    truth = json.loads((res.flight_dir / "sim_truth.json").read_text())
    plan = plan_flight(cfg)
    assert np.allclose(truth["T_b_c"], plan.T_b_c_true)
    assert np.allclose(truth["K"], plan.camera_true.K) and np.allclose(truth["dist"], plan.camera_true.dist)
    assert truth["time_offset_s"] == pytest.approx(-0.007)  # label frame t with the CSV at t - 7 ms
    moved = np.linalg.norm(plan.T_b_c_true[:3, 3] - plan.T_b_c_nominal[:3, 3])
    assert moved == pytest.approx(0.01)
    assert np.degrees(geo.rotation_angle(plan.T_b_c_nominal[:3, :3].T @ plan.T_b_c_true[:3, :3])) == \
        pytest.approx(err.extrinsic_rot_deg_ellipse)


def test_cli_errors_flag(tmp_path, capsys):
    p = tmp_path / "e.yaml"
    p.write_text("time_offset_s: 0.0\nunknown_source: 1\n")
    rc = main(["synth", "flight", "--out", str(tmp_path / "o"), "--errors", str(p), "--labels-only"])
    err = capsys.readouterr().err
    assert rc == ConfigError.exit_code and "unknown_source" in err and str(p) in err
    assert not (tmp_path / "o").exists()
