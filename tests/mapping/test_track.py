"""TrackMapper: both sides of a gate fuse into one, robust fusion, and it beats PaperMapper."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.containers import GatePose
from gatepose.errors import ConfigError
from gatepose.geometry import (GATE_FLIP, average_rotations, axis_angle_to_matrix, gate_pose_distance,
                               invert, rpy_to_matrix, se3)
from gatepose.mapping import PaperMapper, TrackMapper, TrackMapperConfig
from tests.mapping.helpers import synthetic_sequence

T_W_G = se3(rpy_to_matrix([0.0, 0.0, 0.4]), [5.0, 1.0, 1.5])


def views(n: int, seed: int, both_sides: bool = True, noise_m: float = 0.03, noise_deg: float = 2.0):
    """Camera poses in front of / behind the gate with PnP-like noisy T_c_g (as seen: flipped from behind)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        behind = both_sides and k % 2 == 1
        G = T_W_G @ GATE_FLIP if behind else T_W_G  # the pose a camera on that side reports
        # Camera 4 m in front of G's opening, looking along G's x.
        T_g_c = se3(np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]), [-4.0, 0.0, 0.0])
        T_w_c = G @ T_g_c
        dR = axis_angle_to_matrix(np.deg2rad(rng.normal(0, noise_deg, 3)))
        T_w_g_obs = se3(G[:3, :3] @ dR, G[:3, 3] + rng.normal(0, noise_m, 3))
        out.append((T_w_c, GatePose(invert(T_w_c) @ T_w_g_obs, 0.5)))
    return out


def test_gate_seen_from_both_sides_is_one_gate():
    m = TrackMapper()
    p = PaperMapper()
    for T_w_c, pose in views(40, seed=0):
        m.update(T_w_c, [pose])
        p.update(T_w_c, [pose])
    assert len(m.gates) == 1 and m.hits == [40]
    dt, dr = gate_pose_distance(m.gates[0].T_w_g, T_W_G)
    assert dt < 0.03 and np.rad2deg(dr) < 2.0
    # The paper mapper also keeps one gate, but its element-wise average of R and R @ flip
    # is far from a rotation: R diag(e, e, 1) with |e| ~ 0.18 in the alternating steady state.
    assert len(p.gates) == 1
    sv = np.linalg.svd(p.matrices[0][:3, :3], compute_uv=False)
    assert sv.min() < 0.3 and sv.max() == pytest.approx(1.0, abs=0.05)


def test_rotation_is_quaternion_average_of_canonical_observations():
    obs = views(12, seed=1)
    m = TrackMapper(init_hits=1, outlier_rot_deg=180.0, outlier_floor_m=10.0)
    for T_w_c, pose in obs:
        m.update(T_w_c, [pose])
    R_obs = []
    w = []
    cfg = m.config
    for T_w_c, pose in obs:
        R = (T_w_c @ pose.T_c_g)[:3, :3]
        # canonical: the representative nearest the true gate rotation
        if np.trace(T_W_G[:3, :3].T @ R) < np.trace(T_W_G[:3, :3].T @ R @ GATE_FLIP[:3, :3]):
            R = R @ GATE_FLIP[:3, :3]
        R_obs.append(R)
        w.append(cfg.sigma_m(pose.distance_m, pose.reprojection_error_px) ** -cfg.weight_power)
    np.testing.assert_allclose(m.gates[0].T_w_g[:3, :3], average_rotations(np.array(R_obs), np.array(w)),
                               atol=1e-9)


def test_outlier_rejected_and_single_detection_filtered():
    m = TrackMapper()
    obs = views(10, seed=2, both_sides=False, noise_m=0.01)
    for T_w_c, pose in obs:
        m.update(T_w_c, [pose])
    before = m.gates[0].T_w_g.copy()
    # 1.2 m off (inside the 2 m association radius) -> an outlier, not fused, no new gate.
    T_w_c = obs[0][0]
    bad = se3(T_W_G[:3, :3], T_W_G[:3, 3] + [0.0, 1.2, 0.0])
    m.update(T_w_c, [GatePose(invert(T_w_c) @ bad, 0.5)])
    assert m.n_rejected == 1 and len(m.gates) == 1 and m.hits == [10]
    np.testing.assert_allclose(m.gates[0].T_w_g, before)
    # A lone detection far away is a candidate, not a gate (min_hits = 10).
    far = se3(np.eye(3), [20.0, 0.0, 1.5])
    m.update(T_w_c, [GatePose(invert(T_w_c) @ far, 0.5)])
    assert len(m.gates) == 1 and len(m.candidates) == 2


