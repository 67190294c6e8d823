"""Flight simulator: labels vs project_labels of the CSV, read-back, determinism, resume,
and each error source doing what it says (checked against an independent computation)."""

import filecmp
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gatepose.camera import Camera
from gatepose.containers import GateLabel
from gatepose.dataset.tii import column_order, dropout_counts, load_T_b_c, read_flight
from gatepose.errors import ConfigError
from gatepose.labelling.projection import ProjectionConfig, project_labels
from gatepose.synth.flight import FlightErrors, FlightSimConfig, plan_flight, render_visibility, simulate_flight
from gatepose.synth.mocap import MocapConfig
from gatepose.synth.track import FLIGHT_GATE_MODEL

# a tiny flight that starts in motion with gates in view (0.2 s, 24 frames)
TINY = dict(trajectory="ellipse", lighting="medium", blur="high", duration_s=0.2, speed_scale=0.3,
            start_s=5.0, seed=3, progress=False)

# the CSV's rows as they are (no MoCap smoothing): the simulator's labels are projections of them
RAW_ROWS = ProjectionConfig(gate_model=FLIGHT_GATE_MODEL, mocap_smoothing_ms=0.0)


def _files(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*") if p.is_file())


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("flight")
    cfg = FlightSimConfig(**TINY, errors=FlightErrors.none())
    return root, cfg, simulate_flight(root, cfg)


def _max_corner_diff(labels_a, labels_b, strict=True):
    """Max |corner difference| (px) over corners visible in both; labels matched by box.

    ``strict``: both sides must label the same number of gates in every frame (with
    error sources on, a gate at the image border may be in one and not the other)."""
    worst, n = 0.0, 0
    for a, b in zip(labels_a, labels_b):
        if strict:
            assert len(a) == len(b)
        for la in a:
            if not b:
                continue
            lb = min(b, key=lambda x: np.abs(x.box_xywh - la.box_xywh).sum())
            if np.abs(lb.box_xywh - la.box_xywh).max() > 40:
                continue
            m = (la.visibility > 0) & (lb.visibility > 0)
            if m.any():
                worst = max(worst, float(np.abs(la.corners_px[m] - lb.corners_px[m]).max()))
                n += int(m.sum())
    return worst, n


def test_zero_error_labels_equal_projection_of_the_csv(tiny):
    root, cfg, res = tiny
    fl = read_flight(res.flight_dir)
    assert res.labels > 0
    proj = project_labels(fl, Camera.preset("tii-ellipse-lemniscate"), load_T_b_c(key="ellipse"),
                          RAW_ROWS)
    worst, n = _max_corner_diff(fl.labels, proj)
    assert n > 50 and worst < 0.5


def test_written_folder_reads_back(tiny):
    root, cfg, res = tiny
    fl = read_flight(res.flight_dir)
    assert len(fl) == res.frames == 24
    assert list(fl.table.columns) == column_order(fl.gate_ids)
    assert list(fl.gate_ids) == [1, 2, 3, 4]
    assert all(p.exists() for p in fl.image_paths)
    assert all(lab is not None for lab in fl.labels)
    assert np.all(np.diff(fl.timestamps_us) > 8000) and np.all(np.diff(fl.timestamps_us) < 8700)  # 120 Hz
    f500 = read_flight(res.flight_dir, csv="500hz")
    assert np.allclose(np.diff(f500.timestamps_us), 2000)
    import cv2
    img = cv2.imread(str(fl.image_paths[0]))
    assert img.shape == (480, 640, 3) and img.std() > 5  # a real picture, not a blank frame


def test_same_seed_same_bytes_and_resume(tiny, tmp_path):
    root, cfg, res = tiny
    again = simulate_flight(tmp_path / "a", cfg)
    d0, d1 = res.flight_dir, again.flight_dir
    assert _files(d0) == _files(d1)
    for f in _files(d0):
        assert filecmp.cmp(d0 / f, d1 / f, shallow=False), f
    # a run "killed" mid-way: some frames missing, a stray temp file; re-running completes it
    cams = sorted((d1 / f"camera_{cfg.flight_name}").glob("*.jpg"))
    for p in cams[5:15]:
        p.unlink()
    (d1 / f"label_{cfg.flight_name}" / cams[20].with_suffix(".txt").name).unlink()
    resumed = simulate_flight(tmp_path / "a", cfg)
    assert resumed.rendered == 11
    for f in _files(d0):
        assert filecmp.cmp(d0 / f, d1 / f, shallow=False), f


def _labels_only(tmp_path, errors, **kw):
    cfg = FlightSimConfig(**{**TINY, "duration_s": 1.0, **kw}, errors=errors, render=False)
    res = simulate_flight(tmp_path, cfg)
    return cfg, read_flight(res.flight_dir)


def test_extrinsic_error_is_in_the_images_not_in_the_files(tmp_path):
    err = replace(FlightErrors.none(), extrinsic_rot_deg_ellipse=1.0)
    cfg, fl = _labels_only(tmp_path, err)
    plan = plan_flight(cfg)
    cam = Camera.preset("tii-ellipse-lemniscate")
    nominal = project_labels(fl, cam, load_T_b_c(key="ellipse"), RAW_ROWS)
    true_mount = project_labels(fl, cam, plan.T_b_c_true, RAW_ROWS)
    angle = np.degrees(np.arccos((np.trace(plan.T_b_c_true[:3, :3].T @ load_T_b_c(key="ellipse")[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(1.0, abs=1e-6)
    assert _max_corner_diff(fl.labels, true_mount)[0] < 0.5
    assert _max_corner_diff(fl.labels, nominal, strict=False)[0] > 2.0  # 1 deg ~ 5 px on this lens


def test_time_offset_shifts_the_csv_clock(tmp_path):
    off = 0.008
    cfg, fl = _labels_only(tmp_path, replace(FlightErrors.none(), time_offset_s=off), speed_scale=1.0, start_s=3.0)
    plan = plan_flight(cfg)
    expect = plan.trajectory.sample(plan.t_traj_s + off).T_w_b  # MoCap state 8 ms later
    assert np.abs(fl.T_w_b[:, :3, 3] - expect[:, :3, 3]).max() < 2e-4
    lag = np.linalg.norm(fl.T_w_b[:, :3, 3] - plan.T_w_b_true[:, :3, 3], axis=1)
    speed = np.linalg.norm(plan.trajectory.sample(plan.t_traj_s).velocity, axis=1)
    assert np.allclose(lag, speed * off, rtol=0.05, atol=2e-4)


def test_intrinsics_and_gate_shape_errors(tmp_path):
    err = replace(FlightErrors.none(), focal_error=0.02, gate_nonsquare_m=0.01)
    cfg, fl = _labels_only(tmp_path, err)
    plan = plan_flight(cfg)
    K0, K1 = plan.camera_nominal.K, plan.camera_true.K
    assert abs(K1[0, 0] / K0[0, 0] - 1) == pytest.approx(0.02)
    assert abs(K1[1, 1] / K0[1, 1] - 1) == pytest.approx(0.02)
    corners = np.einsum("gij,kj->gki", plan.D[:, :3, :3], FLIGHT_GATE_MODEL.inner_corners())
    dev = np.linalg.norm(corners - FLIGHT_GATE_MODEL.inner_corners(), axis=2)
    assert 0.002 < np.sqrt(np.mean(dev**2)) < 0.03  # about 1 cm RMS off the square
    assert np.allclose(plan.D[:, 0], [1, 0, 0, 0])  # in-plane: the gates stay flat
    proj = project_labels(fl, plan.camera_true, plan.T_b_c_true, RAW_ROWS)
    assert _max_corner_diff(fl.labels, proj, strict=False)[0] > 0.5  # the square model no longer fits


def test_default_errors_give_dropouts_and_noise(tmp_path):
    cfg, fl = _labels_only(tmp_path, replace(FlightErrors(), mocap=replace(MocapConfig(), dropout_rate_hz=6.0)),
                           duration_s=3.0)
    counts = dropout_counts(fl)
    # NaN dropouts are gaps in csv_raw/mocap (the sync CSVs interpolate across them, as TII's
    # data_interpolation.py does); frozen ones stay repeated rows
    assert counts.nan == 0 and counts.frozen > 0
    raw = pd.read_csv(Path(fl.root) / "csv_raw" / f"mocap_{fl.name}.csv")
    assert np.diff(raw["timestamp"]).max() > 3 * np.median(np.diff(raw["timestamp"]))
    plan = plan_flight(cfg)
    ok = fl.valid
    err = np.linalg.norm(fl.T_w_b[ok, :3, 3] - plan.trajectory.sample(plan.t_traj_s[ok] + 0.005).T_w_b[:, :3, 3], axis=1)
    assert 1e-4 < np.median(err) < 3e-3  # mm-level MoCap noise


def test_render_visibility_hand_built():
    mask = np.full((20, 20), -1, np.int16)
    depth = np.full((20, 20), 10.0, np.float32)
    mask[:, :10] = 0  # own gate on the left at 5 m
    depth[:, :10] = 5.0
    mask[12:, 10:] = 1  # another gate, nearer (3 m), bottom right
    depth[12:, 10:] = 3.0
    lab = GateLabel([10, 10, 10, 10], [[10, 5], [10, 15], [3, 3], [10, 10]], [2, 2, 2, 0])
    v = render_visibility([lab], [np.full(4, 5.0)], mask, depth, [0])[0]
    # tl: own frame and the far background -> visible; tr: inside the nearer gate -> occluded;
    # br: own frame only -> visible; bl: outside the image stays 0
    assert v.tolist() == [2, 1, 2, 0]


@pytest.mark.parametrize("kw", [{"trajectory": "circle"}, {"lighting": "dim"}, {"blur": "x"},
                                {"duration_s": 0.0}, {"speed_scale": -1.0}, {"workers": 0}])
def test_bad_config(kw):
    with pytest.raises(ConfigError):
        FlightSimConfig(**kw)


@pytest.mark.slow
def test_process_pool_and_dask_give_identical_output(tiny, tmp_path):
    from distributed import LocalCluster

    root, cfg, res = tiny
    short = replace(cfg, duration_s=0.05, chunk=2)
    ref = simulate_flight(tmp_path / "ref", short).flight_dir
    pool = simulate_flight(tmp_path / "pool", replace(short, workers=2)).flight_dir
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        dask = simulate_flight(tmp_path / "dask", replace(short, scheduler=cluster.scheduler_address)).flight_dir
    assert _files(ref) == _files(pool) == _files(dask)
    for f in _files(ref):
        assert filecmp.cmp(ref / f, pool / f, shallow=False) and filecmp.cmp(ref / f, dask / f, shallow=False), f


def test_mocap_noise_statistics_and_dropout_kinds():
    from gatepose.geometry import rotation_angle, se3
    from gatepose.synth.mocap import measure

    T0 = se3(np.eye(3), [1.0, 2.0, 3.0])
    cfg = replace(MocapConfig(), dropout_rate_hz=0.0)
    t = np.arange(0, 20.0, 1 / 275.0) + 1e-4  # one output per MoCap sample: no interpolation smoothing
    m = measure(t, lambda tt: np.broadcast_to(T0, (len(tt), 4, 4)), T0[None], np.zeros((1, 4, 3)),
                np.random.default_rng(0), cfg)
    ok = np.all(np.isfinite(m.T_w_b[:, 0]), axis=1)
    # interpolating two independent samples shrinks the std by sqrt(s^2 + (1-s)^2), in [0.71, 1]
    pos_std = np.std(m.T_w_b[ok, :3, 3], axis=0)
    assert np.all(pos_std > 0.6 * cfg.drone_pos_sigma_m) and np.all(pos_std < 1.1 * cfg.drone_pos_sigma_m)
    ang = np.degrees(rotation_angle(m.T_w_b[ok, :3, :3]))
    rms_axis = np.sqrt(np.mean(ang**2) / 3)  # 3 independent axes
    assert 0.6 * cfg.drone_rot_sigma_deg < rms_axis < 1.1 * cfg.drone_rot_sigma_deg
    # with dropouts: NaN rows and frozen (bit-identical to the previous) rows both appear
    m2 = measure(t, lambda tt: np.broadcast_to(T0, (len(tt), 4, 4)), T0[None], np.zeros((1, 4, 3)),
                 np.random.default_rng(1), replace(MocapConfig(), dropout_rate_hz=3.0))
    nan = ~np.all(np.isfinite(m2.T_w_b[:, 0]), axis=1)
    same = np.zeros(len(t), bool)
    same[1:] = np.all(m2.T_w_b[1:] == m2.T_w_b[:-1], axis=(1, 2))
    assert nan.sum() > 10 and same.sum() > 10
    assert not np.any(m2.valid & (nan | same))
