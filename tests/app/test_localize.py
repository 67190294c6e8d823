"""``gatepose.app.localize``: the scoring reference (raw MoCap gaps) and a calibration file as the localiser's camera."""

import json

import numpy as np
import pandas as pd
import pytest

from gatepose import geometry as geo
from gatepose.app.localize import LocalizeOptions, localize_flight, measured_reference
from gatepose.calibration.result import Calibration


def _raw_mocap(flight_dir, t_s, xyz):
    raw = flight_dir / "csv_raw"
    raw.mkdir(parents=True)
    pd.DataFrame({"timestamp": (np.asarray(t_s) * 1e6).round().astype(np.int64), "drone_x": xyz[:, 0],
                  "drone_y": xyz[:, 1], "drone_z": xyz[:, 2]}).to_csv(raw / f"mocap_{flight_dir.name}.csv", index=False)


def test_rows_inside_a_raw_mocap_gap_or_freeze_are_no_reference(tmp_path):
    d = tmp_path / "flight-01a-ellipse"
    t = np.round(np.arange(0.0, 1.0, 0.002), 6)
    xyz = np.c_[t, 2 * t, np.ones_like(t)]
    keep = ~((t > 0.398) & (t < 0.5))          # 102 ms with no sample (a dropout the sync CSV bridges)
    frozen = (t > 0.7) & (t <= 0.75)           # 50 ms of a frozen pose: each sample repeats the 0.7 s one
    xyz[frozen] = xyz[np.flatnonzero(t == 0.7)[0]]
    xyz[np.flatnonzero(t == 0.2)[0]] = np.nan  # one NaN sample: a 4 ms gap, under the 20 ms limit
    _raw_mocap(d, t[keep], xyz[keep])
    cam = np.round(np.arange(0.0, 1.0, 0.01), 6)
    got = measured_reference(d, (cam * 1e6).round().astype(np.int64))
    # hand-derived: the measured samples bracketing each row are > 20 ms apart inside (0.398, 0.5) and (0.7, 0.752)
    want = ~(((cam > 0.398) & (cam < 0.5)) | ((cam >= 0.7) & (cam < 0.752)))
    np.testing.assert_array_equal(got, want)
    assert measured_reference(tmp_path / "no-raw", np.arange(5)).all()  # no csv_raw/: every row counts


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    from gatepose.synth.flight import FlightErrors, FlightSimConfig, simulate_flight

    root = tmp_path_factory.mktemp("loc")
    return simulate_flight(root, FlightSimConfig(duration_s=1.0, start_s=3.5, render=False, seed=1,
                                                 errors=FlightErrors.none(), progress=False)).flight_dir


def _run(flight_dir, **options):
    return localize_flight(flight_dir, use_labels=True, options=LocalizeOptions(**options))


def test_a_calibration_sets_camera_mount_and_delay(flight):
    from gatepose.dataset.tii import camera_for_flight, load_T_b_c
    from gatepose.localization.localizer import LocalizerConfig

    name = flight.name
    camera, T_b_c = camera_for_flight(name), load_T_b_c(flight_name=name)
    base = _run(flight, localizer=LocalizerConfig(camera_delay_s=0.003))
    same = _run(flight, calibration=Calibration(camera, T_b_c, time_offset_s=-0.003))
    assert same.rows == base.rows  # the built-in camera and mount, offset -3 ms = a 3 ms camera delay
    tilted = T_b_c.copy()
    tilted[:3, :3] = tilted[:3, :3] @ geo.rpy_to_matrix(np.radians([0.0, 3.0, 0.0]))
    other = _run(flight, calibration=Calibration(camera, tilted, time_offset_s=-0.003))
    assert other.rows[0]["ape_rms_m"] != base.rows[0]["ape_rms_m"]  # the file's mount is the one used


def test_cli_calibration_and_camera_delay_clash(flight, tmp_path):
    from gatepose.cli.main import main
    from gatepose.dataset.tii import camera_for_flight

    cam = camera_for_flight(flight.name)
    cal = {"translation": {"x": 0.1, "y": 0.0, "z": 0.0}, "rotation": {"ellipse": {"w": 1, "x": 0, "y": 0, "z": 0}},
           "mtx": cam.K.tolist(), "dist": [cam.dist.tolist()], "width": cam.width, "height": cam.height,
           "time_offset_s": -0.005}
    path = tmp_path / "calib.json"
    path.write_text(json.dumps(cal))
    assert main(["localize", str(flight), "--labels", "--calibration", str(path), "--camera-delay-ms", "3"]) == 3  # ConfigError


class _NoGates:
    """A detector that never finds a gate."""

    def detect(self, image):
        return []


def test_no_detection_at_all_still_reports_every_row(flight):
    res = localize_flight(flight, model=_NoGates(), options=LocalizeOptions())
    rows = {r["name"]: r for r in res.rows}
    assert list(rows) == ["filter", "resection", "imu only"]
    assert rows["resection"]["frames"] == 0 and rows["resection"]["coverage"] == 0.0
    assert np.isnan(rows["resection"]["ape_rms_m"])
    # with no gate seen the filter only integrates the IMU: about the dead-reckoning trajectory
    assert rows["filter"]["coverage"] == 1.0
    assert rows["filter"]["ape_rms_m"] == pytest.approx(rows["imu only"]["ape_rms_m"], rel=0.01)
    assert res.tracking["detections"] == 0
    assert "| resection | nan |" in res.to_markdown()


def test_a_biased_map_comes_out_closer_to_the_mocap_gates(flight, tmp_path):
    """The flight's MoCap gates each moved 5 cm in its own direction, given as a track file with
    a 5 cm sigma: the filter writes its final gate estimates (``map_localized.json``, a track
    file) and the gates it saw come closer to the truth, with a smaller posterior sigma than
    the prior. (A shift common to all gates is not observable against the start state's
    prior; evo's alignment removes it from the APE anyway.)"""
    from gatepose.dataset.tii import read_flight
    from gatepose.localization.gatemap import load_gate_map, map_from_flight

    truth = map_from_flight(read_flight(flight))
    u = np.random.default_rng(2).normal(size=(len(truth), 3))
    shifts = 0.05 * u / np.linalg.norm(u, axis=1, keepdims=True)
    gates = [{"id": int(i), "T_w_g": geo.se3(T[:3, :3], T[:3, 3] + d).tolist()}
             for i, T, d in zip(truth.gate_ids, truth.T_w_g, shifts)]
    (tmp_path / "biased.json").write_text(json.dumps({"gates": gates, "sigma_m": 0.05, "sigma_deg": 1.0}))
    res = _run(flight, map=str(tmp_path / "biased.json"), out_dir=tmp_path / "out")
    before, after = np.array(res.map_after["error_before_cm"]), np.array(res.map_after["error_after_cm"])
    np.testing.assert_allclose(before, 5.0, atol=1e-6)
    refined = load_gate_map(res.files["map"])
    seen = refined.sigma_m < 0.049
    assert seen.any() and np.all(after[seen] < 0.8 * before[seen])  # 1.0, 2.0, 3.4 cm
    assert after[seen].mean() < 0.5 * before[seen].mean()
    np.testing.assert_allclose(after[~seen], before[~seen], atol=0.5)
