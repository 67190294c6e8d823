"""Domain-randomised training scenes (``gatepose synth scenes --domain random``).

The ``tii`` scenes (:func:`gatepose.synth.scenes.sample_scene`) look like the TII arena;
a detector trained only on them finds 44 % of the gates of a real venue with other
gates, a large hall, ceiling lights, floor markers and trusses (issue 13). This sampler
draws, per scene and from one numpy Generator (so a scene is a pure function of
``[seed, index]``):

- **gates** (1-6): square openings (the gate model and the labels assume square
  gates) of 1.0-2.0 m, outer/inner ratio 1.15-1.6, depth 3-35 cm, a printed face
  (:mod:`gatepose.synth.domain_textures` ``gateprint``: solid, stripes, checker borders
  of random cell size, AIRR-like corner checkers, two-tone, edge lines, text and logos)
  or a plain colour; one print for the whole venue or one per gate; placed scattered,
  along a course (gates behind each other: overlaps) or in a cluster; standing on the
  floor, on a post and base, on two legs with feet, on a tripod, or floating;
- **hall** (85 %): random size, procedural floor (tape lines, marks), walls, ceiling;
  rows of bright emissive light panels under the ceiling (over-exposure, bloom) with
  the point lights among them; or (15 %) floating gates before a procedural picture;
- **distractors**, never labelled (they are arena clutter, not gates): ArUco-like
  markers on the floor and on small boards, tape strips, ceiling trusses (lattice
  beams) and truss towers, window-like and banner rectangles, boxes;
- **camera and image**: the existing camera placement (target gate, distance, azimuth,
  elevation, off-centre aim, roll), auto or fixed exposure, noise, gamma 1.8-2.6,
  thesis motion kernels / defocus disk / physical motion blur, then
  :mod:`gatepose.synth.effects` (white balance, bloom, vignetting, saturation, contrast,
  resolution loss, sharpening, chroma noise) and JPEG quality 40-95.

Labels come from the same render-based code as the ``tii`` scenes
(:func:`gatepose.synth.scenes.labels_from_render`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from gatepose.gate import GateModel
from gatepose.geometry import axis_angle_to_matrix, rpy_to_matrix, se3
from gatepose.synth.effects import EffectsConfig, disk_kernel, sample_effects
from gatepose.synth.hall import (clutter_boxes, int_in, lamp_rows, log_uniform, markers_and_tapes,
                                 metal_material, srgb_albedo, stand_boxes, trusses_frames_banners)
from gatepose.synth.materials import Material
from gatepose.synth.render import Arena, Box, Light, Scene, SceneGate, Sensor, look_at

__all__ = ["DomainConfig", "STAND_KINDS", "LAYOUTS", "sample_domain_scene", "load_domain_config"]

STAND_KINDS = ("floor", "post", "legs", "tripod", "feet", "floating")
LAYOUTS = ("scatter", "course", "cluster")


@dataclass(frozen=True)
class DomainConfig:
    """Ranges of the domain-randomised scenes (ranges are ``(lo, hi)``, drawn uniformly
    unless said otherwise; integer ranges include both ends).

    Attributes:
        n_gates: gates per scene.
        inner_side_m: side of the square opening (quantised to 1 cm).
        outer_ratio: outer side / inner side (the washington venue: 1.40; 0.01 steps).
        depth_m: frame depth along the normal (1 cm steps).
        plain_prob: a gate frame in one plain colour instead of a print.
        same_print_prob: every gate of the scene wears the same print (one venue).
        layout_probs: probabilities of ``LAYOUTS`` (scattered, a course of gates behind
            each other, a cluster side by side).
        stand_probs: probabilities of ``STAND_KINDS``.
        hall_prob: a hall; otherwise gates floating before a procedural picture.
        hall_size_m: (x, y, z) ranges of the hall size.
        lamp_rows: rows of ceiling light panels.
        lamp_radiance: radiance of a light panel (linear; 1 = a white surface in full
            light: > 1 saturates), log-uniform.
        n_markers, n_tapes, n_trusses, n_frames, n_banners, n_clutter: distractors:
            ArUco-like markers (floor or boards), floor tape strips, truss beams/towers
            (ceiling or standing), rectangular (non-square) frames and windows, wall
            banners, boxes.
        distance_m: camera to target-gate distance, log-uniform.
        behind_prob: the camera sees the target gate from behind.
        gamma: sensor display gamma.
        kernel_blur_prob, defocus_prob: thesis motion kernel, defocus disk (the
            physical-blur share is ``ScenesConfig.physical_blur_prob``).
        jpeg_quality: JPEG quality range.
        effects: the image effects' ranges.
    """

    n_gates: tuple = (1, 6)
    inner_side_m: tuple = (1.0, 2.0)
    outer_ratio: tuple = (1.15, 1.6)
    depth_m: tuple = (0.03, 0.35)
    plain_prob: float = 0.15
    same_print_prob: float = 0.5
    layout_probs: tuple = (0.35, 0.4, 0.25)
    stand_probs: tuple = (0.25, 0.2, 0.15, 0.1, 0.2, 0.1)
    hall_prob: float = 0.85
    hall_size_m: tuple = ((15.0, 60.0), (12.0, 40.0), (5.0, 15.0))
    lamp_rows: tuple = (0, 5)
    lamp_radiance: tuple = (1.5, 40.0)
    n_markers: tuple = (0, 8)
    n_tapes: tuple = (0, 10)
    n_trusses: tuple = (0, 4)
    n_frames: tuple = (0, 3)
    n_banners: tuple = (0, 4)
    n_clutter: tuple = (0, 10)
    distance_m: tuple = (0.9, 16.0)
    behind_prob: float = 0.25
    gamma: tuple = (1.8, 2.6)
    kernel_blur_prob: float = 0.35
    defocus_prob: float = 0.15
    jpeg_quality: tuple = (40, 95)
    effects: EffectsConfig = field(default_factory=EffectsConfig)

    def __post_init__(self) -> None:
        from gatepose.errors import ConfigError

        for name in ("layout_probs", "stand_probs"):
            p = np.asarray(getattr(self, name), float)
            n = len(LAYOUTS if name == "layout_probs" else STAND_KINDS)
            if p.shape != (n,) or np.any(p < 0) or abs(p.sum() - 1) > 1e-6:
                raise ConfigError(f"DomainConfig.{name} must be {n} probabilities summing to 1, got {tuple(p)}")
        if not 1 <= self.n_gates[0] <= self.n_gates[1] <= 30:
            raise ConfigError(f"DomainConfig.n_gates must be 1 <= lo <= hi <= 30, got {self.n_gates}")
        if not 1.0 < self.outer_ratio[0] <= self.outer_ratio[1] < 5.0:
            raise ConfigError(f"DomainConfig.outer_ratio must be 1 < lo <= hi < 5, got {self.outer_ratio}")
        if not 0 < self.distance_m[0] < self.distance_m[1]:
            raise ConfigError(f"DomainConfig.distance_m must be 0 < lo < hi, got {self.distance_m}")
        q = self.jpeg_quality
        if not 1 <= q[0] <= q[1] <= 100:
            raise ConfigError(f"DomainConfig.jpeg_quality must be 1 <= lo <= hi <= 100, got {q}")


def load_domain_config(path) -> DomainConfig:
    """A :class:`DomainConfig` from a YAML mapping of its fields (lists for ranges; an
    ``effects`` mapping of :class:`EffectsConfig` fields); missing fields keep their
    defaults. Raises ConfigError naming the file and field."""
    import dataclasses
    from pathlib import Path

    import yaml

    from gatepose.errors import ConfigError

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: invalid YAML: {e}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: top level must be a mapping")

    def build(cls, d, where):
        if not isinstance(d, dict):
            raise ConfigError(f"{path}: {where} must be a mapping")
        known = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise ConfigError(f"{path}: unknown field(s) {unknown} in {where} (known: {sorted(known)})")
        kw = {}
        for k, v in d.items():
            if k == "effects":
                kw[k] = build(EffectsConfig, v, "effects")
            elif isinstance(v, list):
                kw[k] = tuple(tuple(x) if isinstance(x, list) else x for x in v)
            else:
                kw[k] = v
        try:
            return cls(**kw)
        except ConfigError as e:
            raise ConfigError(f"{path}: {e}") from None
        except (TypeError, ValueError) as e:
            raise ConfigError(f"{path}: {where}: {e}") from None

    return build(DomainConfig, raw, "the top level")


# ------------------------------------------------------------------- gates
def _gate_model(rng, dc: DomainConfig, stand: str) -> GateModel:
    inner = round(float(rng.uniform(*dc.inner_side_m)), 2)
    ratio = round(float(rng.uniform(*dc.outer_ratio)), 2)
    outer = round(max(inner * ratio, inner + 0.04), 2)
    depth = round(float(rng.uniform(*dc.depth_m)), 2)
    if stand == "post":
        return GateModel(inner, outer, depth, stand_height=round(float(rng.uniform(0.1, 1.5)), 2),
                         stand_width=round(float(rng.uniform(0.03, 0.15)), 2),
                         base_side=round(float(rng.uniform(0.3, 1.0)), 2),
                         base_height=round(float(rng.uniform(0.02, 0.1)), 2))
    return GateModel(inner, outer, depth, stand_height=0.0)


def _gate_material(rng, dc: DomainConfig, model: GateModel, print_seed: int) -> Material:
    from gatepose.synth.domain_textures import random_colour_u8

    if rng.random() < dc.plain_prob:
        return Material(srgb_albedo(random_colour_u8(rng, (0.0, 1.0), (0.05, 1.0))))
    ratio_milli = int(round(model.outer_side / model.inner_side * 1000))
    a = float(rng.uniform(0.6, 1.0))
    return Material((a, a, a), f"gateprint:{print_seed}:{ratio_milli}", model.outer_side)


def _layout_xy_yaw(rng, layout: str, n: int, half: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """Candidate (xy (2,), yaw) of ``n`` gates (more are drawn than needed; the caller
    keeps the ones that do not collide)."""
    out = []
    if layout == "scatter":
        for _ in range(6 * n):
            out.append((rng.uniform(-half, half), float(rng.uniform(-np.pi, np.pi))))
    elif layout == "course":
        p = rng.uniform(-half * 0.8, half * 0.8)
        h = float(rng.uniform(-np.pi, np.pi))
        for _ in range(6 * n):
            step = rng.uniform(3.0, 10.0)
            q = p + step * np.array([np.cos(h), np.sin(h)])
            if np.any(np.abs(q) > half):  # turn back into the hall
                h += np.pi / 2 + rng.uniform(0, np.pi / 2)
                continue
            p = q
            out.append((p.copy(), h + float(rng.normal(0, 0.2))))
            h += float(rng.normal(0, 0.45))
    else:  # cluster: side by side / staggered, facing about the same way
        c = rng.uniform(-half * 0.7, half * 0.7)
        h0 = float(rng.uniform(-np.pi, np.pi))
        for _ in range(6 * n):
            off = rng.normal(0, 3.0, 2)
            out.append((np.clip(c + off, -half, half), h0 + float(rng.normal(0, 0.4))))
    return out


def _place_gates(rng, dc: DomainConfig, hall, half) -> tuple[list[SceneGate], list[Box], list[str], str]:
    n = int_in(rng, dc.n_gates)
    shared = int(rng.integers(2 ** 31)) if rng.random() < dc.same_print_prob else None
    layout = LAYOUTS[int(rng.choice(len(LAYOUTS), p=dc.layout_probs))]
    gates, legs, stands, discs = [], [], [], []
    for xy, yaw in _layout_xy_yaw(rng, layout, n, half):
        if len(gates) == n:
            break
        stand = STAND_KINDS[int(rng.choice(len(STAND_KINDS), p=dc.stand_probs))] if hall else "floating"
        model = _gate_model(rng, dc, stand)
        r = model.outer_side / 2 + 0.6
        if any(np.linalg.norm(xy - c) < r + r2 for c, r2 in discs):
            continue
        b = model.outer_side / 2
        lift = float(rng.uniform(0.2, 1.5)) if stand in ("legs", "tripod") else 0.0
        if stand == "post":
            z, rp = -model.floor_z(), [rng.normal(0, 0.02), rng.normal(0, 0.02)]
        elif stand == "floating":
            z = float(rng.uniform(b + 0.2, b + 3.0)) if hall else float(rng.uniform(-3, 3))
            rp = list(rng.uniform(-0.5, 0.5, 2))
        else:
            z = b + lift + (float(rng.uniform(0.03, 0.12)) if stand == "feet" else 0.0)
            rp = [rng.normal(0, 0.015), rng.normal(0, 0.015)]
        T = se3(rpy_to_matrix([rp[0], rp[1], yaw]), [xy[0], xy[1], z])
        seed = shared if shared is not None else int(rng.integers(2 ** 31))
        gates.append(SceneGate(T, model, _gate_material(rng, dc, model, seed), metal_material(rng)))
        legs += stand_boxes(rng, T, model, stand, lift + (z - b - lift if stand == "feet" else 0.0))
        stands.append(stand)
        discs.append((xy, r))
    return gates, legs, stands, layout


# ------------------------------------------------------------------- camera
def _camera(rng, dc: DomainConfig, gates, boxes, size) -> tuple[np.ndarray, int]:
    """Camera pose (4, 4) aimed at a random gate (the tii scenes' placement, own
    ranges) and the index of that gate."""
    from gatepose.synth.placement import inside_solids

    target = int(rng.integers(len(gates)))
    tg = gates[target]
    centre = tg.T_w_g[:3, 3]
    for _ in range(200):
        d = log_uniform(rng, *dc.distance_m)
        az = rng.uniform(-1.2, 1.2) + (np.pi if rng.random() < dc.behind_prob else 0.0)
        el = rng.uniform(-0.3, 0.5)
        dir_g = np.array([-np.cos(el) * np.cos(az), -np.cos(el) * np.sin(az), np.sin(el)])
        eye = centre + tg.T_w_g[:3, :3] @ dir_g * d
        if size is not None:
            sx, sy, sz = size
            if not (abs(eye[0]) < sx / 2 - 0.3 and abs(eye[1]) < sy / 2 - 0.3 and 0.2 < eye[2] < sz - 0.5):
                continue
        if inside_solids(eye, gates, boxes, 0.25):
            continue
        fwd = (centre - eye) / np.linalg.norm(centre - eye)
        Rz = rpy_to_matrix([0.0, 0.0, rng.uniform(-0.45, 0.45)])
        right = np.cross(fwd, [0, 0, 1.0])
        right = right / max(np.linalg.norm(right), 1e-9)
        fwd2 = axis_angle_to_matrix(right * rng.uniform(-0.3, 0.3)) @ (Rz @ fwd)
        roll = rng.normal(0, 0.25) if rng.random() < 0.9 else rng.uniform(-1.0, 1.0)
        return look_at(eye, eye + fwd2, roll_rad=float(roll)), target
    eye = centre + tg.T_w_g[:3, :3] @ np.array([-4.0, 0.0, 0.0])
    return look_at(eye, centre), target


def _lights(rng, size, lamp_centres, T_w_c) -> list[Light]:
    from gatepose.synth.domain_textures import random_colour_u8

    out = []
    for k in range(4):
        if size is not None and lamp_centres and rng.random() < 0.7:
            p = np.asarray(lamp_centres[int(rng.integers(len(lamp_centres)))]) - [0, 0, 0.3]
        elif size is not None:
            p = np.array([rng.uniform(-size[0] / 2 + 1, size[0] / 2 - 1),
                          rng.uniform(-size[1] / 2 + 1, size[1] / 2 - 1), rng.uniform(0.5, 0.95) * size[2]])
        else:
            p = T_w_c[:3, 3] + rng.normal(0, 6.0, 3) + np.array([0, 0, 4.0])
        if rng.random() < 0.2:  # coloured (LED strips, stage light)
            col = np.asarray(srgb_albedo(random_colour_u8(rng, (0.5, 1.0), (0.8, 1.0)))) * 1.5 + 0.1
        else:
            col = np.clip(np.array([1.0, 0.95, 0.85]) * rng.uniform(0.75, 1.25, 3), 0, 2)
        out.append(Light(p, log_uniform(rng, 20.0, 800.0), tuple(col.tolist()), on=bool(k == 0 or rng.random() < 0.8)))
    return out


def _sensor_blur(rng, config, dc: DomainConfig) -> tuple[Sensor, np.ndarray | None, dict]:
    from gatepose.synth.blur import random_blur_kernel

    if rng.random() < 0.8:
        sensor = Sensor(gain=None, auto_target=float(rng.uniform(0.1, 0.6)))
    else:
        sensor = Sensor(gain=log_uniform(rng, 0.3, 30.0))
    sensor = replace(sensor, read_noise=float(rng.uniform(0.0, 0.03)), shot_noise=float(rng.uniform(0.0, 0.02)),
                     gamma=float(rng.uniform(*dc.gamma)), seed=int(rng.integers(2 ** 31)))
    u = rng.random()
    kernel, info = None, {"blur": "none"}
    if u < config.physical_blur_prob:
        v = rng.normal(size=3)
        v *= rng.uniform(0, config.max_speed_mps) / np.linalg.norm(v)
        w = rng.normal(size=3)
        w *= rng.uniform(0, config.max_rate_rps) / np.linalg.norm(w)
        info = dict(blur="physical", velocity_w=tuple(v.tolist()), omega_c=tuple(w.tolist()),
                    exposure_s=log_uniform(rng, *config.exposure_ms) / 1000)
    elif u < config.physical_blur_prob + dc.kernel_blur_prob:
        kernel, info = random_blur_kernel(rng), {"blur": "kernel"}
    elif u < config.physical_blur_prob + dc.kernel_blur_prob + dc.defocus_prob:
        kernel, info = disk_kernel(float(rng.uniform(*dc.effects.defocus_radius_px))), {"blur": "defocus"}
    return sensor, kernel, info


def sample_domain_scene(rng: np.random.Generator, config, domain: DomainConfig = DomainConfig(),
                        texture_bank: list[str] | None = None):
    """Draw one domain-randomised scene (no rendering); a pure function of ``rng``'s state.

    Args:
        config: the :class:`gatepose.synth.scenes.ScenesConfig` (physical-blur share
            and camera-motion ranges are taken from it).
        domain: the randomisation ranges.

    Returns:
        ``(Scene, info)``: ``info`` the fields of a
        :class:`gatepose.synth.scenes.SceneInfo` (``sample_scene`` makes one of them):
        target, blur, JPEG quality, camera motion, ``effects`` (the image effects) and
        ``extra``, the per-scene arrays written to the NPZ (``domain``,
        ``layout``, ``gate_texture`` (G,), ``gate_stand`` (G,), ``clutter_kind`` (O,) aligned with
        ``T_w_o``, ``effects`` (:meth:`ImageEffects.as_array`), ``gamma``).
    """
    from gatepose.synth.textures import texture_keys

    bank = texture_bank or texture_keys()
    hall = rng.random() < domain.hall_prob
    if hall:
        size = tuple(float(rng.uniform(*r)) for r in domain.hall_size_m)
        half = np.array(size[:2]) / 2 - 2.0
    else:
        size, half = None, np.array([9.0, 9.0])
    gates, boxes, stands, layout = _place_gates(rng, domain, hall, half)
    kinds = ["stand"] * len(boxes)
    lamp_centres: list = []
    if hall:
        for part in (markers_and_tapes(rng, domain, half), trusses_frames_banners(rng, domain, size, half),
                     clutter_boxes(rng, domain, half, bank)):
            boxes += part[0]
            kinds += part[1]
        lamp_boxes, lamp_centres = lamp_rows(rng, domain, size)
        boxes += lamp_boxes
        kinds += ["lamp"] * len(lamp_boxes)
    T_w_c, target = _camera(rng, domain, gates, [b for b, k in zip(boxes, kinds) if k != "lamp"], size)
    lights = _lights(rng, size, lamp_centres, T_w_c)
    sensor, kernel, blur = _sensor_blur(rng, config, domain)
    quality = int(rng.integers(domain.jpeg_quality[0], domain.jpeg_quality[1] + 1))
    effects = sample_effects(rng, domain.effects)
    if hall:
        tex = [f"{k}:{int(rng.integers(10 ** 6))}" for k in ("floor", "ceiling", "wall")]
        scales = rng.uniform([2.0, 2.0, 2.0], [10.0, 8.0, 12.0])
        mats = [Material(tuple(rng.uniform(0.5, 1.0, 3).tolist()), t, float(s)) for t, s in zip(tex, scales)]
        arena = Arena(size, mats[0], mats[2], mats[1], tuple(boxes))
        background = None
    else:
        arena = None
        background = f"bg:{int(rng.integers(10 ** 6))}" if rng.random() < 0.6 else bank[int(rng.integers(len(bank)))]
    amb = float(rng.uniform(0.02, 0.3)) * np.clip(rng.normal(1.0, 0.1, 3), 0.6, 1.4)
    scene = Scene(T_w_c, tuple(gates), tuple(lights), arena, background,
                  background_gain=float(rng.uniform(0.05, 0.8)), ambient_rgb=tuple(amb.tolist()),
                  blur_kernel=kernel, sensor=sensor)
    extra = {"domain": np.array("random"), "layout": np.array(layout),
             "gate_texture": np.array([g.frame.texture or "" for g in gates]),
             "gate_stand": np.array(stands), "clutter_kind": np.array(kinds, dtype="<U16"),
             "effects": effects.as_array(), "gamma": np.array(sensor.gamma)}
    return scene, dict(target=target, jpeg_quality=quality, effects=effects, extra=extra, **blur)
