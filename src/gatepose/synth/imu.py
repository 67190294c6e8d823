"""The flight controller's IMU: what its accelerometer and gyro report during a flight.

``simulate_imu(trajectory, t_s, ImuNoise(), seed)`` samples the **continuous** trajectory
(:meth:`gatepose.synth.trajectories.Trajectory.sample`: specific force ``R^T (a + g z)``
and body rates, both in the body frame FLU) on the sensor's own 500 Hz clock, then adds,
in this order, what a real sensor on a racing quadrotor adds:

1. a **bias** per axis: a turn-on offset (drawn once per flight) plus a random walk
   (integrated white noise of density ``*_random_walk``);
2. **white noise** of density ``*_noise_density`` (m/s^2/sqrt(Hz), rad/s/sqrt(Hz)); the
   densities are the mounted sensor's: datasheet noise plus the motors' vibration, which
   on a 5-inch racer is far larger than the chip's own noise;
3. the flight controller's **low-pass filter**: a first-order (PT1, Betaflight's default
   kind) filter per sensor at ``*_cutoff_hz``. It removes most of the vibration and
   delays the signal by about ``1 / (2 pi f_c)`` (gyro 1.6 ms, accel 5.3 ms).

The samples at other times (the camera rows) are the latest 500 Hz sample at or before
each time (the CSV's zero-order hold), so the 500 Hz and the camera CSV carry the same
realisation. Levels and their sources: ``docs/simulator.md``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from gatepose.errors import ConfigError

__all__ = ["ImuNoise", "ImuSamples", "simulate_imu"]


@dataclass(frozen=True)
class ImuNoise:
    """Noise levels of a racing flight controller's IMU (an ICM-42688-P class MEMS chip).

    Attributes:
        rate_hz: output rate (Hz); the dataset logs the IMU at 500 Hz.
        accel_noise_density: white noise (m/s^2/sqrt(Hz)) before the filter: the chip's
            0.7e-3 (70 ug/sqrt(Hz)) plus motor vibration; 0.04 gives 0.89 m/s^2 per raw
            500 Hz sample and 0.36 m/s^2 after the 30 Hz filter.
        gyro_noise_density: idem (rad/s/sqrt(Hz)); chip 5e-5, with vibration 3e-3
            (0.067 rad/s raw, 0.042 rad/s after the 100 Hz filter).
        accel_bias_sigma: turn-on bias (m/s^2) per axis; the chip's zero-g offset is
            +-20 mg, an FC calibrates part of it away: 0.1 m/s^2.
        gyro_bias_sigma: turn-on bias (rad/s) left after the FC's at-rest calibration
            (0.005 rad/s = 0.3 deg/s).
        accel_random_walk: bias random walk (m/s^3/sqrt(Hz)); 1e-3, Kalibr's usual MEMS value x ~3.
        gyro_random_walk: bias random walk (rad/s^2/sqrt(Hz)); 4e-5.
        accel_cutoff_hz: PT1 cutoff of the accelerometer (Hz); 0 = no filter.
        gyro_cutoff_hz: PT1 cutoff of the gyro (Hz); 0 = no filter.
    """

    rate_hz: float = 500.0
    accel_noise_density: float = 0.04
    gyro_noise_density: float = 3e-3
    accel_bias_sigma: float = 0.1
    gyro_bias_sigma: float = 0.005
    accel_random_walk: float = 1e-3
    gyro_random_walk: float = 4e-5
    accel_cutoff_hz: float = 30.0
    gyro_cutoff_hz: float = 100.0

    def __post_init__(self) -> None:
        for name, v in asdict(self).items():
            if not np.isfinite(v) or v < 0:
                raise ConfigError(f"imu.{name} must be finite and >= 0, got {v}")
        if self.rate_hz <= 0:
            raise ConfigError(f"imu.rate_hz must be positive, got {self.rate_hz}")

    @classmethod
    def none(cls) -> "ImuNoise":
        """An ideal IMU: the trajectory's specific force and rates, no bias, no filter."""
        return cls(accel_noise_density=0.0, gyro_noise_density=0.0, accel_bias_sigma=0.0, gyro_bias_sigma=0.0,
                   accel_random_walk=0.0, gyro_random_walk=0.0, accel_cutoff_hz=0.0, gyro_cutoff_hz=0.0)


