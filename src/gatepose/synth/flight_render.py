"""Flight rendering: the scene, the motion-blur sub-frames, the true labels and the frame chunks.

The pieces :func:`gatepose.synth.flight.simulate_flight` renders a :class:`FlightPlan`
with: :func:`_scene_template` (arena, true gates, lights of the lighting condition),
:func:`_subframe_times` (physical motion blur), :func:`_true_labels` (projection of the
true world) and :func:`_render_chunk`, the task :func:`gatepose.parallel.run_tasks` runs
per chunk of frames (deterministic per frame, resumable, written atomically).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from gatepose import geometry as geo
from gatepose.atomic import atomic_write_bytes
from gatepose.synth.flight_plan import _LIGHTING, EXPOSURE_S, FlightPlan

__all__ = ["render_visibility", "line_kernel"]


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
    cfg = ProjectionConfig(gate_model=plan.track.gate_model, mocap_smoothing_ms=0.0)  # true poses: nothing to smooth
    proj = project_flight(fl, plan.camera_true, plan.T_b_c_true, cfg, T_w_g=Tg)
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


def _run_tasks(fn, tasks, workers, scheduler, desc):
    from gatepose.parallel import run_tasks

    return run_tasks(fn, tasks, workers=workers, scheduler=scheduler, desc=desc)
