"""Flight simulator: a whole autonomous flight rendered and written in the TII format.

``simulate_flight(out_root, FlightSimConfig(...))`` flies one of the dataset's
trajectories (:mod:`gatepose.synth.trajectories`) through the 4-gate track
(:mod:`gatepose.synth.track`), renders 120 Hz frames with the real camera
(``tii-ellipse-lemniscate`` preset, ``T_b_c`` of ``drone_to_camera.json``) and writes a
flight folder that :func:`gatepose.dataset.tii.read_flight` reads back.

Two worlds, on purpose (thesis 4.6: why even ground-truth labels give a map error):

- the **true** world renders the images and their labels: true drone poses, the true
  camera (intrinsics off the calibration by ``focal_error`` / ``principal_point_px``),
  the true mount (``T_b_c`` rotated by ``extrinsic_rot_deg``), true gates (not perfect
  squares by ``gate_nonsquare_m``). Labels are the corners as rendered, visibility from
  the render (like the dataset's checked labels);
- the **measured** world is what the CSV holds: MoCap at 275 Hz with noise and dropouts
  (:mod:`gatepose.synth.mocap`), read on a clock ``time_offset_s`` off the camera's.

With :meth:`FlightErrors.none` the two coincide and ``project_labels`` of the CSV
(nominal camera, nominal ``T_b_c``, square gates) reproduces the labels (tested).

Lighting ``high|medium|low`` sets the lights and exposure target; blur ``high|normal``
the exposure time, rendered as physical motion blur: sub-frames along the true camera
motion during the exposure, averaged in linear light (:meth:`Renderer.render_motion`),
as many as the image motion needs (``px_per_subframe``, capped by ``max_subframes``),
the gap between two sub-frames filled by a short line kernel along the motion.

Frames are rendered in chunks by :func:`gatepose.parallel.run_tasks` (process pool or
Dask), each frame deterministic for (seed, frame index), resumable (a frame whose JPEG
and label exist is skipped), written atomically.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from gatepose.atomic import atomic_write_bytes
from gatepose import geometry as geo
from gatepose.errors import ConfigError
from gatepose.synth.errors import FlightErrors, write_sim_truth
from gatepose.synth.mocap import measure
from gatepose.synth.track import TrackLayout, default_track, gate_deformations, marker_points
from gatepose.synth.trajectories import TRAJECTORIES, Trajectory, TrajectoryConfig

__all__ = ["LIGHTING", "BLUR", "EXPOSURE_S", "FlightErrors", "FlightSimConfig", "FlightSimResult",
           "FlightPlan", "plan_flight", "simulate_flight", "full_duration_s", "render_visibility", "line_kernel"]

log = logging.getLogger(__name__)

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


@dataclass
class FlightSimResult:
    """What :func:`simulate_flight` wrote."""

    name: str
    flight_dir: Path
    frames: int
    rendered: int
    skipped: int
    duration_s: float
    top_speed_m_s: float
    labels: int
    dropout_rows: int
    mean_subframes: float
    seconds: float
    fps: float
    config: dict

    def to_dict(self) -> dict:
        d = asdict(self)
        d["flight_dir"] = str(self.flight_dir)
        return d

    def summary(self) -> str:
        return (f"{self.name}: {self.frames} frames ({self.rendered} rendered, {self.skipped} already there), "
                f"{self.duration_s:.1f} s, top speed {self.top_speed_m_s:.1f} m/s, {self.labels} gate labels, "
                f"{self.dropout_rows} MoCap dropout rows, {self.mean_subframes:.1f} sub-frames/frame, "
                f"{self.fps:.1f} frames/s -> {self.flight_dir} [{self.seconds:.1f} s]")


def full_duration_s(trajectory: str) -> float:
    """Per-flight length (s) of the real dataset: thesis Table 3.1 time / 6 flights."""
    return {"ellipse": 149.32 / 6, "lemniscate": 155.32 / 6}[trajectory]


# ------------------------------------------------------------------------- planning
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


# ----------------------------------------------------------------------- the scene
def _scene_template(plan: FlightPlan):
    """A Scene (camera pose to be set) of the arena, the true gates and the lights."""
    from gatepose.synth.materials import Material
    from gatepose.synth.render import MAX_LIGHTS, Arena, Box, Light, Scene, SceneGate, Sensor

    cfg = plan.config
    track = plan.track
    arena = track.arena
    L = _LIGHTING[cfg.lighting]
    gates = tuple(SceneGate(T, track.gate_model, Material((0.85, 0.28, 0.04)), Material((0.08, 0.08, 0.09)))
                  for T in plan.T_w_g_true)
    clutter = tuple(
        Box(geo.se3(np.eye(3), (b[0] + b[1]) / 2), tuple(b[1] - b[0]),
            Material(tuple(c)))
        for i, (b, c) in enumerate(zip(arena.clutter_boxes, arena.clutter_colours)))
    hall = Arena(tuple(arena.size), floor=Material((0.35, 0.36, 0.38), "skimage:gravel", 1.5),
                 walls=Material((0.75, 0.75, 0.72), "skimage:brick", 2.5),
                 ceiling=Material((0.45, 0.45, 0.45)), clutter=clutter)
    n_l = min(MAX_LIGHTS, len(arena.light_positions))
    on = min(L["lights_on"], n_l)
    # spread the lights over the hall first (corners), then the middle ones
    order = [0, 5, 1, 4, 2, 3][:n_l] if len(arena.light_positions) == 6 else list(range(n_l))
    lights = tuple(Light(p, L["intensity"], (1.0, 0.97, 0.9), on=i < on)
                   for i, p in enumerate(arena.light_positions[order]))
    sensor = Sensor(gain=None, auto_target=L["target"], gain_range=(0.05, 20.0),
                    read_noise=L["read_noise"], shot_noise=0.002)
    return Scene(plan.T_w_c_true[0], gates, lights, hall, ambient_rgb=(L["ambient"],) * 3, sensor=sensor)


def _subframe_times(plan: FlightPlan) -> tuple[list[np.ndarray], np.ndarray]:
    """Per frame, the sub-frame times (s) over the exposure (symmetric about the frame time)
    and the residual blur ``(N, 3)``: (length px, direction x, direction y).

    The image motion during the exposure is the largest displacement of a gate corner
    (true camera), or the rotation's motion at the image centre, whichever is larger.
    Sub-frames are spaced ``px_per_subframe`` apart, at most ``max_subframes``; the gap
    left between two sub-frames (motion / n) is filled by a line kernel along the mean
    corner motion, so a capped number of sub-frames still gives a continuous streak.
    """
    cfg = plan.config
    exp = EXPOSURE_S[cfg.blur]
    t = plan.t_traj_s
    Tm = plan.trajectory.sample(t - exp / 2).T_w_b @ plan.T_b_c_true
    Tp = plan.trajectory.sample(t + exp / 2).T_w_b @ plan.T_b_c_true
    corners = (np.einsum("gij,kj->gki", plan.T_w_g_true[:, :3, :3], plan.track.gate_model.inner_corners())
               + plan.T_w_g_true[:, None, :3, 3]).reshape(-1, 3)
    cam = plan.camera_true
    n = len(t)
    Ti0, Ti1 = geo.invert(Tm), geo.invert(Tp)
    pc0 = np.einsum("nij,kj->nki", Ti0[:, :3, :3], corners) + Ti0[:, None, :3, 3]
    pc1 = np.einsum("nij,kj->nki", Ti1[:, :3, :3], corners) + Ti1[:, None, :3, 3]
    p0, ok0 = cam.project(pc0.reshape(-1, 3))
    p1, ok1 = cam.project(pc1.reshape(-1, 3))
    ok = (ok0 & ok1).reshape(n, -1)
    dp = np.where(ok[..., None], (p1 - p0).reshape(n, -1, 2), 0.0)
    motion = np.linalg.norm(dp, axis=2).max(axis=1)
    # the background's rotational motion at the image centre (focal length x angle)
    R_rel = np.einsum("nji,njk->nik", Tm[:, :3, :3], Tp[:, :3, :3])
    rot_px = geo.rotation_angle(R_rel) * float(cam.K[1, 1])
    # direction: mean corner motion, else the rotation's image-centre motion
    c = np.array([cam.K[0, 2], cam.K[1, 2]])
    ray = np.einsum("nij,j->ni", R_rel, np.array([0.0, 0.0, 1.0]))  # optical axis of t- seen at t+
    ctr, _ = cam.project(ray, require_in_image=False)
    d_rot = np.nan_to_num(c - ctr)
    d = np.where(ok.any(axis=1)[:, None], dp.sum(axis=1), d_rot)
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(norm > 1e-9, d / np.maximum(norm, 1e-9), np.array([1.0, 0.0]))
    motion = np.maximum(motion, rot_px)
    n_sub = np.clip(np.ceil(motion / cfg.px_per_subframe), 1, cfg.max_subframes).astype(int)
    residual = np.c_[motion / n_sub, d]
    out = []
    for k in range(n):
        m = n_sub[k]
        out.append(t[k] + ((np.arange(m) + 0.5) / m - 0.5) * exp if m > 1 else np.array([t[k]]))
    return out, residual


def line_kernel(length_px: float, direction_xy) -> np.ndarray | None:
    """A normalised (k, k) line kernel of ``length_px`` along ``direction_xy`` (2,), or None
    when shorter than 1 px (nothing to blur). Anti-aliased: sampled at 1/4 px steps."""
    if not length_px >= 1.0:
        return None
    k = int(np.ceil(length_px)) | 1
    ker = np.zeros((k, k), np.float32)
    dx, dy = np.asarray(direction_xy, float) / max(np.linalg.norm(direction_xy), 1e-12)
    h = (k - 1) / 2
    for s in np.linspace(-length_px / 2, length_px / 2, int(4 * length_px) + 1):
        x, y = h + s * dx, h + s * dy
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - x0, y - y0
        for (xi, yi, w) in ((x0, y0, (1 - fx) * (1 - fy)), (x0 + 1, y0, fx * (1 - fy)),
                            (x0, y0 + 1, (1 - fx) * fy), (x0 + 1, y0 + 1, fx * fy)):
            if 0 <= xi < k and 0 <= yi < k:
                ker[yi, xi] += w
    return ker / ker.sum()


def _true_labels(plan: FlightPlan):
    """Projection of the true world: (ProjectedFlight, corner depths (N, G, 4) in image order)."""
    from gatepose.containers import Flight
    from gatepose.labelling.projection import ProjectionConfig, project_flight

    n = len(plan.t_s)
    G = plan.track.n_gates
    Tg = plan.T_w_g_true
    fl = Flight(plan.config.flight_name, plan.timestamps_us, plan.T_w_b_true, np.ones(n, bool),
                plan.track.gate_ids, np.broadcast_to(Tg, (n, G, 4, 4)), np.full((n, G, 4, 3), np.nan))
    proj = project_flight(fl, plan.camera_true, plan.T_b_c_true, ProjectionConfig(gate_model=plan.track.gate_model),
                          T_w_g=Tg)
    corners_w = np.einsum("gij,kj->gki", Tg[:, :3, :3], plan.track.gate_model.inner_corners()) + Tg[:, None, :3, 3]
    T_c_w = geo.invert(plan.T_w_c_true)
    z = np.einsum("nj,gkj->ngk", T_c_w[:, 2, :3], corners_w) + T_c_w[:, None, None, 2, 3]
    z = np.take_along_axis(z, proj.corner_perm, axis=2)
    return proj, z


# ----------------------------------------------------------------------- rendering
_RENDERERS: dict = {}  # per process and thread: built on first use (GL context creation is slow)


def _renderer(camera, supersample: int):
    import threading

    from gatepose.synth.render import Renderer

    # a GL context belongs to the thread that made it (Dask runs tasks in worker threads)
    key = (threading.get_ident(), tuple(np.asarray(camera.K).ravel()), tuple(camera.dist), camera.width,
           camera.height, supersample)
    r = _RENDERERS.get(key)
    if r is None:
        r = Renderer(camera, supersample=supersample)
        for k in [k for k in _RENDERERS if k[0] == key[0]]:
            del _RENDERERS[k]  # one camera at a time per thread
        _RENDERERS[key] = r
    return r


def render_visibility(labels, corner_depth, gate_mask, depth_m, gate_index, window: int = 1,
                      tol_m: float = 0.05):
    """Visibility (4,) per label from the render: 1 where a nearer solid covers the corner.

    Args:
        labels: list of :class:`GateLabel` (3D visibility, corners in image order).
        corner_depth: per label (4,) camera-frame z (m) of its corners.
        gate_mask, depth_m: the render's (H, W) gate index and depth maps.
        gate_index: per label, its index in the scene's gates.
        window: half-size (px) of the square window around the corner's pixel.
        tol_m: a pixel occludes when it is nearer than the corner by more than this.

    A corner sits on its own frame's inner edge, so its window shows its own frame and
    (through the opening) what lies behind: neither occludes. It is occluded (1) when
    most of the window is a nearer surface that is not its own gate (another gate,
    clutter, a wall); the own frame hiding its corner at a grazing angle is kept from
    the 3D test (the render cannot tell it from the frame at the corner).
    """
    H, W = gate_mask.shape
    out = []
    for lab, zc, gi in zip(labels, corner_depth, gate_index):
        v = np.array(lab.visibility, dtype=int)
        for k in range(4):
            if v[k] == 0:
                continue
            x, y = lab.corners_px[k]
            xi, yi = int(round(x)), int(round(y))
            x0, x1 = max(0, xi - window), min(W, xi + window + 1)
            y0, y1 = max(0, yi - window), min(H, yi + window + 1)
            m = gate_mask[y0:y1, x0:x1]
            d = depth_m[y0:y1, x0:x1]
            occ = (m != gi) & (d < zc[k] - tol_m)
            render_occluded = occ.mean() > 0.5 if occ.size else False
            own_grazing = v[k] == 1 and np.all((m == gi) | (d >= zc[k] - tol_m))
            v[k] = 1 if (render_occluded or own_grazing) else 2
        out.append(v)
    return out


def _render_chunk(task: dict) -> list:
    """Render and write a chunk of frames; returns [(frame index, n sub-frames, n labels)]."""
    from gatepose.dataset.labels import format_label_line
    from gatepose.containers import GateLabel
    from gatepose.synth.render import encode_jpeg

    cam = task["camera"]
    renderer = _renderer(cam, task["supersample"])
    template = task["scene"]
    out = []
    for fr in task["frames"]:
        img_path = Path(fr["img_path"])
        lbl_path = Path(fr["label_path"])
        if img_path.exists() and lbl_path.exists():
            out.append((fr["index"], 0, -1))
            continue
        sensor = replace(template.sensor, seed=int(fr["noise_seed"]))
        subs = fr["T_w_c_subs"]
        mid = len(subs) // 2
        rb = fr.get("residual_blur")
        ker = None if rb is None else line_kernel(float(rb[0]), rb[1:])
        if len(subs) == 1:
            res = renderer.render(replace(template, T_w_c=subs[mid], sensor=sensor, blur_kernel=ker))
        else:
            scenes = [replace(template, T_w_c=T, sensor=sensor, blur_kernel=ker) for T in subs]
            res = renderer.render_motion(scenes)
        labels = fr["labels"]
        vis = render_visibility(labels, fr["corner_depth"], res.gate_mask, res.depth_m, fr["gate_index"])
        lines = []
        for lab, v in zip(labels, vis):
            corners = np.where(v[:, None] > 0, lab.corners_px, 0.0)
            lines.append(format_label_line(GateLabel(lab.box_xywh, corners, v, lab.gate_id), cam.width, cam.height))
        atomic_write_bytes(img_path, encode_jpeg(res.image_bgr, task["jpeg_quality"]))
        atomic_write_bytes(lbl_path, ("".join(line + "\n" for line in lines)).encode())
        out.append((fr["index"], len(subs), len(labels)))
    return out


def _run_tasks(fn, tasks, workers, scheduler, desc, total_frames):
    try:
        from gatepose.parallel import run_tasks
    except ImportError:  # H2's module not there yet: a minimal local stand-in
        run_tasks = None
    if run_tasks is not None:
        return run_tasks(fn, tasks, workers=workers, scheduler=scheduler, desc=desc)
    from tqdm import tqdm

    results = []
    if workers <= 1:
        for t in tqdm(tasks, desc=desc, unit="chunk", disable=None):
            results.append(fn(t))
        return results
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing as mp

    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
        for r in tqdm(ex.map(fn, tasks), total=len(tasks), desc=desc, unit="chunk", disable=None):
            results.append(r)
    return results


# --------------------------------------------------------------------------- main
def _write_csvs(plan: FlightPlan, out_root: Path):
    """``csv_raw/``, the two sync CSVs built from it and ``ros2bag_<flight>/``; returns the layout."""
    from gatepose.synth.tii_export import write_tii_files

    return write_tii_files(plan, Path(out_root), write_500hz=plan.config.write_500hz)


def simulate_flight(out_root: str | Path, config: FlightSimConfig = FlightSimConfig()) -> FlightSimResult:
    """Simulate, render and write one flight as ``out_root/<config.flight_name>/``.

    Returns a :class:`FlightSimResult`. Re-running with the same config skips frames
    already written (their JPEG and label exist) and rewrites the CSVs identically.
    """
    t_start = time.perf_counter()
    out_root = Path(out_root)
    cfg = config
    plan = plan_flight(cfg)
    layout = _write_csvs(plan, out_root)
    write_sim_truth(layout.dir, plan.T_b_c_true, cfg.errors.time_offset_s, plan.camera_true, cfg.errors)
    layout.camera_dir.mkdir(parents=True, exist_ok=True)
    layout.labels_dir.mkdir(parents=True, exist_ok=True)
    proj, zc = _true_labels(plan)
    if not cfg.render:
        from gatepose.dataset.labels import write_labels

        for k, name in enumerate(plan.img_filenames):
            write_labels(layout.label_path(name), proj.labels[k], plan.camera_true.width, plan.camera_true.height)
        return FlightSimResult(
            name=cfg.flight_name, flight_dir=layout.dir, frames=len(plan.t_s), rendered=0, skipped=len(plan.t_s),
            duration_s=float(len(plan.t_s) / FRAME_RATE_HZ),
            top_speed_m_s=float(np.max(np.linalg.norm(plan.trajectory.sample(plan.t_traj_s).velocity, axis=1))),
            labels=int(sum(len(x) for x in proj.labels)), dropout_rows=int(np.sum(~plan.valid)),
            mean_subframes=0.0, seconds=time.perf_counter() - t_start, fps=0.0, config=_config_dict(cfg))
    if cfg.physical_blur:
        subs_t, residual = _subframe_times(plan)
    else:
        subs_t, residual = [np.array([t]) for t in plan.t_traj_s], [None] * len(plan.t_s)
    names = plan.img_filenames
    frames = []
    todo = []
    for k in range(len(plan.t_s)):
        img_path = layout.camera_dir / names[k]
        lbl_path = layout.label_path(names[k])
        if img_path.exists() and lbl_path.exists():
            continue
        todo.append(k)
    # camera poses of all needed sub-frames in one batch
    flat = np.concatenate([subs_t[k] for k in todo]) if todo else np.zeros(0)
    T_flat = (plan.trajectory.sample(flat).T_w_b @ plan.T_b_c_true) if len(flat) else np.zeros((0, 4, 4))
    pos = 0
    gate_ids = list(plan.track.gate_ids)
    for k in todo:
        m = len(subs_t[k])
        Ts = T_flat[pos:pos + m]
        pos += m
        labs = proj.labels[k]
        gidx = [gate_ids.index(lab.gate_id) for lab in labs]
        frames.append({"index": k, "img_path": str(layout.camera_dir / names[k]),
                       "label_path": str(layout.label_path(names[k])), "T_w_c_subs": Ts,
                       "noise_seed": int(cfg.seed) * 1_000_003 + k, "labels": labs,
                       "residual_blur": residual[k],
                       "corner_depth": [zc[k, g] for g in gidx], "gate_index": gidx})
    scene = _scene_template(plan)
    tasks = [{"camera": plan.camera_true, "supersample": cfg.supersample, "scene": scene,
              "jpeg_quality": cfg.jpeg_quality,
              "frames": frames[i:i + cfg.chunk]} for i in range(0, len(frames), cfg.chunk)]
    t_render = time.perf_counter()
    results = _run_tasks(_render_chunk, tasks, int(cfg.workers), cfg.scheduler,
                         f"render {cfg.flight_name}", len(frames)) if tasks else []
    render_s = time.perf_counter() - t_render
    done = [r for chunk in results for r in chunk]
    rendered = [r for r in done if r[2] >= 0]
    n = len(plan.t_s)
    mean_sub = float(np.mean([len(s) for s in subs_t])) if subs_t else 0.0
    return FlightSimResult(
        name=cfg.flight_name, flight_dir=layout.dir, frames=n, rendered=len(rendered),
        skipped=n - len(rendered), duration_s=float(n / FRAME_RATE_HZ),
        top_speed_m_s=float(np.max(np.linalg.norm(plan.trajectory.sample(plan.t_traj_s).velocity, axis=1))),
        labels=int(sum(len(x) for x in proj.labels)), dropout_rows=int(np.sum(~plan.valid)),
        mean_subframes=mean_sub, seconds=time.perf_counter() - t_start,
        fps=len(rendered) / render_s if rendered and render_s > 0 else 0.0,
        config=_config_dict(cfg))


def _config_dict(cfg: FlightSimConfig) -> dict:
    d = asdict(cfg)
    d.pop("progress", None)
    return d