@dataclass(frozen=True)
class ImuSamples:
    """IMU readings at ``N`` times.

    Attributes:
        t_s: (N,) s on the trajectory's clock.
        accel_b: (N, 3) specific force (m/s^2), body frame FLU; gyro_b (N, 3) rad/s.
        accel_bias_b, gyro_bias_b: (N, 3) the biases inside those readings (truth for tests).
    """

    t_s: np.ndarray
    accel_b: np.ndarray
    gyro_b: np.ndarray
    accel_bias_b: np.ndarray
    gyro_bias_b: np.ndarray


def _pt1(x: np.ndarray, cutoff_hz: float, dt: float) -> np.ndarray:
    """First-order low-pass (N, 3) along axis 0, started at the first sample (no transient)."""
    if cutoff_hz <= 0:
        return x
    from scipy.signal import lfilter, lfilter_zi

    rc = 1.0 / (2 * np.pi * cutoff_hz)
    alpha = dt / (rc + dt)  # Betaflight's PT1 gain
    b, a = [alpha], [1.0, alpha - 1.0]
    zi = lfilter_zi(b, a)[:, None] * x[:1]
    return lfilter(b, a, x, axis=0, zi=zi)[0]


def _bias(b0: np.ndarray, unit_steps: np.ndarray, walk: float, dt: float) -> np.ndarray:
    """(n, 3) turn-on bias ``b0`` (3,) plus a random walk of density ``walk`` (unit steps (n, 3))."""
    steps = unit_steps * walk * np.sqrt(dt)
    steps[0] = 0.0
    return b0 + np.cumsum(steps, axis=0)


def simulate_imu(trajectory, t_s: np.ndarray, noise: ImuNoise = ImuNoise(), seed=0) -> ImuSamples:
    """IMU readings at times ``t_s`` (N,) s of a trajectory (anything with ``sample(t)``
    returning ``specific_force_b`` (N, 3) and ``omega_b`` (N, 3)).

    The sensor runs on its own clock ``t_s.min() + k / rate_hz`` from ``t_s.min()`` to
    ``t_s.max()``; each requested time gets the latest sample at or before it. The same
    ``seed`` (an int or a sequence of ints, a ``numpy`` seed) and the same first time give
    the same realisation whatever the other requested times.
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    if len(t) == 0:
        z = np.zeros((0, 3))
        return ImuSamples(t, z, z, z, z)
    dt = 1.0 / float(noise.rate_hz)
    t0 = float(t.min())
    n = int(np.floor((float(t.max()) - t0) / dt + 1e-6)) + 1
    grid = t0 + np.arange(n) * dt
    s = trajectory.sample(grid)
    rng = np.random.default_rng(seed)
    b0 = rng.normal(0.0, 1.0, (2, 3)) * [[noise.accel_bias_sigma], [noise.gyro_bias_sigma]]
    # one block, sample-major: a longer flight from the same first time extends the realisation
    u = rng.normal(0.0, 1.0, (n, 4, 3))
    ba = _bias(b0[0], u[:, 0], noise.accel_random_walk, dt)
    bg = _bias(b0[1], u[:, 1], noise.gyro_random_walk, dt)
    # white noise of density d sampled at 1/dt has per-sample sigma d / sqrt(dt)
    wa = u[:, 2] * noise.accel_noise_density / np.sqrt(dt)
    wg = u[:, 3] * noise.gyro_noise_density / np.sqrt(dt)
    acc = _pt1(s.specific_force_b + ba + wa, noise.accel_cutoff_hz, dt)
    gyr = _pt1(s.omega_b + bg + wg, noise.gyro_cutoff_hz, dt)
    k = np.clip(np.floor((t - t0) / dt + 1e-6).astype(int), 0, n - 1)
    return ImuSamples(t, acc[k], gyr[k], ba[k], bg[k])
