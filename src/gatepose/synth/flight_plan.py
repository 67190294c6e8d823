"""Flight planning: the config of a simulated flight and everything about it but its pixels.

``plan_flight(FlightSimConfig(...))`` gives the :class:`FlightPlan` of a flight: its
trajectory, the true and the measured world (:mod:`gatepose.synth.flight` explains the two),
frame times and the CSV columns. :mod:`gatepose.synth.flight_render` renders it,
:func:`gatepose.synth.flight.simulate_flight` writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from gatepose import geometry as geo
from gatepose.errors import ConfigError
from gatepose.synth.errors import FlightErrors
from gatepose.synth.mocap import measure
from gatepose.synth.track import TrackLayout, default_track, gate_deformations, marker_points
from gatepose.synth.trajectories import TRAJECTORIES, Trajectory, TrajectoryConfig

__all__ = ["LIGHTING", "BLUR", "EXPOSURE_S", "FRAME_RATE_HZ", "T0_US", "FlightSimConfig", "FlightPlan",
           "plan_flight"]

LIGHTING = ("high", "medium", "low")
BLUR = ("high", "normal")
#: Exposure time per blur condition (s). A 120 Hz camera exposes at most 8.3 ms; "high"
#: is a fixed long exposure, "normal" the short one auto exposure picks in a lit hall.
EXPOSURE_S = {"high": 0.006, "normal": 0.002}
FRAME_RATE_HZ = 120.0
T0_US = 1_700_000_000_000_000  # first camera timestamp (µs, an arbitrary epoch)

# Per lighting: ceiling-light intensity, ambient, exposure target, sensor read noise.
_LIGHTING = {
    "high": dict(intensity=220.0, ambient=0.10, target=0.42, read_noise=0.004, lights_on=4),
    "medium": dict(intensity=110.0, ambient=0.04, target=0.28, read_noise=0.008, lights_on=3),
    "low": dict(intensity=35.0, ambient=0.012, target=0.14, read_noise=0.016, lights_on=2),
}


@dataclass(frozen=True)
class FlightSimConfig:
    """One simulated flight.

    Attributes:
        trajectory: ``ellipse`` or ``lemniscate``.
        lighting: ``high``, ``medium`` or ``low``; blur: ``high`` or ``normal``.
        seed: flight seed (MoCap noise, dropouts, sensor noise).
        duration_s: flight length (s); None = the trajectory's own (two laps plus
            ``hover_s`` hovers). Longer: the hovers before/after grow; shorter: it is cut.
        hover_s: hover before and after the two laps when ``duration_s`` is None.
        speed_scale: multiplies every speed of the trajectory.
        start_s: skip the trajectory's first ``start_s`` seconds (short test flights
            that start in motion, with gates in view).
        vary_path: draw the path's tracking wobble from ``seed`` (flights of one kind
            then differ in geometry too); False: the same path for every seed.
        name: flight folder name (default ``flight-sim-<trajectory>``).
        workers, scheduler: parallel rendering (process pool / Dask address).
        errors: the error sources.
        jpeg_quality: JPEG quality.
        supersample: renderer supersampling (1 or 2).
        physical_blur: False renders one sharp frame at the frame time (no motion blur).
        px_per_subframe: image motion (px) between motion-blur sub-frames.
        max_subframes: cap on sub-frames per frame.
        chunk: frames per parallel task.
        write_500hz: also write the 500 Hz CSV.
        render: False writes the CSVs and the labels only (visibility from the 3D
            occlusion test instead of the render; no JPEGs): a cheap label-baseline study.
        progress: kept for callers; :func:`gatepose.parallel.run_tasks` always draws its
            tqdm bar (one step per chunk of ``chunk`` frames, with rate and time left).
    """

    trajectory: str = "ellipse"
    lighting: str = "high"
    blur: str = "normal"
    seed: int = 0
    duration_s: float | None = None
    hover_s: float = 1.0
    speed_scale: float = 1.0
    start_s: float = 0.0
    vary_path: bool = False
    name: str | None = None
    workers: int = 1
    scheduler: str | None = None
    errors: FlightErrors = field(default_factory=FlightErrors)
    jpeg_quality: int = 90
    supersample: int = 1
    physical_blur: bool = True
    px_per_subframe: float = 4.0
    max_subframes: int = 4
    chunk: int = 16
    write_500hz: bool = True
    render: bool = True
    progress: bool = True

    def __post_init__(self) -> None:
        if self.trajectory not in TRAJECTORIES:
            raise ConfigError(f"--trajectory: unknown '{self.trajectory}', choose from {', '.join(TRAJECTORIES)}")
        if self.lighting not in LIGHTING:
            raise ConfigError(f"--lighting: unknown '{self.lighting}', choose from {', '.join(LIGHTING)}")
        if self.blur not in BLUR:
            raise ConfigError(f"--blur: unknown '{self.blur}', choose from {', '.join(BLUR)}")
        if self.duration_s is not None and not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError(f"--duration must be positive, got {self.duration_s}")
        if not (np.isfinite(self.start_s) and self.start_s >= 0):
            raise ConfigError(f"start_s must be >= 0, got {self.start_s}")
        if not (np.isfinite(self.speed_scale) and self.speed_scale > 0):
            raise ConfigError(f"--speed-scale must be positive, got {self.speed_scale}")
        if int(self.workers) < 1:
            raise ConfigError(f"--workers must be >= 1, got {self.workers}")
        if self.supersample not in (1, 2, 4):
            raise ConfigError(f"supersample must be 1, 2 or 4, got {self.supersample}")
        if int(self.max_subframes) < 1 or int(self.chunk) < 1 or not self.px_per_subframe > 0:
            raise ConfigError("max_subframes and chunk must be >= 1, px_per_subframe > 0")

    @property
    def flight_name(self) -> str:
        return self.name or f"flight-sim-{self.trajectory}"




@dataclass(frozen=True, eq=False)
class FlightPlan:
    """Everything about a flight but its pixels (cheap; what the tests inspect).

    Attributes:
        config: the flight's config; trajectory: the flown :class:`Trajectory`.
        track: the layout (true rigid gate poses ``track.T_w_g``).
        D: (G, 4, 4) true gate deformations (``T_w_g @ D`` are the true gates).
        camera_nominal / camera_true: the calibration and the real lens.
        T_b_c_nominal / T_b_c_true: (4, 4) the file's mount and the real one.
        t_s: (N,) frame times (s) since the first frame; timestamps_us (N,); the
            trajectory is sampled at ``t_s + config.start_s`` (:attr:`t_traj_s`).
        T_w_b_true: (N, 4, 4); T_w_c_true (N, 4, 4).
        T_w_b_meas, valid, T_w_g_meas (N, G, 4, 4), markers_meas (N, G, 4, 3): the CSV.
        t500_s and the *_500 arrays: the 500 Hz CSV.
        extra: the CSV's other columns (IMU, velocities, thrust) per frame; extra500 idem.
    """

    config: FlightSimConfig
    trajectory: Trajectory
    track: TrackLayout
    D: np.ndarray
    camera_nominal: object
    camera_true: object
    T_b_c_nominal: np.ndarray
    T_b_c_true: np.ndarray
    t_s: np.ndarray
    timestamps_us: np.ndarray
    T_w_b_true: np.ndarray
    T_w_c_true: np.ndarray
    T_w_b_meas: np.ndarray
    valid: np.ndarray
    T_w_g_meas: np.ndarray
    markers_meas: np.ndarray
    t500_s: np.ndarray
    T_w_b_500: np.ndarray
    T_w_g_500: np.ndarray
    markers_500: np.ndarray
    extra: dict
    extra500: dict

    @property
    def T_w_g_true(self) -> np.ndarray:
        """(G, 4, 4) true gates including their deformation (affine, not rigid, when non-square)."""
        return self.track.T_w_g @ self.D

    @property
    def t_traj_s(self) -> np.ndarray:
        """(N,) frame times on the trajectory's clock (s)."""
        return self.t_s + float(self.config.start_s)

    @property
    def img_filenames(self) -> list[str]:
        """The released JPEG names ``{IMG_NUM:05d}_{TIMESTAMP}.jpg`` (µs), one per frame."""
        from gatepose.dataset.tii_layout import frame_filename

        return [frame_filename(k, ts) for k, ts in enumerate(self.timestamps_us)]