def test_initial_outlier_removed_by_robust_start():
    m = TrackMapper()
    obs = views(12, seed=3, both_sides=False, noise_m=0.01)
    T_w_c = obs[0][0]
    first_bad = se3(T_W_G[:3, :3], T_W_G[:3, 3] + [0.0, 0.0, 1.0])
    m.update(T_w_c, [GatePose(invert(T_w_c) @ first_bad, 0.5)])
    listed = []
    for T_w_c, pose in obs:
        m.update(T_w_c, [pose])
        listed.append(len(m.gates))
    # the robust start at the 10th pose drops the bad one; the gate is listed once 10 fused
    # poses remain (the 10th good one), never with the bad one in it
    assert listed == [0] * 9 + [1] * 3
    dt, _ = gate_pose_distance(m.gates[0].T_w_g, T_W_G)
    assert dt < 0.03 and m.n_rejected == 1


def test_merge_close_tracks():
    m = TrackMapper(init_hits=1, min_hits=1, assoc_threshold_m=0.3, merge_threshold_m=1.0)
    T = np.eye(4)
    m.update(T, [GatePose(se3(np.eye(3), [0.0, 0, 5.0]), 0.5)])
    m.update(T, [GatePose(se3(np.eye(3), [0.5, 0, 5.0]), 0.5)])  # new track (0.5 > 0.3), then merged
    assert len(m.gates) == 1 and m.hits == [2]
    w = [m.config.weight(m.config.sigma_m(d, 0.5)) for d in (5.0, np.hypot(0.5, 5.0))]
    x = w[1] * 0.5 / (w[0] + w[1])  # weighted mean of the two centres
    np.testing.assert_allclose(m.gates[0].T_w_g[:3, 3], [x, 0, 5.0], atol=1e-12)


def mean_final_error(mapper, frames, gates):
    for _, poses, T_meas in frames:
        mapper.update(T_meas, poses)
    errs = []
    for T_true in gates:
        d = [np.linalg.norm(g.T_w_g[:3, 3] - T_true[:3, 3]) for g in mapper.gates]
        errs.append(min(d) if d else np.inf)
    return float(np.mean(errs)), len(mapper.gates)


@pytest.mark.parametrize("seed", [0, 1])
def test_beats_paper_mapper_on_noisy_detections(seed):
    frames, gates = synthetic_sequence(frames_per_lap=120, noise_px=1.0, outlier_rate=0.05,
                                       cam_rot_noise_deg=0.3, seed=seed)
    e_track, n_track = mean_final_error(TrackMapper(), frames, gates)
    e_paper, _ = mean_final_error(PaperMapper(), frames, gates)
    assert n_track == 4
    assert e_track < e_paper, (e_track, e_paper)
    assert e_track < 0.10


@pytest.mark.parametrize("kwargs", [{"min_hits": 0}, {"outlier_k": -1.0}, {"nonsense": 1}])
def test_bad_config(kwargs):
    with pytest.raises(ConfigError):
        TrackMapper(**kwargs)


def test_config_object():
    cfg = TrackMapperConfig(min_hits=7)
    assert TrackMapper(cfg).config.min_hits == 7
    assert cfg.sigma_m(10.0, 0.0) > cfg.sigma_m(2.0, 0.0) > 0


