"""The calibration file: read back, and readable by the dataset's own loaders."""

import json

import numpy as np
import pytest

from gatepose.calibration import calibrate_flight, read_calibration, write_calibration
from gatepose.camera import Camera
from gatepose.dataset.tii import load_T_b_c
from gatepose.errors import GateposeError, InputError


@pytest.fixture(scope="module")
def result(flights):
    return calibrate_flight(flights["default"])


def test_round_trip_and_dataset_shapes(result, tmp_path):
    p = write_calibration(tmp_path / "calib.json", result)
    cal = read_calibration(p)
    assert np.allclose(cal.T_b_c, result.T_b_c, atol=1e-9)
    assert cal.time_offset_s == pytest.approx(result.time_offset_s)
    assert np.allclose(cal.camera.K, result.calibration.camera.K) and cal.key == "ellipse"
    # drone_to_camera.json and the camera calibration JSON readers take the file as it is
    assert np.allclose(load_T_b_c(p, key="ellipse"), result.T_b_c, atol=1e-9)
    assert np.allclose(Camera.from_file(p).dist, result.calibration.camera.dist)
    data = json.loads(p.read_text())
    for name in ("T_b_c", "time_offset_s", "K", "dist", "T_b_c_std", "time_offset_s_std", "K_std"):
        assert name in data
    assert np.array(data["K_std"]).shape == (3, 3) and len(data["T_b_c_std"]["rotation_deg"]) == 3


@pytest.mark.parametrize("text, field", [("{", "not valid JSON"), ('{"rotation": {}}', "rotation"),
                                         ('{"rotation": {"ellipse": {"w": 1}}}', "translation")])
def test_bad_files_are_one_error(tmp_path, text, field):
    p = tmp_path / "bad.json"
    p.write_text(text)
    with pytest.raises(GateposeError, match=field):
        read_calibration(p)


def test_bad_time_offset(result, tmp_path):
    p = write_calibration(tmp_path / "c.json", result)
    data = json.loads(p.read_text())
    data["time_offset_s"] = "soon"
    p.write_text(json.dumps(data))
    with pytest.raises(InputError, match="time_offset_s"):
        read_calibration(p)
