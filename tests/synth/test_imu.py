"""The simulated IMU: ideal readings against finite differences of the trajectory, noise,
bias random walk and PT1 filter against their closed-form statistics, one realisation
shared by the camera and the 500 Hz CSV rows."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gatepose.errors import ConfigError
from gatepose.synth.flight import FlightSimConfig, plan_flight
from gatepose.synth.imu import ImuNoise, simulate_imu
from gatepose.synth.trajectories import make_trajectory


class _Still:
    """A hovering body: specific force (0, 0, g), no rotation."""

    def sample(self, t):
        n = len(t)

        class S:
            specific_force_b = np.tile([0.0, 0.0, 9.81], (n, 1))
            omega_b = np.zeros((n, 3))
        return S()


def test_ideal_imu_is_the_finite_difference_specific_force_and_rate():
    tr = make_trajectory("lemniscate")
    t = np.arange(4.0, 6.0, 0.002)
    imu = simulate_imu(tr, t, ImuNoise.none())
    h = 2e-3  # the trajectory's arc length is tabulated every 1 ms: difference across steps
    p = [tr.sample(t + d).position for d in (-h, 0.0, h)]
    acc = (p[0] - 2 * p[1] + p[2]) / h**2
    R = tr.sample(t).R_w_b
    f_ref = np.einsum("nji,nj->ni", R, acc + [0, 0, 9.81])
    assert np.abs(imu.accel_b - f_ref).max() < 0.05  # m/s^2, of accelerations up to ~20
    # body rate: log of R(t)^T R(t + h) / h (SciPy's rotation vector)
    Rm, Rp = tr.sample(t - h).R_w_b, tr.sample(t + h).R_w_b
    w_ref = Rotation.from_matrix(np.einsum("nji,njk->nik", Rm, Rp)).as_rotvec() / (2 * h)
    assert np.abs(imu.gyro_b - w_ref).max() < 0.02


def test_white_noise_and_filter_match_their_closed_form_sigma():
    t = np.arange(0.0, 200.0, 0.002)
    raw = ImuNoise.none()
    raw = replace(raw, accel_noise_density=0.04, gyro_noise_density=0.003)
    imu = simulate_imu(_Still(), t, raw, seed=1)
    assert np.std(imu.accel_b - [0, 0, 9.81]) == pytest.approx(0.04 * np.sqrt(500), rel=0.02)
    assert np.std(imu.gyro_b) == pytest.approx(0.003 * np.sqrt(500), rel=0.02)
    filt = replace(raw, accel_cutoff_hz=30.0, gyro_cutoff_hz=100.0)
    imu = simulate_imu(_Still(), t, filt, seed=1)
    # the discrete PT1 y += alpha (x - y) passes alpha / (2 - alpha) of white noise's variance
    for d, fc, x in ((0.04, 30.0, imu.accel_b - [0, 0, 9.81]), (0.003, 100.0, imu.gyro_b)):
        rc = 1 / (2 * np.pi * fc)
        a = 0.002 / (rc + 0.002)
        assert np.std(x) == pytest.approx(d * np.sqrt(500) * np.sqrt(a / (2 - a)), rel=0.03)


def test_bias_random_walk_grows_like_sqrt_time():
    cfg = replace(ImuNoise.none(), accel_random_walk=1e-3, gyro_random_walk=4e-5)
    T = 100.0
    t = np.arange(0.0, T, 0.002)
    ends = np.array([simulate_imu(_Still(), t, cfg, seed=s).gyro_bias_b[-1] for s in range(60)])
    assert np.std(ends) == pytest.approx(4e-5 * np.sqrt(T), rel=0.2)
    ends = np.array([simulate_imu(_Still(), t, cfg, seed=s).accel_bias_b[-1] for s in range(60)])
    assert np.std(ends) == pytest.approx(1e-3 * np.sqrt(T), rel=0.2)


def test_pt1_delays_a_step_by_its_time_constant():
    class Step(_Still):
        def sample(self, t):
            s = super().sample(t)
            s.omega_b = np.where((t >= 1.0)[:, None], [1.0, 0.0, 0.0], 0.0)
            return s

    cfg = replace(ImuNoise.none(), gyro_cutoff_hz=100.0)
    t = np.arange(0.0, 1.1, 0.002)
    g = simulate_imu(Step(), t, cfg).gyro_b[:, 0]
    rc = 1 / (2 * np.pi * 100.0)
    after = t >= 1.0 - 1e-9
    # the mean delay of a step, the area between the step and the response, is the time constant
    assert np.sum(1.0 - g[after]) * 0.002 == pytest.approx(rc, rel=0.01)
    assert g[-1] == pytest.approx(1.0, abs=1e-6)


def test_same_seed_same_realisation_at_any_query_times():
    tr = make_trajectory("ellipse")
    t500 = 2.0 + np.arange(0, 1.0, 0.002)
    tcam = 2.0 + np.arange(0, 120) / 120.0
    a = simulate_imu(tr, t500, seed=5)
    b = simulate_imu(tr, tcam, seed=5)
    k = np.floor((tcam - 2.0) / 0.002 + 1e-6).astype(int)
    np.testing.assert_array_equal(b.accel_b, a.accel_b[k])
    np.testing.assert_array_equal(b.gyro_b, a.gyro_b[k])


def test_flight_csv_rows_share_one_sensor():
    plan = plan_flight(FlightSimConfig(duration_s=0.5, start_s=3.0, seed=2, progress=False))
    acc500 = np.stack([plan.extra500[f"accel_{a}"] for a in "xyz"], 1)
    acc = np.stack([plan.extra[f"accel_{a}"] for a in "xyz"], 1)
    k = np.floor(plan.t_s / 0.002 + 1e-6).astype(int)
    np.testing.assert_array_equal(acc, acc500[k])
    f_true = plan.trajectory.sample(plan.t500_s + 3.0 + plan.config.errors.time_offset_s).specific_force_b
    err = acc500 - f_true
    assert 0.05 < np.std(err) < 1.0  # noisy, but the filtered noise of docs/simulator.md


@pytest.mark.parametrize("kw", [dict(rate_hz=0.0), dict(accel_noise_density=-1.0), dict(gyro_cutoff_hz=np.nan)])
def test_bad_levels(kw):
    with pytest.raises(ConfigError):
        ImuNoise(**kw)
