"""A motion-capture model: what a Qualisys system at 275 Hz measures of the drone and gates.

Noise model (defaults and why):

- drone position: white noise 0.5 mm per axis (Qualisys with 32 cameras reports sub-mm
  residuals on 10 cm marker constellations);
- drone rotation: white noise 0.2 deg per axis (0.5 mm over a ~15 cm marker baseline);
- gates (static rigid bodies, larger constellation): 0.3 mm and 0.05 deg per frame;
  each gate's rigid-body definition is off by a constant 2 mm / 0.2 deg (how well a
  person centres a rigid body on the opening);
- gate markers: 0.3 mm per axis per frame;
- dropouts: events at 0.4 per second, each lasting 1-40 samples (4-150 ms), half of
  them NaN rows and half "frozen" rows (the last good value repeated), as the released
  CSVs show both.

Everything is measured at 275 Hz and interpolated (linear translation, SLERP rotation)
to the requested output times; an output time whose bracketing samples include a NaN
becomes NaN, a frozen stretch stays frozen. ``time_offset_s`` shifts the clock: the
row at camera time ``t`` holds the MoCap state at ``t + time_offset_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gatepose.errors import ConfigError
from gatepose.geometry import axis_angle_to_matrix, interpolate_poses, se3

__all__ = ["MocapConfig", "MocapMeasurement", "measure"]


@dataclass(frozen=True)
class MocapConfig:
    """MoCap noise and dropout parameters (see the module docstring for the defaults).

    Attributes:
        rate_hz: MoCap sample rate (Qualisys in the dataset: 275 Hz).
        drone_pos_sigma_m, drone_rot_sigma_deg: white noise per axis.
        gate_pos_sigma_m, gate_rot_sigma_deg: per-frame gate noise.
        gate_bias_pos_m, gate_bias_rot_deg: constant per-gate rigid-body definition error (RMS per axis).
        marker_sigma_m: per-frame gate-marker noise per axis.
        dropout_rate_hz: dropout events per second; dropout_max_samples: longest event.
        frozen_fraction: fraction of dropouts that freeze instead of NaN.
    """

    rate_hz: float = 275.0
    drone_pos_sigma_m: float = 0.0005
    drone_rot_sigma_deg: float = 0.2
    gate_pos_sigma_m: float = 0.0003
    gate_rot_sigma_deg: float = 0.05
    gate_bias_pos_m: float = 0.002
    gate_bias_rot_deg: float = 0.2
    marker_sigma_m: float = 0.0003
    dropout_rate_hz: float = 0.4
    dropout_max_samples: int = 40
    frozen_fraction: float = 0.5

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ConfigError(f"mocap.rate_hz must be positive, got {self.rate_hz}")
        for name in ("drone_pos_sigma_m", "drone_rot_sigma_deg", "gate_pos_sigma_m",
                     "gate_rot_sigma_deg", "gate_bias_pos_m", "gate_bias_rot_deg",
                     "marker_sigma_m", "dropout_rate_hz"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"mocap.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.frozen_fraction <= 1:
            raise ConfigError(f"mocap.frozen_fraction must be in [0, 1], got {self.frozen_fraction}")

    @classmethod
    def perfect(cls) -> "MocapConfig":
        """No noise, no bias, no dropouts (the error-free reference)."""
        return cls(drone_pos_sigma_m=0, drone_rot_sigma_deg=0, gate_pos_sigma_m=0,
                   gate_rot_sigma_deg=0, gate_bias_pos_m=0, gate_bias_rot_deg=0,
                   marker_sigma_m=0, dropout_rate_hz=0)


@dataclass(frozen=True)
class MocapMeasurement:
    """MoCap output interpolated at ``N`` output times, ``G`` gates.

    Attributes:
        t: (N,) output times (s, the camera's clock).
        T_w_b: (N, 4, 4) measured body poses (NaN in dropouts).
        valid: (N,) False in NaN or frozen rows.
        T_w_g_rigid: (N, G, 4, 4) measured gate rigid bodies.
        gate_markers: (N, G, 4, 3) measured markers.
        residual_m: (N,) MoCap residual (m), NaN in NaN rows.
    """

    t: np.ndarray
    T_w_b: np.ndarray
    valid: np.ndarray
    T_w_g_rigid: np.ndarray
    gate_markers: np.ndarray
    residual_m: np.ndarray


def _rot_noise(rng: np.random.Generator, n: int, sigma_deg: float) -> np.ndarray:
    if sigma_deg <= 0:
        return np.tile(np.eye(3), (n, 1, 1))
    return axis_angle_to_matrix(rng.normal(0.0, np.radians(sigma_deg), (n, 3)))


def _dropout_masks(rng: np.random.Generator, n: int, cfg: MocapConfig) -> tuple[np.ndarray, np.ndarray]:
    """(nan (n,), frozen (n,)) masks over the MoCap samples; the first sample is always good."""
    nan = np.zeros(n, bool)
    frozen = np.zeros(n, bool)
    if cfg.dropout_rate_hz <= 0 or n < 3:
        return nan, frozen
    n_events = rng.poisson(cfg.dropout_rate_hz * n / cfg.rate_hz)
    starts = rng.integers(1, n - 1, n_events)
    lengths = rng.integers(1, max(2, cfg.dropout_max_samples + 1), n_events)
    kinds = rng.random(n_events) < cfg.frozen_fraction
    for s, ln, fz in zip(starts, lengths, kinds):
        (frozen if fz else nan)[s:min(n, s + ln)] = True
    frozen &= ~nan
    return nan, frozen


def measure(
    t_out: np.ndarray,
    body_pose_at,
    T_w_g_true: np.ndarray,
    markers_w_true: np.ndarray,
    rng: np.random.Generator,
    config: MocapConfig = MocapConfig(),
    time_offset_s: float = 0.0,
) -> MocapMeasurement:
    """Simulate the MoCap and interpolate it at output times.

    Args:
        t_out: (N,) output times (s) on the camera's clock (any order, e.g. camera and
            500 Hz times concatenated: both then see the same MoCap samples).
        body_pose_at: callable ``times (M,) -> T_w_b (M, 4, 4)``, the true body pose.
        T_w_g_true: (G, 4, 4) true (static) rigid gate poses.
        markers_w_true: (G, 4, 3) true marker positions in the world.
        rng: random generator (all draws come from it: deterministic for a seed).
        config: noise model.
        time_offset_s: the row at time ``t`` holds the MoCap state at ``t + time_offset_s``.

    Returns:
        :class:`MocapMeasurement` at ``t_out``.
    """
    t_out = np.asarray(t_out, dtype=float)
    G = int(T_w_g_true.shape[0])
    dt = 1.0 / config.rate_hz
    tq = t_out + time_offset_s
    # MoCap clock: a random phase, samples covering the queried range
    t0 = tq.min() - dt * (1 + rng.random())
    n = int(np.ceil((tq.max() - t0) / dt)) + 2
    ts = t0 + dt * np.arange(n)
    T_true = body_pose_at(ts)
    # drone
    R = T_true[:, :3, :3] @ _rot_noise(rng, n, config.drone_rot_sigma_deg)
    p = T_true[:, :3, 3] + rng.normal(0.0, config.drone_pos_sigma_m, (n, 3))
    T_meas = se3(R, p)
    # gates: constant definition bias, then per-sample noise
    bias_R = _rot_noise(rng, G, config.gate_bias_rot_deg)
    bias_t = rng.normal(0.0, config.gate_bias_pos_m, (G, 3))
    Tg = np.array(T_w_g_true, dtype=float)
    Tg_b = se3(Tg[:, :3, :3] @ bias_R, Tg[:, :3, 3] + bias_t)
    Rg = Tg_b[None, :, :3, :3] @ _rot_noise(rng, n * G, config.gate_rot_sigma_deg).reshape(n, G, 3, 3)
    pg = Tg_b[None, :, :3, 3] + rng.normal(0.0, config.gate_pos_sigma_m, (n, G, 3))
    Tg_meas = se3(Rg, pg)
    mk = np.asarray(markers_w_true, dtype=float)[None] + rng.normal(0.0, config.marker_sigma_m, (n, G, 4, 3))
    resid = np.abs(rng.normal(0.0, max(config.drone_pos_sigma_m, 1e-4), n)) + 0.0005
    # dropouts (the drone's rigid body; gate rows drop with it, as one MoCap frame)
    nan, frozen = _dropout_masks(rng, n, config)
    last = np.maximum.accumulate(np.where(frozen | nan, 0, np.arange(n)))
    for arr in (T_meas, Tg_meas, mk):
        arr[frozen] = arr[last[frozen]]
    resid[frozen] = resid[last[frozen]]
    # interpolation at the output times: index of the bracketing samples
    i1 = np.clip(np.searchsorted(ts, tq, side="right"), 1, n - 1)
    i0 = i1 - 1
    bad = nan[i0] | nan[i1]
    both_frozen = frozen[i0] & frozen[i1]
    # poses are interpolated with NaN rows replaced by a valid neighbour, then masked
    fill = np.where(nan, last, np.arange(n))
    T_b, _ = interpolate_poses(tq, ts, T_meas[fill])
    T_g, _ = interpolate_poses(tq, ts, Tg_meas[fill])
    s = np.clip((tq - ts[i0]) / dt, 0.0, 1.0)
    mk_f = mk[fill]
    mk_i = (1 - s)[:, None, None, None] * mk_f[i0] + s[:, None, None, None] * mk_f[i1]
    res_i = (1 - s) * resid[fill][i0] + s * resid[fill][i1]
    T_b[bad] = np.nan
    T_g[bad] = np.nan
    mk_i[bad] = np.nan
    res_i[bad] = np.nan
    valid = ~bad & ~both_frozen
    # a row whose first bracketing sample is frozen repeats the frozen value exactly
    hold = frozen[i1] & ~bad
    T_b[hold] = T_meas[i1[hold]]
    T_g[hold] = Tg_meas[i1[hold]]
    mk_i[hold] = mk[i1[hold]]
    valid &= ~hold
    return MocapMeasurement(t_out, T_b, valid, T_g, mk_i, res_i)
