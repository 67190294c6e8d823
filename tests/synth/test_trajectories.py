"""Trajectories: geometry against the curves' implicit equations, derivatives against
finite differences, attitude against its definition (thrust along a + g, yaw along v)."""

import numpy as np
import pytest

from gatepose.errors import ConfigError
from gatepose.synth.track import default_track
from gatepose.synth.trajectories import GRAVITY, TrajectoryConfig, make_trajectory


@pytest.fixture(scope="module", params=["ellipse", "lemniscate"])
def traj(request):
    return make_trajectory(request.param, wobble_m=0.0)


def _dense(tr, n=6000):
    t = np.linspace(0.0, tr.duration_s, n)
    return t, tr.sample(t)


def test_paths_lie_on_their_curves(traj):
    _, s = _dense(traj)
    x, y, z = (s.position - np.array([0, 0, 0.7])).T
    if traj.config.kind == "ellipse":
        resid = (x / 9.0) ** 2 + (y / 1.5) ** 2 - 1
    else:
        a, b = 6.0, 0.708
        Y = y / b  # the scaled curve is the Bernoulli lemniscate (x^2+Y^2)^2 = a^2 (x^2 - Y^2)
        resid = ((x**2 + Y**2) ** 2 - a**2 * (x**2 - Y**2)) / a**4
    assert np.abs(resid).max() < 1e-6
    assert np.abs(z).max() < 1e-12


def test_two_laps_arc_length():
    tr = make_trajectory("ellipse")
    A, B = 9.0, 1.5
    h = ((A - B) / (A + B)) ** 2  # Ramanujan's second approximation of the perimeter
    perim = np.pi * (A + B) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h)))
    assert tr.length_m == pytest.approx(2 * perim, rel=1e-5)


def test_derivatives_match_finite_differences(traj):
    t, s = _dense(traj, 20000)
    dt = t[1] - t[0]
    v_fd = np.gradient(s.position, dt, axis=0)
    a_fd = np.gradient(s.velocity, dt, axis=0)
    assert np.abs(v_fd - s.velocity)[2:-2].max() < 0.01  # m/s
    scale = np.linalg.norm(s.acceleration, axis=1).max()
    assert np.abs(a_fd - s.acceleration)[2:-2].max() < 0.01 * scale


def test_speed_profile_starts_and_ends_at_rest_and_respects_top_speed(traj):
    t, s = _dense(traj)
    assert s.speed[0] < 1e-6 and s.speed[-1] < 1e-6
    top = 21.8 if traj.config.kind == "ellipse" else 10.0
    assert s.speed.max() <= top + 1e-6
    assert s.speed.max() > 0.8 * top  # the profile does reach (near) its top speed


def test_speed_scale_slows_down():
    fast = make_trajectory("lemniscate")
    slow = make_trajectory("lemniscate", speed_scale=0.25)
    assert slow.top_speed_m_s == pytest.approx(0.25 * fast.top_speed_m_s, rel=0.05)
    assert slow.motion_s > 3.5 * fast.motion_s


def test_attitude_is_a_quadrotors(traj):
    _, s = _dense(traj, 3000)
    R = s.R_w_b
    assert np.allclose(np.einsum("nji,njk->nik", R, R), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0)
    f = s.acceleration + np.array([0, 0, GRAVITY])
    f /= np.linalg.norm(f, axis=1, keepdims=True)
    assert np.allclose(R[:, :, 2], f, atol=1e-9)  # thrust axis along a + g
    moving = s.speed > 0.5
    v = s.velocity[moving] / s.speed[moving, None]
    # yaw along the velocity: body y is orthogonal to it, body x points along it
    assert np.abs(np.sum(R[moving, :, 1] * v, axis=1)).max() < 1e-6
    assert np.min(np.sum(R[moving, :, 0] * v, axis=1)) > 0.0


def test_body_rates_match_finite_differences(traj):
    t, s = _dense(traj, 20000)
    dt = t[1] - t[0]
    R = s.R_w_b
    dR = np.einsum("nji,njk->nik", R[:-1], R[1:])  # R_i^T R_{i+1} ~ I + [w dt]x
    w_fd = np.stack([dR[:, 2, 1] - dR[:, 1, 2], dR[:, 0, 2] - dR[:, 2, 0], dR[:, 1, 0] - dR[:, 0, 1]], 1) / (2 * dt)
    w_mid = 0.5 * (s.omega_b[1:] + s.omega_b[:-1])
    assert np.abs(w_fd - w_mid).max() < 0.02 * max(1.0, np.abs(w_mid).max())


