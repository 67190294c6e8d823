"""Tiny simulated flights for the calibration tests: labels only (no rendering), the labels
are the true world's projection, the CSV the erroneous MoCap, ``sim_truth.json`` the truth."""

from dataclasses import replace

import pytest

from gatepose.synth.errors import FlightErrors
from gatepose.synth.flight import FlightSimConfig, simulate_flight

# 4 s of the ellipse at speed, gates in view: ~480 frames
SHORT = dict(trajectory="ellipse", duration_s=4.0, start_s=2.0, seed=11, render=False, write_500hz=False,
             progress=False)


def make_flight(root, name: str, errors: FlightErrors, **kw):
    """Simulate one labels-only flight under ``root``; returns its folder."""
    cfg = FlightSimConfig(**{**SHORT, **kw}, errors=errors, name=name)
    return simulate_flight(root, cfg).flight_dir


@pytest.fixture(scope="package")
def flights(tmp_path_factory):
    """{"default": default error sources, "none": no errors, "piloted": a 30 deg camera
    (ellipse mount 50 deg turned down by 20) read with the piloted 60 deg quaternion}."""
    root = tmp_path_factory.mktemp("calib_flights")
    return {
        "default": make_flight(root, "flight-01a-ellipse", FlightErrors()),
        "none": make_flight(root, "flight-02a-ellipse", FlightErrors.none()),
        "piloted": make_flight(root, "flight-03p-ellipse", replace(FlightErrors(), mount_tilt_deg=-20.0)),
    }
