"""calibrate_flight on simulated flights whose truth is known (sim_truth.json)."""

import json

import numpy as np
import pytest

from gatepose import geometry as geo
from gatepose.calibration import CalibrationConfig, calibrate_flight
from gatepose.dataset.tii import read_flight
from gatepose.errors import InputError
from gatepose.labelling.projection import ProjectionConfig, project_flight


def _truth(d):
    t = json.loads((d / "sim_truth.json").read_text())
    return np.array(t["T_b_c"]), t["time_offset_s"], np.array(t["K"])


def _errors(res, d):
    T, off, K = _truth(d)
    rot = np.degrees(geo.matrix_to_axis_angle(T[:3, :3].T @ res.T_b_c[:3, :3]))
    return rot, res.T_b_c[:3, 3] - T[:3, 3], res.time_offset_s - off, res.calibration.camera.K - K


def _label_gap(res, d):
    """Corner distances (px) between the flight's labels (image truth) and its projection
    with the calibration, matched by gate box."""
    fl = read_flight(d)
    proj = project_flight(fl, res.calibration.camera, res.T_b_c, ProjectionConfig(time_offset_s=res.time_offset_s))
    out = []
    for labs, mine in zip(fl.labels, proj.labels):
        for la in labs or []:
            if not mine:
                continue
            lb = min(mine, key=lambda x: np.abs(x.box_xywh - la.box_xywh).sum())
            m = (la.visibility == 2) & (lb.visibility > 0)
            out += list(np.linalg.norm(la.corners_px[m] - lb.corners_px[m], axis=1))
    return np.array(out)


def test_no_errors_gives_the_files_values(flights):
    res = calibrate_flight(flights["none"])
    rot, dt, doff, dK = _errors(res, flights["none"])
    assert np.abs(rot).max() < 0.005 and np.abs(dt).max() < 5e-4 and abs(doff) < 2e-5
    assert np.abs(dK).max() < 0.05
    assert res.calibrated_px["median"] < 0.05 and not res.flagged


def test_default_errors_recovered_within_3_sigma(flights):
    d = flights["default"]
    res = calibrate_flight(d)
    rot, dt, doff, dK = _errors(res, d)
    s = res.std
    assert abs(doff) < 0.5e-3  # the 0.5 ms
    assert np.degrees(geo.rotation_angle(geo.axis_angle_to_matrix(np.radians(rot)))) < 0.25
    assert np.abs(dt).max() < 0.01
    for k, a in enumerate("xyz"):  # 3 sigma covers the truth
        assert abs(rot[k]) <= 3 * s[f"rot_{a}"] + 0.01
        assert abs(dt[k]) <= 3 * s[f"t_{a}"] + 5e-4
    assert abs(doff) <= 3 * s["time_offset_s"] + 2e-5
    parts = res.to_dict()["std_parts"]  # the breakdown: the reported std is the largest part
    assert {"frames", "gate_prior", "jacobian", "gate_jackknife"} <= set(parts)
    for name, v in s.items():
        assert parts["gate_prior"][name] > 0 and np.isclose(v, max(parts[p][name] for p in parts if p != "frames"))
        assert np.isclose(parts["jacobian"][name] ** 2, parts["frames"][name] ** 2 + parts["gate_prior"][name] ** 2)
    gap = _label_gap(res, d)
    assert np.median(gap) <= 1.5 and res.nominal_px["median"] > 3 * res.calibrated_px["median"]


def test_piloted_60_for_30_deg_is_flagged_and_corrected(flights):
    d = flights["piloted"]  # flight-03p: the file's "piloted" 60 deg quaternion, a 30 deg camera
    res = calibrate_flight(d)
    assert res.key == "piloted" and res.init == "vote" and res.flagged
    assert res.rotation_change_deg == pytest.approx(30.0, abs=1.0)
    rot, dt, doff, _ = _errors(res, d)
    assert np.abs(rot).max() < 0.3 and np.abs(dt).max() < 0.015 and abs(doff) < 0.5e-3
    assert "WARNING" in res.summary()
    def tilt(T):  # the optical axis' elevation in the body (deg)
        return np.degrees(np.arctan2(T[2, 2], T[0, 2]))

    assert tilt(res.T_b_c_nominal) == pytest.approx(60.0, abs=1e-3)
    assert tilt(_truth(d)[0]) == pytest.approx(30.0, abs=1.0)  # 50 - 20, and the 0.75 deg mount error
    # on 4 s the tilt trades off against cy: 3 sigma of its rotation about the camera's x
    assert tilt(res.T_b_c) == pytest.approx(tilt(_truth(d)[0]), abs=3 * res.std["rot_x"])


def test_fixed_parameters_stay_fixed(flights):
    res = calibrate_flight(flights["none"], CalibrationConfig(time_offset=False, focal="none",
                                                              principal_point=False))
    assert res.time_offset_s == 0.0
    assert np.array_equal(res.calibration.camera.K, res.camera_nominal.K)
    assert set(res.std) == {"rot_x", "rot_y", "rot_z", "t_x", "t_y", "t_z"}


def test_no_labels_is_one_error(tmp_path):
    with pytest.raises(InputError, match="not a flight folder"):
        calibrate_flight(tmp_path / "nothing")
