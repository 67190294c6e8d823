"""Random labelled gate scenes for pre-training (thesis 3.4.1), deterministic and resumable.

Each scene has five gates at random non-intersecting poses, four point lights (each on
or off, random intensity), the camera aimed at one of the gates from a random distance
and direction (sometimes very close, sometimes from behind), and either an indoor arena
(textured floor, walls, clutter boxes) or, as in the thesis, gates in front of a random
background picture. Exposure, noise, JPEG quality and blur (thesis kernels, or
physically based camera-motion blur) are random too.

Per image ``i`` (zero-padded to 6 digits) in ``out_dir``:

- ``images/000123.jpg``: the rendered frame;
- ``labels/000123.txt``: YOLO-pose lines (``gatepose.dataset.labels``): corners tl, tr,
  br, bl *as seen in the image* (a gate seen from behind swaps left and right), the box
  around the visible outer frame (clipped), visibility from the render itself;
- ``poses/000123.npz``: the 4x4 world pose of every object (camera ``T_w_c``, gates
  ``T_w_g``, lights ``T_w_l``, clutter ``T_w_o``) plus the labels and render settings;

and for the whole set ``annotations.json`` (COCO keypoints) and ``dataset.yaml``
(Ultralytics pose: ``kpt_shape [4, 3]``, ``flip_idx [1, 0, 3, 2]``, ``names {0: gate}``).

Determinism: item ``i`` draws everything from ``numpy.random.default_rng([seed, i])``,
so the bytes of an item never depend on workers, order or interruptions. Resumable:
an item whose three files exist is skipped; every file is written atomically (temp
file + ``os.replace``) and the NPZ last, so a killed run leaves no half-written item.
"""

from __future__ import annotations

import io
import threading
import time
import zipfile
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from gatepose.atomic import atomic_write_bytes
from gatepose.camera import Camera
from gatepose.containers import GateLabel
from gatepose.gate import PART_FRAME, GateModel
from gatepose.geometry import axis_angle_to_matrix, invert, rpy_to_matrix, se3, transform_points
from gatepose.labelling.projection import image_corner_order
from gatepose.synth.materials import (random_gate_material, random_stand_material,
                                      random_surface_material)
from gatepose.synth.placement import inside_solids as _inside_solids
from gatepose.synth.render import (Arena, Box, Light, RenderResult, Renderer, Scene, SceneGate, Sensor,
                                   encode_jpeg, look_at)

__all__ = ["DOMAINS", "ScenesConfig", "ScenesResult", "SceneInfo", "sample_scene", "labels_from_render", "subframes_for_travel",
           "corner_visibility", "render_scene_item", "generate_scenes", "item_paths",
           "save_npz_deterministic"]

#: Scene generators: the thesis/TII-style scenes and the domain-randomised ones.
DOMAINS = ("tii", "random")