@pytest.mark.parametrize("roll_deg", [0.0, 60.0, -85.0, 170.0])
def test_banked_camera_corners_named_as_seen_map_upright(roll_deg):
    """A banked camera names the corners as they look (image order); PnP then returns the
    gate turned about its normal, and both mappers turn it back with the world's up."""
    from gatepose.labelling.projection import image_corner_order
    from gatepose.pose import estimate_gate_pose
    from tests.mapping.helpers import CAM, GATE

    T_g_c = se3(np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]), [-4.0, 0.3, -0.2])
    roll = se3(axis_angle_to_matrix(np.array([0.0, 0.0, np.deg2rad(roll_deg)])), np.zeros(3))
    T_w_c = T_W_G @ T_g_c @ roll
    T_c_g = invert(T_w_c) @ T_W_G
    corners_c = (T_c_g[:3, :3] @ GATE.inner_corners().T).T + T_c_g[:3, 3]
    px, ok = CAM.project(corners_c)
    assert ok.all()
    px = px[image_corner_order(T_c_g)]
    pose = estimate_gate_pose(px, CAM, GATE)
    assert pose.ok
    for mapper in (TrackMapper(TrackMapperConfig(min_hits=1)), PaperMapper()):
        mapper.update(T_w_c, [pose])
        dt, dr = gate_pose_distance(mapper.gates[0].T_w_g, T_W_G)
        assert dt < 1e-3 and np.rad2deg(dr) < 0.05, (type(mapper).__name__, roll_deg)


def _approach(distances, rng, border_px: float, bias=None):
    """Observations of ``T_W_G`` on a straight approach at 30 deg from its normal:
    ``(T_w_c, GatePose)`` per distance, PnP-like noise (1 cm, 0.5 deg) and 0.5 px
    reprojection error; ``bias`` ``(dt (3,) m in the gate frame, yaw deg)`` shifts and
    turns every pose, ``border_px`` their corners' distance to the image border."""
    out = []
    a = np.deg2rad(30.0)
    for d in distances:
        f = np.array([np.cos(a), -np.sin(a), 0.0])  # viewing direction in the gate frame
        T_g_c = se3(np.stack([np.cross(f, [0.0, 0, -1]), [0.0, 0, -1], f], axis=1), -d * f)
        T_w_c = T_W_G @ T_g_c
        dt, yaw = bias if bias is not None else (np.zeros(3), 0.0)
        dR = axis_angle_to_matrix(np.deg2rad(rng.normal(0, 0.5, 3)) + np.deg2rad([0.0, 0.0, yaw]))
        T_w_g = T_W_G @ se3(dR, np.asarray(dt) + rng.normal(0, 0.01, 3))
        out.append((T_w_c, GatePose(invert(T_w_c) @ T_w_g, 0.5, border_px=border_px)))
    return out


def test_views_of_a_gate_cut_off_by_the_image_edge_are_not_fused():
    """The failure of test flights 06a / 09a (docs/results.md, issue 19): near a gate that
    runs out of the picture the detector still returns 4 corners, the unseen ones at the
    edge, and PnP gives poses biased by 10-20 cm and ~10 deg with a small reprojection
    error. They are the closest views, which the distance weighting favours: fused, they
    drag the gate; ignored (corners within ``border_margin_px`` of the border), the map
    keeps the full views' pose."""
    rng = np.random.default_rng(4)
    full = _approach(np.linspace(6.0, 2.2, 40), rng, border_px=60.0)
    cut = _approach(np.linspace(2.0, 1.2, 30), rng, border_px=0.0, bias=([0.15, 0.05, 0.0], 10.0))
    errors = {}
    for margin in (0.0, TrackMapperConfig().border_margin_px):
        m = TrackMapper(border_margin_px=margin)
        for T_w_c, pose in full + cut:
            m.update(T_w_c, [pose])
        assert len(m.gates) == 1
        errors[margin] = gate_pose_distance(m.gates[0].T_w_g, T_W_G)
        assert m.n_ignored == (len(cut) if margin > 0 else 0)
    dt_old, dr_old = errors[0.0]
    dt_new, dr_new = errors[TrackMapperConfig().border_margin_px]
    assert dt_old > 0.08 and np.rad2deg(dr_old) > 5.0  # without the rule: the cut-off views dominate
    assert dt_new < 0.02 and np.rad2deg(dr_new) < 1.0
    # a pose just outside the margin still counts
    m = TrackMapper()
    for T_w_c, pose in _approach(np.linspace(6.0, 2.2, 12), rng, border_px=TrackMapperConfig().border_margin_px):
        m.update(T_w_c, [pose])
    assert m.n_ignored == 0 and m.hits == [12]
    # margin 0 turns the rule off, also for corners outside the image (negative border_px)
    m = TrackMapper(border_margin_px=0.0)
    for T_w_c, pose in _approach(np.linspace(6.0, 2.2, 12), rng, border_px=-3.0):
        m.update(T_w_c, [pose])
    assert m.n_ignored == 0 and m.hits == [12]