def _calibration_errors(errors: FlightErrors, kind: str, camera, n_gates: int, gate_side: float):
    """(camera_true, R_err (3, 3), D (G, 4, 4)) from the calibration seed (same for every flight)."""
    base = int(errors.calibration_seed)
    rng_cam = np.random.default_rng([base, 1])
    rng_mount = np.random.default_rng([base, 2, TRAJECTORIES.index(kind)])
    rng_gate = np.random.default_rng([base, 3])
    K = np.array(camera.K, dtype=float)
    signs = rng_cam.choice([-1.0, 1.0], 2)
    K[0, 0] *= 1 + signs[0] * errors.focal_error
    K[1, 1] *= 1 + signs[1] * errors.focal_error
    ang = rng_cam.uniform(0, 2 * np.pi)
    K[0, 2] += errors.principal_point_px * np.cos(ang)
    K[1, 2] += errors.principal_point_px * np.sin(ang)
    cam_true = camera.with_intrinsics(K=K)
    axis = rng_mount.normal(size=3)
    axis /= np.linalg.norm(axis)
    R_err = geo.axis_angle_to_matrix(axis * np.radians(errors.extrinsic_rot_deg(kind)))
    D = gate_deformations(rng_gate, n_gates, errors.gate_nonsquare_m, gate_side)
    return cam_true, R_err, D


