"""Where calibrate's gate poses come from: the markers by default, the rigid bodies for a
flight without marker data (said once in the result's notes)."""

import shutil
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from gatepose.calibration import CalibrationInputs, calibrate_flight
from gatepose.calibration.flight import flight_gate_poses
from gatepose.dataset.tii import gate_pose_from_markers, gate_poses, read_flight


@pytest.fixture(scope="module")
def no_markers(flights, tmp_path_factory):
    """The default flight with its marker columns dropped from the CSV."""
    d = tmp_path_factory.mktemp("no_markers") / flights["default"].name
    shutil.copytree(flights["default"], d)
    (csv,) = [p for p in d.glob("*.csv") if "500hz" not in p.name]
    table = pd.read_csv(csv)
    marker_cols = [c for c in table.columns if "_marker" in c]
    assert marker_cols  # the simulator writes them
    table.drop(columns=marker_cols).to_csv(csv, index=False)
    return d


@pytest.fixture(scope="module")
def by_source(flights):
    d = flights["default"]
    return {gs: calibrate_flight(d, inputs=None if gs is None else CalibrationInputs(gate_source=gs))
            for gs in (None, "markers", "rigid-body")}


def test_default_is_the_markers(flights, by_source):
    assert CalibrationInputs().gate_source == "markers"
    fl = read_flight(flights["default"])
    T, used, notes = flight_gate_poses(fl, "markers")
    assert used == "markers" and notes == []
    # each gate's pose from its markers' median positions, by hand
    for k in range(fl.n_gates):
        m = fl.gate_markers[fl.valid, k]
        ref = gate_pose_from_markers(np.median(m, axis=0))
        assert np.allclose(T[k][:3, 3], ref[:3, 3], atol=1e-9)
        assert abs(abs(T[k][:3, 0] @ ref[:3, 0]) - 1) < 1e-9  # same normal (sign from the rigid body)
    default, markers, rigid = by_source[None], by_source["markers"], by_source["rigid-body"]
    assert default.gate_source == "markers" and default.notes == []
    assert np.array_equal(default.T_b_c, markers.T_b_c)
    assert rigid.gate_source == "rigid-body" and not np.array_equal(default.T_b_c, rigid.T_b_c)
    assert "gates: markers" in default.summary() and default.to_dict()["gate_source"] == "markers"


def test_a_flight_without_markers_falls_back_with_one_note(no_markers, by_source):
    res = calibrate_flight(no_markers)
    assert res.gate_source == "rigid-body" and len(res.notes) == 1
    assert "rigid bodies" in res.notes[0] and "no marker data" in res.notes[0]
    assert res.summary().count("note:") == 1 and res.to_dict()["notes"] == res.notes
    # the same fit as asking for the rigid bodies on the flight with markers
    assert np.allclose(res.T_b_c, by_source["rigid-body"].T_b_c, atol=1e-9)
    assert res.time_offset_s == pytest.approx(by_source["rigid-body"].time_offset_s, abs=1e-9)


def test_one_gate_with_nan_markers_falls_back_for_all(flights):
    fl = read_flight(flights["default"])
    markers = fl.gate_markers.copy()
    markers[:, 1] = np.nan
    T, used, notes = flight_gate_poses(replace(fl, gate_markers=markers), "markers")
    assert used == "rigid-body" and len(notes) == 1 and str(int(fl.gate_ids[1])) in notes[0]
    assert np.array_equal(T, gate_poses(fl, "rigid-body"), equal_nan=True)
    _, used, notes = flight_gate_poses(fl, "rigid-body")
    assert used == "rigid-body" and notes == []