def test_paths_pass_through_the_gate_openings(traj):
    track = default_track()
    _, s = _dense(make_trajectory(traj.config.kind), 40000)  # with the default wobble
    half = track.gate_model.inner_side / 2
    for T in track.T_w_g:
        p_g = (s.position - T[:3, 3]) @ T[:3, :3]  # points in the gate frame
        cross = np.where(np.diff(np.sign(p_g[:, 0])) != 0)[0]
        near = cross[np.abs(p_g[cross, 1]) < 1.0]
        assert len(near) >= 2  # two laps -> at least two passes
        for i in near:
            assert abs(p_g[i, 1]) < half - 0.3 and abs(p_g[i, 2]) < half - 0.25


@pytest.mark.parametrize("kw", [{"kind": "circle"}, {"laps": 0}, {"top_speed": -1.0},
                                {"speed_scale": 0.0}, {"hover_s": -1.0}, {"centre": (0, 0)}])
def test_bad_config_raises(kw):
    with pytest.raises(ConfigError):
        TrajectoryConfig(**kw)


def test_wobble_seed_varies_the_path_and_none_keeps_it():
    t = np.linspace(0, 5, 200)
    a = make_trajectory("ellipse").sample(t).position
    b = make_trajectory("ellipse").sample(t).position
    c = make_trajectory("ellipse", wobble_seed=7).sample(t).position
    d = make_trajectory("ellipse", wobble_seed=7).sample(t).position
    assert np.array_equal(a, b) and np.array_equal(c, d)
    diff = np.linalg.norm(a - c, axis=1)
    assert 0.002 < diff.max() < 0.1  # cm-level, a different tracking error


# --------------------------------------------------- as TII's generators fly them
def test_start_point_and_direction_are_the_generators(traj):
    s = traj.sample(np.array([traj.config.hover_s, traj.config.hover_s + 0.5]))
    if traj.config.kind == "ellipse":  # ellipse.py: phi from -pi/2 (0, -1.5), phi increasing
        np.testing.assert_allclose(s.position[0], [0.0, -1.5, 0.7], atol=5e-3)
        assert s.velocity[1, 0] > 0 and s.position[1, 1] < -1.4
    else:  # lemniscate.py: from the centre crossing to the +x tip over y > 0
        np.testing.assert_allclose(s.position[0], [0.0, 0.0, 0.7], atol=5e-3)
        assert s.position[1, 0] > 0 and s.position[1, 1] > 0


def test_reference_speeds_sit_where_the_generators_put_them():
    lem = make_trajectory("lemniscate")
    half = lem.lap_length_m / 4
    # lemniscate.py: 0, 4, 8, 6, 10 at the half-lobe ends of lap 1, reversed on lap 2
    np.testing.assert_allclose(lem.reference_speed(half * np.arange(9)), [0, 4, 8, 6, 10, 6, 8, 4, 0], atol=1e-4)
    ell = make_trajectory("ellipse")
    lap = ell.lap_length_m
    # ellipse.py: the angular rate ramps 0 -> top / 9 m over lap 1 and back over lap 2; at the
    # start point (the long side, |dp/du| = 9 m) the lap-1 end is the top speed
    assert ell.reference_speed(np.array([0.0, lap, 2 * lap])) == pytest.approx([0.0, 21.8, 0.0], abs=1e-3)
    s = np.linspace(0.05, lap - 0.05, 50)
    np.testing.assert_allclose(ell.reference_speed(lap + s), ell.reference_speed(lap - s), rtol=1e-3)  # lap 2 mirrors lap 1
    assert ell.reference_speed(np.array([lap / 4]))[0] < 0.25 * ell.reference_speed(np.array([lap / 2]))[0]  # tip vs side


@pytest.mark.parametrize("kind,cap", [("ellipse", 40.0), ("lemniscate", 40.0), ("ellipse", 20.0)])
def test_acceleration_cap_holds(kind, cap):
    tr = make_trajectory(kind, wobble_m=0.0, max_lateral_accel=cap)
    t = np.arange(0.0, tr.duration_s, 0.0007)
    s = tr.sample(t)
    assert np.linalg.norm(s.acceleration, axis=1).max() <= cap * 1.005
    # never faster than the generator, but for the 0.1 s smoothing where it brakes hard (< 1 m/s)
    assert np.all(s.speed <= tr.reference_speed(s.s) + 1.0)