def _trajectory_for(config: FlightSimConfig) -> Trajectory:
    base = TrajectoryConfig(kind=config.trajectory, speed_scale=config.speed_scale, hover_s=0.0,
                            wobble_seed=int(config.seed) if config.vary_path else None)
    tr = Trajectory(base)
    if config.duration_s is None:
        return Trajectory(replace(base, hover_s=float(config.hover_s)))
    D = float(config.duration_s)
    hover = max((D - tr.motion_s) / 2, min(1.0, D / 4))
    return Trajectory(replace(base, hover_s=hover))


def plan_flight(config: FlightSimConfig) -> FlightPlan:
    """Trajectory, true and measured poses, and CSV columns of a flight (no rendering)."""
    from gatepose.camera import Camera
    from gatepose.dataset.tii import load_T_b_c

    traj = _trajectory_for(config)
    duration = float(config.duration_s) if config.duration_s is not None else traj.duration_s
    track = default_track()
    G = track.n_gates
    cam = Camera.preset("tii-ellipse-lemniscate")
    T_b_c = load_T_b_c(key=config.trajectory)
    err = config.errors
    cam_true, R_err, D = _calibration_errors(err, config.trajectory, cam, G, track.gate_model.inner_side)
    T_b_c_true = T_b_c @ err.mount_error(config.trajectory, R_err)
    n = max(1, int(np.floor(duration * FRAME_RATE_HZ + 1e-9)))
    ts_us = T0_US + np.round(np.arange(n) * 1e6 / FRAME_RATE_HZ).astype(np.int64)
    t = (ts_us - T0_US) / 1e6
    start = float(config.start_s)
    T_w_b_true = traj.sample(t + start).T_w_b
    # MoCap: camera rows and 500 Hz rows see the same 275 Hz samples
    t500 = np.arange(0.0, t[-1] + 1e-9, 0.002)
    rng = np.random.default_rng([int(config.seed if err.mocap_seed is None else err.mocap_seed), 7])
    markers_true = np.einsum("gij,kj->gki", (track.T_w_g @ D)[:, :3, :3], marker_points(track.gate_model)) \
        + track.T_w_g[:, None, :3, 3]
    meas = measure(np.concatenate([t, t500]), lambda tt: traj.sample(tt + start).T_w_b, track.T_w_g,
                   markers_true, rng, err.mocap, err.time_offset_s)
    n5 = len(t500)
    sl_c, sl_5 = slice(0, n), slice(n, n + n5)
    off = start + err.time_offset_s
    extra = _extra_columns(traj, t + off, meas.T_w_b[sl_c], meas.residual_m[sl_c], rng)
    extra500 = _extra_columns(traj, t500 + off, meas.T_w_b[sl_5], meas.residual_m[sl_5], rng)
    return FlightPlan(config, traj, track, D, cam, cam_true, T_b_c, T_b_c_true, t, ts_us, T_w_b_true,
                      T_w_b_true @ T_b_c_true, meas.T_w_b[sl_c], meas.valid[sl_c], meas.T_w_g_rigid[sl_c],
                      meas.gate_markers[sl_c], t500, meas.T_w_b[sl_5], meas.T_w_g_rigid[sl_5],
                      meas.gate_markers[sl_5], extra, extra500)


def _extra_columns(traj: Trajectory, t: np.ndarray, T_meas: np.ndarray, residual: np.ndarray,
                   rng: np.random.Generator) -> dict:
    """IMU (:mod:`gatepose.synth.imu`), MoCap velocities, thrust, residual per row."""
    from gatepose.synth.imu import ImuNoise, simulate_imu

    s = traj.sample(t)
    n = len(t)
    # the IMU's seed is the flight's (not what rng has drawn so far): the camera rows and
    # the 500 Hz rows then read one sensor realisation
    seed = np.random.SeedSequence(rng.bit_generator.seed_seq.entropy, spawn_key=(19,))
    imu = simulate_imu(traj, t, ImuNoise(), seed=seed)
    f_b, gyro = imu.accel_b, imu.gyro_b
    bad = ~np.isfinite(T_meas[:, 0, 3])
    vel = s.velocity + rng.normal(0, 0.01, (n, 3))
    ang = s.omega_b + rng.normal(0, 0.02, (n, 3))
    vel[bad] = np.nan
    ang[bad] = np.nan
    thrust = np.clip(0.45 * np.linalg.norm(s.acceleration + [0, 0, 9.81], axis=1) / 9.81, 0.0, 1.0)
    out = {}
    for k, a in enumerate("xyz"):
        out[f"accel_{a}"] = f_b[:, k]
        out[f"gyro_{a}"] = gyro[:, k]
        out[f"drone_velocity_linear_{a}"] = vel[:, k]
        out[f"drone_velocity_angular_{a}"] = ang[:, k]
    for i in range(4):
        out[f"thrust[{i}]"] = thrust
    out["channels_thrust"] = 1000 + 1000 * thrust
    out["drone_residual"] = residual
    return out