@dataclass(frozen=True)
class ScenesConfig:
    """Random-scene parameters (defaults follow thesis 3.4.1 where it says something).

    Attributes:
        camera: ``Camera.preset`` name (the real intrinsics and distortion, 640x480).
        n_gates, n_lights: five gates, four lights (thesis).
        distance_m: camera-to-target-gate distance range, sampled log-uniformly.
        behind_prob: probability that the camera looks at the target gate's back.
        arena_prob: indoor arena; otherwise gates before a background picture (thesis).
        kernel_blur_prob: thesis random 3x3/5x5/7x7 kernel.
        physical_blur_prob: camera-motion blur (sub-frames); exclusive with a kernel.
        max_speed_mps, max_rate_rps, exposure_ms: physical blur's camera motion.
        motion_subframes: most sub-frames of a physically blurred frame; each frame uses
            one per 1.5 px of image travel of the target gate (at least 2), so a long
            streak is smooth and a short one cheap.
        supersample, msaa: renderer anti-aliasing; 4x MSAA at 1x resolution measured the
            best edges per cost (rms 0.07 px; supersample 2: 0.09 px and slower).
        pinhole_scale: renderer canvas focal scale (1: full detail; 0.7: ~2x less fill).
        jpeg_quality: range of JPEG qualities.
        min_frame_px: a gate gets a label when at least this many pixels of its frame are
            seen, or at least one corner is in the image.
        domain: ``"tii"`` (the thesis-style scenes above, the default: same bytes for a
            seed as before the option existed) or ``"random"``: domain-randomised scenes
            (:mod:`gatepose.synth.domain`; physical blur, camera motion, anti-aliasing
            and the labelling rule are taken from this config, the rest from
            ``domain_config``).
        domain_config: a :class:`gatepose.synth.domain.DomainConfig` for ``"random"``
            (None: its defaults).
    """

    camera: str = "tii-ellipse-lemniscate"
    n_gates: int = 5
    n_lights: int = 4
    distance_m: tuple = (0.9, 14.0)
    behind_prob: float = 0.3
    arena_prob: float = 0.7
    kernel_blur_prob: float = 0.5
    physical_blur_prob: float = 0.1
    max_speed_mps: float = 20.0
    max_rate_rps: float = 3.0
    exposure_ms: tuple = (1.0, 8.0)
    motion_subframes: int = 16
    supersample: int = 1
    msaa: int = 4
    pinhole_scale: float = 1.0
    jpeg_quality: tuple = (75, 95)
    min_frame_px: int = 20
    domain: str = "tii"
    domain_config: object = None

    def __post_init__(self) -> None:
        from gatepose.errors import ConfigError

        if self.domain not in DOMAINS:
            raise ConfigError(f"ScenesConfig.domain must be one of {DOMAINS}, got {self.domain!r}")

        if self.n_gates < 1 or self.n_lights < 0:
            raise ConfigError("ScenesConfig: n_gates must be >= 1 and n_lights >= 0")
        lo, hi = self.distance_m
        if not 0 < lo < hi:
            raise ConfigError(f"ScenesConfig.distance_m must be 0 < lo < hi, got {self.distance_m}")
        for name in ("behind_prob", "arena_prob", "kernel_blur_prob", "physical_blur_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"ScenesConfig.{name} must be in [0, 1]")


@dataclass(frozen=True)
class SceneInfo:
    """What :func:`sample_scene` chose besides the :class:`Scene`: the target gate, the
    blur and the JPEG quality, and the camera motion for physical blur; for the
    ``random`` domain also the image effects (:class:`gatepose.synth.effects.ImageEffects`,
    applied to the 8-bit frame) and extra NPZ arrays (``extra``)."""

    target: int
    blur: str  # "none" | "kernel" | "physical" | "defocus" (random domain)
    jpeg_quality: int
    velocity_w: tuple = (0.0, 0.0, 0.0)
    omega_c: tuple = (0.0, 0.0, 0.0)
    exposure_s: float = 0.0
    effects: object = None
    extra: dict = field(default_factory=dict)


# ---------------------------------------------------------------------- sampling
def _log_uniform(rng, lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _gate_pose(rng, model: GateModel, xy, arena: bool) -> np.ndarray:
    if arena and rng.random() < 0.85:  # standing upright on the floor, slight lean
        rpy = [rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(-np.pi, np.pi)]
        z = -model.floor_z()
    else:  # tilted / floating (thesis: random rotations)
        rpy = [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-np.pi, np.pi)]
        z = rng.uniform(0.0, 2.0) - model.floor_z() if arena else rng.uniform(-3, 3)
    return se3(rpy_to_matrix(rpy), [xy[0], xy[1], z])


def sample_scene(rng: np.random.Generator, config: ScenesConfig = ScenesConfig(),
                 texture_bank: list[str] | None = None) -> tuple[Scene, SceneInfo]:
    """Draw one random scene (no rendering). Pure function of ``rng``'s state.

    ``config.domain == "random"`` hands over to :func:`gatepose.synth.domain.sample_domain_scene`.
    """
    from gatepose.synth.blur import random_blur_kernel
    from gatepose.synth.textures import texture_keys

    if config.domain == "random":
        from gatepose.synth.domain import DomainConfig, sample_domain_scene

        scene, info = sample_domain_scene(rng, config, config.domain_config or DomainConfig(), texture_bank)
        return scene, SceneInfo(**info)
    bank = texture_bank or texture_keys()
    arena_mode = rng.random() < config.arena_prob
    if arena_mode:
        size = (float(rng.uniform(18, 40)), float(rng.uniform(12, 26)), float(rng.uniform(5, 12)))
        half = np.array(size[:2]) / 2 - 2.0
    else:
        size = None
        half = np.array([9.0, 9.0])
    # gates: non-intersecting bounding circles (xy) / spheres
    gates: list[SceneGate] = []
    centres = []
    for _ in range(400):
        if len(gates) == config.n_gates:
            break
        # sizes on a grid (cm) so the tessellated meshes are cached
        model = GateModel(inner_side=float(rng.choice([1.40, 1.45, 1.50, 1.524, 1.55, 1.60])),
                          outer_side=float(rng.choice([2.2, 2.3, 2.4, 2.5, 2.6, 2.7, 2.8, 2.9])),
                          depth=float(rng.choice([0.05, 0.08, 0.10, 0.15, 0.20])))
        xy = rng.uniform(-half, half)
        T = _gate_pose(rng, model, xy, arena_mode)
        r = np.hypot(model.outer_side / 2, model.outer_side / 2 + model.stand_height)
        c = T[:3, 3]
        if arena_mode:
            ok = all(np.linalg.norm(c[:2] - c2[:2]) > r + r2 + 0.2 for c2, r2 in centres)
        else:
            ok = all(np.linalg.norm(c - c2) > r + r2 + 0.2 for c2, r2 in centres)
        if ok:
            centres.append((c, r))
            gates.append(SceneGate(T, model, random_gate_material(rng, bank), random_stand_material(rng)))
    clutter: list[Box] = []
    if arena_mode:
        for _ in range(int(rng.integers(0, 9))):
            s = rng.uniform(0.3, 2.0, 3)
            xy = rng.uniform(-half - 1.0, half + 1.0)
            if any(np.linalg.norm(xy - c[:2]) < r + np.hypot(*s[:2]) / 2 for c, r in centres):
                continue
            T = se3(rpy_to_matrix([0, 0, rng.uniform(-np.pi, np.pi)]), [xy[0], xy[1], s[2] / 2])
            clutter.append(Box(T, tuple(s.tolist()), random_surface_material(rng, bank)))
        arena = Arena(size, random_surface_material(rng, bank), random_surface_material(rng, bank),
                      random_surface_material(rng, bank), tuple(clutter))
    else:
        arena = None
    # camera aimed at one gate
    target = int(rng.integers(len(gates)))
    tg = gates[target]
    T_w_c = None
    for _ in range(200):
        d = _log_uniform(rng, *config.distance_m)
        az = rng.uniform(-1.2, 1.2) + (np.pi if rng.random() < config.behind_prob else 0.0)
        el = rng.uniform(-0.3, 0.6)
        dir_g = np.array([-np.cos(el) * np.cos(az), -np.cos(el) * np.sin(az), np.sin(el)])
        centre = tg.T_w_g[:3, 3]
        eye = centre + tg.T_w_g[:3, :3] @ dir_g * d
        if arena_mode:
            sx, sy, sz = size
            if not (abs(eye[0]) < sx / 2 - 0.3 and abs(eye[1]) < sy / 2 - 0.3 and 0.3 < eye[2] < sz - 0.3):
                continue
        if _inside_solids(eye, gates, clutter, 0.25):
            continue
        # aim off-centre so the gate lands anywhere in the image, and roll the camera
        fwd = (centre - eye) / np.linalg.norm(centre - eye)
        yaw_off, pitch_off = rng.uniform(-0.45, 0.45), rng.uniform(-0.3, 0.3)
        Rz = rpy_to_matrix([0.0, 0.0, yaw_off])
        right = np.cross(fwd, [0, 0, 1.0])
        right = right / max(np.linalg.norm(right), 1e-9)
        fwd2 = axis_angle_to_matrix(right * pitch_off) @ (Rz @ fwd)
        roll = rng.normal(0, 0.25) if rng.random() < 0.9 else rng.uniform(-1.0, 1.0)
        T_w_c = look_at(eye, eye + fwd2, roll_rad=float(roll))
        break
    if T_w_c is None:  # fall back: straight in front of the gate
        eye = tg.T_w_g[:3, 3] + tg.T_w_g[:3, :3] @ np.array([-4.0, 0.0, 0.0])
        T_w_c = look_at(eye, tg.T_w_g[:3, 3])
    # lights
    lights = []
    for _ in range(config.n_lights):
        if arena_mode:
            p = np.array([rng.uniform(-size[0] / 2 + 1, size[0] / 2 - 1),
                          rng.uniform(-size[1] / 2 + 1, size[1] / 2 - 1),
                          rng.uniform(0.5, 0.95) * size[2]])
        else:
            p = T_w_c[:3, 3] + rng.normal(0, 6.0, 3) + np.array([0, 0, 4.0])
        colour = np.clip(np.array([1.0, 0.95, 0.85]) * rng.uniform(0.8, 1.2, 3), 0, 2)
        lights.append(Light(p, _log_uniform(rng, 20.0, 600.0), tuple(colour.tolist()),
                            on=bool(rng.random() < 0.85)))
    # sensor and blur
    if rng.random() < 0.8:
        sensor = Sensor(gain=None, auto_target=float(rng.uniform(0.12, 0.55)))
    else:
        sensor = Sensor(gain=_log_uniform(rng, 0.3, 30.0))
    sensor = replace(sensor, read_noise=float(rng.uniform(0.0, 0.02)), shot_noise=float(rng.uniform(0.0, 0.01)),
                     seed=int(rng.integers(2 ** 31)))
    u = rng.random()
    kernel = None
    info = dict(target=target, blur="none", jpeg_quality=int(rng.integers(config.jpeg_quality[0],
                                                                          config.jpeg_quality[1] + 1)))
    if u < config.physical_blur_prob:
        v = rng.normal(size=3)
        v *= rng.uniform(0, config.max_speed_mps) / np.linalg.norm(v)
        w = rng.normal(size=3)
        w *= rng.uniform(0, config.max_rate_rps) / np.linalg.norm(w)
        info.update(blur="physical", velocity_w=tuple(v.tolist()), omega_c=tuple(w.tolist()),
                    exposure_s=_log_uniform(rng, *config.exposure_ms) / 1000)
    elif u < config.physical_blur_prob + config.kernel_blur_prob:
        kernel = random_blur_kernel(rng)
        info["blur"] = "kernel"
    background = None if arena_mode else bank[int(rng.integers(len(bank)))]
    scene = Scene(T_w_c, tuple(gates), tuple(lights), arena, background,
                  background_gain=float(rng.uniform(0.05, 0.6)),
                  ambient_rgb=tuple([float(rng.uniform(0.01, 0.15))] * 3), blur_kernel=kernel, sensor=sensor)
    return scene, SceneInfo(**info)


def subframes_for_travel(T_w_c0: np.ndarray, T_w_c1: np.ndarray, gate: SceneGate, camera: Camera,
                         max_n: int = 16, px_per_subframe: float = 1.5) -> int:
    """Sub-frames for physical blur: one per ``px_per_subframe`` of the largest image
    travel of the gate's corners between camera poses (4, 4) at exposure start and end,
    clipped to [2, max_n]."""
    pts = transform_points(gate.T_w_g, np.concatenate([gate.model.inner_corners(), gate.model.outer_corners()]))
    p0, ok0 = camera.project(transform_points(invert(T_w_c0), pts), require_in_image=False)
    p1, ok1 = camera.project(transform_points(invert(T_w_c1), pts), require_in_image=False)
    ok = ok0 & ok1
    travel = float(np.max(np.linalg.norm(p1[ok] - p0[ok], axis=1))) if np.any(ok) else 0.0
    return int(np.clip(np.ceil(travel / px_per_subframe), 2, max(2, int(max_n))))


# ------------------------------------------------------------------------ labels
def corner_visibility(corners_c: np.ndarray, gate_index: int, result: RenderResult, camera: Camera,
                      radius_px: int = 2, tol_m: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Visibility flags of one gate's corners from the render's own mask and depth.

    Args:
        corners_c: (4, 3) corners in the camera frame (model order).
        gate_index: index of the gate in ``Scene.gates``.
        result: the render of that scene.
        radius_px: half-size of the neighbourhood looked at around each corner pixel.
        tol_m: a surface counts as in front when nearer than the corner by more than this.

    Returns:
        ``(pixels (4, 2), visibility (4,))``: 0 outside the image or beyond the lens
        model's radius (pixels 0), 1 when most of the neighbourhood shows a nearer solid
        that is not this gate's own frame (another gate, its own stand, clutter), else 2.
    """
    pix, ok = camera.project(corners_c)
    vis = np.zeros(4, dtype=int)
    H, W = result.gate_mask.shape
    for k in np.nonzero(ok)[0]:
        u, v = (int(np.floor(x + 0.5)) for x in pix[k])
        ys, xs = slice(max(v - radius_px, 0), min(v + radius_px + 1, H)), slice(max(u - radius_px, 0),
                                                                             min(u + radius_px + 1, W))
        depth = result.depth_m[ys, xs]
        own = (result.gate_mask[ys, xs] == gate_index) & (result.part_mask[ys, xs] == PART_FRAME)
        front = (depth < corners_c[k, 2] - tol_m) & ~own
        vis[k] = 1 if front.mean() > 0.5 else 2
    pix = np.where(ok[:, None], pix, 0.0)
    return pix, vis


def labels_from_render(scene: Scene, result: RenderResult, camera: Camera, min_frame_px: int = 20
                       ) -> tuple[list[GateLabel], dict]:
    """Labels (image order) of every gate of ``scene`` from its render.

    Returns ``(labels, arrays)``: ``labels`` holds a :class:`GateLabel` (``gate_id`` =
    index in ``scene.gates``) per labelled gate; ``arrays`` the per-gate values for the
    NPZ: ``corners_px`` (G, 4, 2), ``visibility`` (G, 4), ``box_xyxy`` (G, 4) (NaN when
    unlabelled), ``labelled`` (G,), ``behind`` (G,), ``frame_px`` (G,).
    """
    G = len(scene.gates)
    W, H = camera.width, camera.height
    T_c_w = invert(scene.T_w_c)
    out = {"corners_px": np.zeros((G, 4, 2)), "visibility": np.zeros((G, 4), int),
           "box_xyxy": np.full((G, 4), np.nan), "labelled": np.zeros(G, bool), "behind": np.zeros(G, bool),
           "frame_px": np.zeros(G, int)}
    labels = []
    frame_gate = np.where(result.part_mask == PART_FRAME, result.gate_mask, -1).ravel()
    flat = np.flatnonzero(frame_gate >= 0)  # one pass over the image for all gates
    flat_gate = frame_gate[flat]
    for i, g in enumerate(scene.gates):
        T_c_g = T_c_w @ g.T_w_g
        corners_c = transform_points(T_c_g, g.model.inner_corners())
        pix, vis = corner_visibility(corners_c, i, result, camera)
        behind = transform_points(invert(T_c_g), np.zeros((1, 3)))[0, 0] > 0  # camera on +x side
        perm = image_corner_order(T_c_g)  # seen from behind or turned: names as they look
        pix, vis = pix[perm], vis[perm]
        sel = flat[flat_gate == i]
        vs, us = sel // W, sel % W
        out["frame_px"][i] = len(us)
        out["behind"][i] = behind
        out["corners_px"][i], out["visibility"][i] = pix, vis
        if len(us) < min_frame_px and not np.any(vis > 0):
            continue
        if len(us) == 0:  # only corners (hidden frame): still a label, box around the corners
            pts = pix[vis > 0]
            x1, y1 = pts.min(axis=0)
            x2, y2 = pts.max(axis=0)
        else:
            x1, x2 = us.min() - 0.5, us.max() + 0.5
            y1, y2 = vs.min() - 0.5, vs.max() + 0.5
            pts = pix[vis > 0]
            if len(pts):
                x1, y1 = min(x1, pts[:, 0].min()), min(y1, pts[:, 1].min())
                x2, y2 = max(x2, pts[:, 0].max()), max(y2, pts[:, 1].max())
        x1, x2 = float(np.clip(x1, 0, W)), float(np.clip(x2, 0, W))
        y1, y2 = float(np.clip(y1, 0, H)), float(np.clip(y2, 0, H))
        if x2 - x1 < 1 or y2 - y1 < 1:
            continue
        box = np.array([(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1])
        labels.append(GateLabel(box, pix, vis, gate_id=i))
        out["box_xyxy"][i] = [x1, y1, x2, y2]
        out["labelled"][i] = True
    return labels, out


# ------------------------------------------------------------------------- files
def item_paths(out_dir: str | Path, index: int) -> dict:
    """The three files of item ``index``: ``{"image", "label", "npz"}`` paths."""
    out = Path(out_dir)
    stem = f"{index:06d}"
    return {"image": out / "images" / f"{stem}.jpg", "label": out / "labels" / f"{stem}.txt",
            "npz": out / "poses" / f"{stem}.npz"}


def save_npz_deterministic(path: str | Path, **arrays) -> None:
    """Like ``numpy.savez`` but byte-reproducible (fixed zip timestamps, sorted names) and atomic."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            arr = io.BytesIO()
            np.lib.format.write_array(arr, np.asarray(arrays[name]), allow_pickle=False)
            zf.writestr(info, arr.getvalue())
    atomic_write_bytes(Path(path), buf.getvalue())


_LOCAL = threading.local()


def _renderer(camera_name: str, supersample: int, pinhole_scale: float = 1.0, msaa: int = 0
              ) -> tuple[Renderer, Camera]:
    """One Renderer per (thread, camera, settings): GL contexts belong to a thread."""
    cache = getattr(_LOCAL, "renderers", None)
    if cache is None:
        cache = _LOCAL.renderers = {}
    key = (camera_name, supersample, pinhole_scale, msaa)
    if key not in cache:
        from gatepose.synth.textures import texture_keys

        cam = Camera.preset(camera_name)
        r = Renderer(cam, supersample=supersample, pinhole_scale=pinhole_scale, msaa=msaa)
        r.preload_textures(texture_keys())  # the scene sampler's default bank
        cache[key] = (r, cam)
    return cache[key]


def render_scene_item(task: tuple) -> dict:
    """Render and write one item; the unit of work of :func:`generate_scenes`.

    ``task = (out_dir, index, seed, config)``. Skips the item when its files exist.
    Returns ``{"index", "skipped", "n_labels", "seconds"}``.
    """
    out_dir, index, seed, config = task
    paths = item_paths(out_dir, index)
    if all(p.exists() for p in paths.values()):
        return {"index": index, "skipped": True, "n_labels": -1, "seconds": 0.0}
    t0 = time.perf_counter()
    rng = np.random.default_rng([int(seed), int(index)])
    renderer, cam = _renderer(config.camera, config.supersample, config.pinhole_scale, config.msaa)
    scene, info = sample_scene(rng, config)
    n_sub = 1
    if info.blur == "physical":
        from gatepose.synth.blur import camera_motion_scenes

        ends = camera_motion_scenes(scene, info.velocity_w, info.omega_c, 2 * info.exposure_s, 2)
        n_sub = subframes_for_travel(ends[0].T_w_c, ends[1].T_w_c, scene.gates[info.target], cam,
                                     config.motion_subframes)
        subs = camera_motion_scenes(scene, info.velocity_w, info.omega_c, info.exposure_s, n_sub)
        result = renderer.render_motion(subs)
    else:
        result = renderer.render(scene)
    labels, arr = labels_from_render(scene, result, cam, config.min_frame_px)
    image = result.image_bgr
    if info.effects is not None:  # random domain: camera/image effects (no edge moves)
        from gatepose.synth.effects import apply_effects

        image = apply_effects(image, info.effects)
    jpg = encode_jpeg(image, info.jpeg_quality)
    for p in paths.values():
        p.parent.mkdir(parents=True, exist_ok=True)
    from gatepose.dataset.labels import format_label_line

    atomic_write_bytes(paths["image"], jpg)
    text = "".join(format_label_line(lb, cam.width, cam.height) + "\n" for lb in labels)
    atomic_write_bytes(paths["label"], text.encode("utf-8"))
    lights = scene.lights
    clutter = scene.arena.clutter if scene.arena is not None else ()
    save_npz_deterministic(
        paths["npz"],
        T_w_c=scene.T_w_c,
        T_w_g=np.array([g.T_w_g for g in scene.gates]).reshape(-1, 4, 4),
        T_w_l=np.array([li.T_w_l for li in lights]).reshape(-1, 4, 4),
        light_on=np.array([li.on for li in lights], bool),
        light_intensity=np.array([li.intensity for li in lights], float),
        T_w_o=np.array([b.T_w_o for b in clutter]).reshape(-1, 4, 4),
        clutter_size_xyz=np.array([b.size_xyz for b in clutter], float).reshape(-1, 3),
        gate_inner_side=np.array([g.model.inner_side for g in scene.gates]),
        gate_outer_side=np.array([g.model.outer_side for g in scene.gates]),
        gate_depth=np.array([g.model.depth for g in scene.gates]),
        K=cam.K, dist=cam.dist, image_size=np.array([cam.width, cam.height]),
        target_gate=np.array(info.target), blur=np.array(info.blur),
        jpeg_quality=np.array(info.jpeg_quality),
        velocity_w=np.array(info.velocity_w), omega_c=np.array(info.omega_c),
        exposure_s=np.array(info.exposure_s), n_subframes=np.array(n_sub),
        seed=np.array([int(seed), int(index)]),
        **arr,
        **info.extra,
    )
    return {"index": index, "skipped": False, "n_labels": len(labels), "seconds": time.perf_counter() - t0}


@dataclass
class ScenesResult:
    """Outcome of :func:`generate_scenes`."""

    out_dir: str
    n: int
    generated: int
    skipped: int
    n_labels: int
    seconds: float
    frames_per_s: float
    coco_path: str
    yaml_path: str
    config: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        return (f"{self.n} scenes in {self.out_dir}: {self.generated} rendered, {self.skipped} already done, "
                f"{self.n_labels} gate labels; {self.seconds:.1f} s ({self.frames_per_s:.1f} frames/s)\n"
                f"COCO: {self.coco_path}\nYOLO dataset: {self.yaml_path}")


def _clean_stale_temps(out: Path) -> None:
    for sub in ("images", "labels", "poses"):
        d = out / sub
        if d.is_dir():
            for p in d.glob(".*.tmp"):
                try:
                    p.unlink()
                except OSError:
                    pass


def _write_set_files(out: Path, n: int, width: int, height: int) -> tuple[Path, Path]:
    from gatepose.dataset.coco import write_coco_keypoints
    from gatepose.dataset.labels import atomic_write_text

    images, per_image = [], []
    for i in range(n):
        p = item_paths(out, i)
        with np.load(p["npz"]) as z:
            labels = [GateLabel(np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2, b[2] - b[0], b[3] - b[1]]),
                                z["corners_px"][g], z["visibility"][g], gate_id=int(g))
                      for g in np.nonzero(z["labelled"])[0] for b in [z["box_xyxy"][g]]]
        images.append({"id": i + 1, "file_name": f"images/{i:06d}.jpg", "width": width, "height": height})
        per_image.append(labels)
    coco = out / "annotations.json"
    write_coco_keypoints(coco, images, per_image, width, height)
    yaml_path = out / "dataset.yaml"
    atomic_write_text(yaml_path, (
        "# gatepose random gate scenes (thesis 3.4.1); Ultralytics YOLO-pose dataset\n"
        f"path: {out.resolve()}\n"
        "train: images\n"
        "val: images\n"
        "kpt_shape: [4, 3]\n"
        "flip_idx: [1, 0, 3, 2]\n"
        "names:\n"
        "  0: gate\n"))
    return coco, yaml_path


