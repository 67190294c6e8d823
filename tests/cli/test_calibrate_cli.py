"""``gatepose calibrate`` and ``--calibration`` on label project / map: end to end on a
labels-only simulated flight (tests/calibration/conftest.py's error sources)."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from gatepose.cli.main import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "calibration"))
from conftest import make_flight  # noqa: E402

from gatepose.synth.errors import FlightErrors  # noqa: E402


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    return make_flight(tmp_path_factory.mktemp("cli_calib"), "flight-05a-ellipse", FlightErrors(), duration_s=3.0)


def test_calibrate_json_names_and_file(flight, tmp_path, capsys):
    out = tmp_path / "calib.json"
    assert main(["calibrate", str(flight), "--labels", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    truth = json.loads((flight / "sim_truth.json").read_text())
    for name in ("T_b_c", "time_offset_s", "K", "dist"):
        assert np.array(doc[name]).shape == np.array(truth[name]).shape
    assert abs(doc["time_offset_s"] - truth["time_offset_s"]) < 0.5e-3
    assert doc["time_offset_s_std"] > 0 and out.is_file()
    assert doc["gate_source"] == "markers" and doc["notes"] == []  # the default: the gates' markers
    assert all(v > 0 for v in doc["std_parts"]["gate_prior"].values())  # the markers' 1 mm prior


def test_gate_prior_flags(flight, tmp_path, capsys):
    out = tmp_path / "calib.json"
    assert main(["calibrate", str(flight), "--labels", "--out", str(out), "--json", "--gate-marker-mm", "0",
                 "--max-frames", "60"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert all(v == 0 for v in doc["std_parts"]["gate_prior"].values())
    assert doc["std_parts"]["jacobian"] == doc["std_parts"]["frames"]
    assert main(["calibrate", str(flight), "--labels", "--out", str(out), "--gate-rigid-deg", "-1"]) == 3  # ConfigError


def _gaps(truth_dir: Path, mine_dir: Path) -> list:
    """Corner distances (px) of visible truth corners to the nearest-box label's."""
    from gatepose.dataset.labels import read_labels

    out = []
    for f in sorted(truth_dir.glob("*.txt")):
        mine = read_labels(mine_dir / f.name) if (mine_dir / f.name).exists() else []
        for la in read_labels(f):
            if mine:
                lb = min(mine, key=lambda x: np.abs(x.box_xywh - la.box_xywh).sum())
                k = (la.visibility == 2) & (lb.visibility > 0)
                out += list(np.linalg.norm(la.corners_px[k] - lb.corners_px[k], axis=1))
    return out


def test_label_project_with_calibration_matches_the_images(flight, tmp_path):
    calib = tmp_path / "calib.json"
    assert main(["calibrate", str(flight), "--labels", "--out", str(calib)]) == 0
    for name, extra in (("plain", []), ("calibrated", ["--calibration", str(calib)])):
        assert main(["label", "project", str(flight), "--out", str(tmp_path / name), "--no-coco", *extra]) == 0
    truth = flight / f"label_{flight.name}"
    assert np.median(_gaps(truth, tmp_path / "calibrated")) < 1.5 < np.median(_gaps(truth, tmp_path / "plain"))


def test_calibration_flag_clashes_and_missing_file(flight, tmp_path, capsys):
    calib = tmp_path / "nope.json"
    assert main(["label", "project", str(flight), "--out", str(tmp_path / "o"), "--calibration", str(calib)]) == 2
    assert "calibration file not found" in capsys.readouterr().err
    assert main(["label", "project", str(flight), "--out", str(tmp_path / "o"), "--calibration", str(calib),
                 "--time-offset-ms", "3"]) == 3


def test_map_labels_with_calibration(flight, tmp_path, capsys):
    calib = tmp_path / "calib.json"
    assert main(["calibrate", str(flight), "--labels", "--out", str(calib)]) == 0
    capsys.readouterr()
    errs = {}
    for name, extra in (("plain", []), ("calibrated", ["--calibration", str(calib)])):
        assert main(["map", str(flight), "--labels", "--mapper", "track", "--json", *extra]) == 0
        errs[name] = json.loads(capsys.readouterr().out)["final_mean_t_cm"]
    assert errs["calibrated"] < errs["plain"]


class _TruthDetector:
    """A stand-in for the exported detector: returns, image after image, the flight's own
    image-truth corners (visible ones with confidence 1, the rest 0), in the order
    ``calibrate --model`` reads the images (valid rows on the stride, ascending)."""

    def __init__(self, labels: list):
        self._labels = iter(labels)

    def detect(self, image_bgr):
        from gatepose.containers import Detection

        out = []
        for lb in next(self._labels) or []:
            c, wh = np.asarray(lb.box_xywh[:2]), np.asarray(lb.box_xywh[2:])
            out.append(Detection(np.r_[c - wh / 2, c + wh / 2], 0.9, np.asarray(lb.corners_px, float),
                                 np.where(lb.visibility == 2, 1.0, 0.0)))
        return out


def test_calibrate_from_a_model_reads_its_corners(flight, tmp_path, capsys, monkeypatch):
    import shutil

    import cv2

    from gatepose.dataset.tii import read_flight
    from gatepose.runtime.config import DetectorConfig

    d = tmp_path / flight.name
    shutil.copytree(flight, d)
    fl = read_flight(d)
    black = np.zeros((480, 640, 3), np.uint8)
    for p in fl.image_paths:
        p.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(p), black)
    rows = [r for r in range(0, len(fl), 3) if fl.valid[r]]  # --stride 3
    monkeypatch.setattr(DetectorConfig, "make_detector", lambda self, model: _TruthDetector([fl.labels[r] for r in rows]))
    model = tmp_path / "det.onnx"
    model.write_bytes(b"")  # never loaded: make_detector is replaced
    out = tmp_path / "calib.json"
    assert main(["calibrate", str(d), "--model", str(model), "--refine", "none", "--stride", "3", "--out", str(out),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    truth = json.loads((flight / "sim_truth.json").read_text())
    assert doc["source"] == str(model) and doc["n_labels"] > 50
    assert abs(doc["time_offset_s"] - truth["time_offset_s"]) < 0.5e-3

    def deg_to_truth(T):
        R = np.asarray(T)[:3, :3].T @ np.array(truth["T_b_c"])[:3, :3]
        return np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))

    # a third of a 3-s flight's frames: well on the way from the file's mount (0.75 deg off) to the truth
    assert deg_to_truth(doc["T_b_c"]) < 0.5 * deg_to_truth(doc["T_b_c_nominal"])
