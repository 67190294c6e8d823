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
(nominal camera, nominal ``T_b_c``, square gates, ``mocap_smoothing_ms=0``) reproduces
the labels (tested).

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

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from gatepose.synth.errors import FlightErrors, write_sim_truth
from gatepose.synth.flight_plan import (  # noqa: F401  (re-exported: the flight's public names)
    _LIGHTING, BLUR, EXPOSURE_S, FRAME_RATE_HZ, LIGHTING, T0_US, FlightPlan, FlightSimConfig, plan_flight,
    _calibration_errors, _extra_columns, _trajectory_for)
from gatepose.synth.flight_render import (  # noqa: F401  (re-exported)
    _RENDERERS, _render_chunk, _renderer, _run_tasks, _scene_template, _subframe_times, _true_labels,
    line_kernel, render_visibility)

__all__ = ["LIGHTING", "BLUR", "EXPOSURE_S", "FlightErrors", "FlightSimConfig", "FlightSimResult",
           "FlightPlan", "plan_flight", "simulate_flight", "full_duration_s", "render_visibility", "line_kernel"]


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
                         f"render {cfg.flight_name}") if tasks else []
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