def generate_scenes(out_dir: str | Path, n: int, seed: int = 0, workers: int = 1, scheduler=None,
                    config: ScenesConfig = ScenesConfig()) -> ScenesResult:
    """Render ``n`` random labelled scenes into ``out_dir`` (see the module docstring).

    Deterministic for ``seed``; resumable (finished items are skipped); parallel over
    ``workers`` processes or the Dask cluster at ``scheduler`` (same bytes either way;
    Dask workers write ``out_dir`` themselves, so it must be on a file system they share).
    """
    from gatepose.errors import ConfigError
    from gatepose.parallel import run_tasks

    if int(n) < 0:
        raise ConfigError(f"--n must be >= 0, got {n}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _clean_stale_temps(out)
    cam = Camera.preset(config.camera)
    t0 = time.perf_counter()
    todo = [i for i in range(n) if not all(p.exists() for p in item_paths(out, i).values())]
    tasks = [(str(out), i, int(seed), config) for i in todo]
    results = run_tasks(render_scene_item, tasks, workers=workers, scheduler=scheduler, desc="scenes")
    generated = sum(1 for r in results if not r["skipped"])
    coco, yaml_path = _write_set_files(out, n, cam.width, cam.height)
    dt = time.perf_counter() - t0
    n_labels = 0
    for i in range(n):
        with np.load(item_paths(out, i)["npz"]) as z:
            n_labels += int(z["labelled"].sum())
    return ScenesResult(str(out), int(n), generated, int(n) - generated, n_labels, dt,
                        generated / dt if dt > 0 else 0.0, str(coco), str(yaml_path), asdict(config))
