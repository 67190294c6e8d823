"""Map error over a flight on disk: label baseline with exact labels, matching, definitions."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from gatepose.camera import Camera
from gatepose.containers import GateLabel, MapGate
from gatepose.errors import ConfigError, InputError
from gatepose.gate import GateModel
from gatepose.geometry import GATE_FLIP, invert, rpy_to_matrix, se3
from gatepose.evaluation.map_error import MapErrorTracker, MapOptions, map_flight, map_flight_all, match_map

CAM = Camera.preset("tii-ellipse-lemniscate")
GATE = GateModel()


def project_flight_labels(flight, T_b_c, noise_px: float = 0.0, seed: int = 0):
    """Independent label projection: every gate whose 4 inner corners are in the image (as seen)."""
    rng = np.random.default_rng(seed)
    labels = []
    for r in range(len(flight)):
        if not flight.valid[r]:
            labels.append(None)
            continue
        T_c_w = invert(flight.T_w_b[r] @ T_b_c)
        per = []
        for k in range(flight.n_gates):
            T_c_g = T_c_w @ flight.T_w_g_rigid[r, k]
            if T_c_g[:3, 0] @ T_c_g[:3, 3] < 0:  # seen from behind: corners named as seen
                T_c_g = T_c_g @ GATE_FLIP
            pix, ok = CAM.project(GATE.inner_corners() @ T_c_g[:3, :3].T + T_c_g[:3, 3])
            if ok.sum() == 0:
                continue
            pix = np.where(ok[:, None], pix + rng.normal(0, noise_px, pix.shape) if noise_px else pix, 0.0)
            vis = np.where(ok, 2, 0)
            p = pix[ok]
            lo, hi = p.min(0), p.max(0)
            per.append(GateLabel(np.r_[(lo + hi) / 2, hi - lo + 1], pix, vis))
        labels.append(per)
    return labels


@pytest.fixture
def flight_dir(tmp_path):
    from gatepose.dataset.tii import load_T_b_c, write_flight
    from tests.factories import make_flight

    flight = make_flight(240, n_gates=4, name="flight-06a-ellipse", nan_rows=(5, 6))
    T_b_c = load_T_b_c(flight_name=flight.name)
    flight = dataclasses.replace(flight, labels=project_flight_labels(flight, T_b_c))
    layout = write_flight(flight, tmp_path, write_500hz=False)
    return layout.dir


def test_match_map_hungarian_and_threshold():
    true = np.stack([se3(np.eye(3), [0.0, 0, 0]), se3(np.eye(3), [3.0, 0, 0]), se3(np.eye(3), [9.0, 0, 0])])
    # Greedy nearest would give map gate 0 (at 1.4) to true 0 and leave map gate 1 (at 1.6) for
    # true 1 at 1.4 m; both optimal. Put them so that greedy is wrong: map at 1.6 and 2.9.
    mp = np.stack([se3(np.eye(3), [1.6, 0, 0]), se3(np.eye(3), [2.9, 0, 0]), se3(np.eye(3), [20.0, 0, 0])])
    pairs = match_map(mp, true, 2.0)
    got = {(i, j): round(dt, 6) for i, j, dt, _ in pairs}
    assert got == {(0, 0): 1.6, (1, 1): 0.1}  # the 20 m gate is spurious, true gate 2 missed
    flipped = np.stack([se3(np.eye(3), [0.0, 0, 0]) @ GATE_FLIP])
    assert match_map(flipped, true[:1])[0][3] == pytest.approx(0.0)


def test_tracker_pooled_definition():
    true = np.stack([se3(np.eye(3), [0.0, 0, 0]), se3(np.eye(3), [5.0, 0, 0])])
    tr = MapErrorTracker(true, [1, 2])
    tr.record([MapGate(se3(np.eye(3), [0.1, 0, 0]), 1)])
    tr.record([MapGate(se3(np.eye(3), [0.3, 0, 0]), 2), MapGate(se3(np.eye(3), [5.0, 0.2, 0]), 1)])
    mean, std, n = tr.pooled()
    assert n == 3
    assert mean == pytest.approx(np.mean([10, 30, 20]))
    assert std == pytest.approx(np.std([10, 30, 20]))
    gates, spurious, missed = tr.finalize([MapGate(se3(np.eye(3), [0.3, 0, 0]), 2)])
    assert missed == [2] and spurious == 0
    assert gates[0].mean_t_cm == pytest.approx(20.0) and gates[0].final_t_cm == pytest.approx(30.0)
    assert gates[1].n_samples == 1 and not gates[1].matched


def test_label_baseline_exact_labels_tiny_error(flight_dir, tmp_path):
    results = map_flight_all(flight_dir, use_labels=True, mappers=("paper", "track"), options=MapOptions(out_dir=tmp_path / "out"))
    paper, track = results
    for r in results:
        assert r.missed == [] and r.spurious == 0
        assert r.n_poses > 100
        assert r.n_valid_images == 238  # two MoCap dropout rows skipped
    # Labels written to 6 decimals of the normalised coordinates: sub-pixel, error ~ mm-cm.
    assert track.final_mean_t_cm < 3.0 and paper.final_mean_t_cm < 5.0
    assert track.mean_t_cm < 5.0
    assert track.final_mean_r_deg < 2.0
    out = tmp_path / "out"
    assert (out / "map.png").stat().st_size > 1000
    data = json.loads((out / "map_track.json").read_text())
    assert data["mapper"] == "track" and len(data["gates"]) == 4
    assert "| **all** |" in (out / "map_paper.md").read_text()


def test_map_flight_single_and_max_frames(flight_dir):
    r = map_flight(flight_dir, use_labels=True, mapper="track", options=MapOptions(max_frames=50, stride=2))
    assert r.mapper == "track" and r.n_images == 50


def test_camera_extrinsics_error_shows(flight_dir):
    # A wrong extrinsic (5 deg) must show up as a larger error: the evaluation is not blind.
    from gatepose.dataset.tii import load_T_b_c

    T_b_c = load_T_b_c(flight_name="flight-06a-ellipse")
    bad = T_b_c.copy()
    bad[:3, :3] = T_b_c[:3, :3] @ rpy_to_matrix([0.0, np.deg2rad(5), 0.0])
    good = map_flight(flight_dir, use_labels=True, mapper="track")
    worse = map_flight(flight_dir, use_labels=True, mapper="track", options=MapOptions(T_b_c=bad))
    assert worse.final_mean_t_cm > good.final_mean_t_cm + 10


def test_bad_arguments(flight_dir, tmp_path):
    with pytest.raises(ConfigError):
        map_flight(flight_dir)  # neither model nor labels
    with pytest.raises(ConfigError):
        map_flight(flight_dir, model="m.onnx", use_labels=True)
    with pytest.raises(InputError):
        map_flight(tmp_path / "nope", use_labels=True)


def test_model_path_runs_detector(tmp_path):
    # The tiny test model (random-ish weights) on gray images: the detector path runs end to end.
    from pathlib import Path

    from tests.factories import make_flight_dir

    model = Path(__file__).resolve().parents[1] / "data" / "tiny-pose.onnx"
    if not model.exists():
        pytest.skip("tests/data/tiny-pose.onnx not built")
    fdir = make_flight_dir(tmp_path, name="flight-06a-ellipse", n_frames=6, with_images=True)
    paper, track = map_flight_all(fdir, model=model, mappers=("paper", "track"),
                                  options=MapOptions(max_frames=4, strip_frames=2, out_dir=tmp_path / "o"))
    assert paper.n_images == 4 and paper.n_valid_images == 4
    assert paper.source == str(model) and paper.imgsz is not None
    assert (tmp_path / "o" / "detections.jpg").exists()


class _NoGates:
    """A detector that finds nothing (the test is about which frames reach it)."""

    def __init__(self):
        self.calls = 0

    def detect(self, image):
        self.calls += 1
        return []


def test_unreadable_images_are_named_counted_and_skipped(tmp_path, capfd):
    from tests.factories import make_flight_dir

    d = make_flight_dir(tmp_path, n_frames=8, with_images=True)
    jpgs = sorted(d.rglob("frame_*.jpg"))
    data = jpgs[2].read_bytes()
    jpgs[2].write_bytes(data[: len(data) // 2])  # truncated mid-scan
    jpgs[5].write_bytes(b"not a jpeg at all")
    jpgs[6].write_bytes(b"")
    det = _NoGates()
    res = map_flight(d, model=det)
    out = capfd.readouterr()
    assert "Premature end of JPEG" not in out.err and "imread" not in out.err  # OpenCV says nothing
    assert det.calls == 5 and res.n_valid_images == 5  # the 3 bad frames never reach the detector
    assert [u.split(": ", 1)[0] for u in res.unreadable_images] == [str(jpgs[k]) for k in (2, 5, 6)]
    for u, why in zip(res.unreadable_images, ("truncated JPEG", "cannot decode", "empty image")):
        assert why in u
    assert f"unreadable images skipped: 3 (first: {jpgs[2]}: truncated JPEG" in res.summary()
    assert len(res.to_dict()["unreadable_images"]) == 3


def test_a_missing_image_folder_is_one_error(tmp_path, capfd):
    import shutil

    from tests.factories import make_flight_dir

    d = make_flight_dir(tmp_path, n_frames=8, with_images=True)
    folder = sorted(d.rglob("frame_*.jpg"))[0].parent
    shutil.rmtree(folder)
    det = _NoGates()
    with pytest.raises(InputError, match=r"image folder of flight .* not found") as e:
        map_flight(d, model=det)
    assert str(folder) in str(e.value) and det.calls == 0
    assert "WARN" not in capfd.readouterr().err
