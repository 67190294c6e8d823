"""Hall furniture of the domain-randomised scenes (:mod:`gatepose.synth.domain`): gate
stands (legs, feet, tripods), distractors (ArUco-like markers, tape strips, lattice
trusses and truss squares, rectangular frames and windows, banners, boxes) and rows of
emissive ceiling light panels. Everything is a :class:`~gatepose.synth.render.Box`
(arena clutter), so none of it is ever a gate or gets a label. Pure functions of a
numpy Generator and the arguments.
"""

from __future__ import annotations

import numpy as np

from gatepose.gate import GateModel
from gatepose.geometry import rpy_to_matrix, se3
from gatepose.synth.materials import Material
from gatepose.synth.render import Box

__all__ = ["srgb_albedo", "log_uniform", "int_in", "metal_material", "bar_box", "stand_boxes", "markers_and_tapes", "trusses_frames_banners", "rect_frame",
           "clutter_boxes", "lamp_rows"]


def log_uniform(rng, lo, hi) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def int_in(rng, rng_pair) -> int:
    return int(rng.integers(rng_pair[0], rng_pair[1] + 1))


def srgb_albedo(rgb_u8) -> tuple:
    """Linear albedo (3,) of an sRGB uint8 colour (the renderer squares textures too)."""
    return tuple(float((v / 255.0) ** 2) for v in rgb_u8)


def bar_box(p0_w, p1_w, thickness: float, material: Material) -> Box:
    """A square-section bar (:class:`Box`) from ``p0_w`` to ``p1_w`` (3,) (world, m)."""
    p0, p1 = np.asarray(p0_w, float), np.asarray(p1_w, float)
    d = p1 - p0
    length = float(np.linalg.norm(d))
    x = d / max(length, 1e-9)
    h = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(h, x)
    y /= np.linalg.norm(y)
    R = np.stack([x, y, np.cross(x, y)], axis=1)
    return Box(se3(R, (p0 + p1) / 2), (max(length, 1e-3), thickness, thickness), material)


def metal_material(rng) -> Material:
    from gatepose.synth.domain_textures import random_colour_u8

    if rng.random() < 0.6:
        g = float(rng.uniform(0.01, 0.5))
        return Material((g, g, g))
    return Material(srgb_albedo(random_colour_u8(rng, (0.0, 1.0), (0.2, 1.0))))


def stand_boxes(rng, T_w_g: np.ndarray, model: GateModel, stand: str, lift: float) -> list[Box]:
    """Clutter solids under a gate: legs + feet, tripod bars or floor feet (world)."""
    b, d = model.outer_side / 2, model.depth / 2
    mat = metal_material(rng)
    R, t = T_w_g[:3, :3], T_w_g[:3, 3]

    def w(p):
        return R @ np.asarray(p, float) + t

    out = []
    if stand in ("legs", "feet"):
        th = float(rng.uniform(0.03, 0.12))
        foot = float(rng.uniform(0.3, 1.0))
        for s in (-1, 1):
            y = s * (b - th / 2)
            if stand == "legs":
                out.append(bar_box(w([0, y, -b]), w([0, y, -b - lift]), th, mat))
            fz = -b - lift + th / 2
            out.append(bar_box(w([-foot / 2, y, fz]), w([foot / 2, y, fz]), th, mat))
    elif stand == "tripod":
        th = float(rng.uniform(0.02, 0.06))
        top = w([0, 0, -b])
        spread = float(rng.uniform(0.3, 0.8)) * max(lift, 0.3)
        for k in range(3):
            a = k * 2 * np.pi / 3 + float(rng.uniform(-0.3, 0.3))
            out.append(bar_box(top, w([spread * np.cos(a), spread * np.sin(a), -b - lift]), th, mat))
    return out


def _flat_box(T_w_o, size, material) -> Box:
    return Box(T_w_o, tuple(float(v) for v in size), material)


def markers_and_tapes(rng, dc, half) -> tuple[list[Box], list[str]]:
    boxes, kinds = [], []
    seeds = [int(rng.integers(10 ** 6)) for _ in range(int(rng.integers(1, 4)))]
    for _ in range(int_in(rng, dc.n_markers)):
        s = float(rng.uniform(0.2, 1.0))
        mat = Material((0.8, 0.8, 0.8), f"marker:{seeds[int(rng.integers(len(seeds)))]}", s)
        xy = rng.uniform(-half, half)
        yaw = float(rng.uniform(-np.pi, np.pi))
        if rng.random() < 0.5:  # flat on the floor (top face: u = x, v = y)
            boxes.append(_flat_box(se3(rpy_to_matrix([0, 0, yaw]), [xy[0], xy[1], 0.004]), (s, s, 0.008), mat))
        else:  # a board on a small stand (front face: u = y, v = z)
            h = float(rng.uniform(0.1, 1.0))
            boxes.append(_flat_box(se3(rpy_to_matrix([0, 0, yaw]), [xy[0], xy[1], h + s / 2]), (0.02, s, s), mat))
            boxes.append(bar_box([xy[0], xy[1], 0], [xy[0], xy[1], h], 0.03, metal_material(rng)))
            kinds.append("marker_stand")
        kinds.append("marker")
    for _ in range(int_in(rng, dc.n_tapes)):
        from gatepose.synth.domain_textures import random_colour_u8

        L, wdt = float(rng.uniform(1.0, 15.0)), float(rng.uniform(0.03, 0.15))
        xy = rng.uniform(-half, half)
        T = se3(rpy_to_matrix([0, 0, float(rng.uniform(-np.pi, np.pi))]), [xy[0], xy[1], 0.002])
        boxes.append(_flat_box(T, (L, wdt, 0.004), Material(srgb_albedo(random_colour_u8(rng, (0, 1), (0.6, 1.0))))))
        kinds.append("tape")
    return boxes, kinds


def _truss(rng, p0, p1, width: float, mat: Material) -> list[Box]:
    """A two-chord lattice truss from p0 to p1 (world): chords + diagonals."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    L = float(np.linalg.norm(d))
    x = d / max(L, 1e-9)
    h = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    off = np.cross(h, x)
    off = off / np.linalg.norm(off) * width / 2
    th = float(rng.uniform(0.02, 0.06))
    a0, a1, b0, b1 = p0 + off, p1 + off, p0 - off, p1 - off
    out = [bar_box(a0, a1, th, mat), bar_box(b0, b1, th, mat)]
    n = int(np.clip(L / max(width, 0.2), 1, 40))
    for k in range(n):
        t0, t1 = k / n, (k + 1) / n
        out.append(bar_box(a0 + (a1 - a0) * t0, b0 + (b1 - b0) * t1, th * 0.7, mat))
    return out


def trusses_frames_banners(rng, dc, size, half) -> tuple[list[Box], list[str]]:
    boxes, kinds = [], []
    sx, sy, sz = size
    for _ in range(int_in(rng, dc.n_trusses)):
        mat = metal_material(rng)
        wdt = float(rng.uniform(0.2, 0.6))
        u = rng.random()
        if u < 0.55:  # a beam under the ceiling
            z = float(rng.uniform(0.6, 0.95)) * sz
            a, b = rng.uniform(-half, half), rng.uniform(-half, half)
            parts = _truss(rng, [a[0], a[1], z], [b[0], b[1], z], wdt, mat)
        elif u < 0.8:  # a tower
            a = rng.uniform(-half, half)
            parts = _truss(rng, [a[0], a[1], 0.0], [a[0], a[1], float(rng.uniform(2, sz))], wdt, mat)
        else:  # a truss square (a lattice, not a gate: never labelled)
            c = rng.uniform(-half, half)
            s = float(rng.uniform(1.5, 4.0)) / 2
            R = rpy_to_matrix([0, 0, float(rng.uniform(-np.pi, np.pi))])
            pts = [np.array([c[0], c[1], s + 0.2]) + R @ np.array([0, y, z]) for y, z in
                   ((-s, -s), (s, -s), (s, s), (-s, s))]
            parts = sum((_truss(rng, pts[k], pts[(k + 1) % 4], wdt, mat) for k in range(4)), [])
        boxes += parts
        kinds += ["truss"] * len(parts)
    for _ in range(int_in(rng, dc.n_frames)):  # window-like rectangles, never square
        parts = rect_frame(rng, size, half)
        boxes += parts
        kinds += ["frame"] * len(parts)
    for _ in range(int_in(rng, dc.n_banners)):
        w, h = float(rng.uniform(1.0, 6.0)), float(rng.uniform(0.5, 3.0))
        side = int(rng.integers(4))
        along = float(rng.uniform(-0.4, 0.4)) * (sx if side < 2 else sy)
        z = float(rng.uniform(h / 2, max(h / 2 + 0.1, sz - h / 2)))
        px, py, yaw = ((sx / 2 - 0.05) * (1 if side == 0 else -1), along, 0.0) if side < 2 else \
            (along, (sy / 2 - 0.05) * (1 if side == 2 else -1), np.pi / 2)
        mat = Material((0.8, 0.8, 0.8), f"banner:{int(rng.integers(10 ** 6))}", max(w, h))
        boxes.append(_flat_box(se3(rpy_to_matrix([0, 0, yaw]), [px, py, z]), (0.04, w, h), mat))
        kinds.append("banner")
    return boxes, kinds


def rect_frame(rng, size, half) -> list[Box]:
    """A rectangular frame (aspect 1.6-3, or with a cross bar) on a wall or standing."""
    from gatepose.synth.domain_textures import random_colour_u8

    w = float(rng.uniform(1.0, 4.0))
    h = w / float(rng.uniform(1.6, 3.0))
    if rng.random() < 0.5:
        w, h = h, w
    th = float(rng.uniform(0.05, 0.25))
    mat = Material(srgb_albedo(random_colour_u8(rng)))
    c = rng.uniform(-half, half)
    R = rpy_to_matrix([0, 0, float(rng.uniform(-np.pi, np.pi))])
    z0 = float(rng.uniform(0.0, max(0.1, size[2] - h - 0.5)))
    corners = [np.array([c[0], c[1], z0 + h / 2]) + R @ np.array([0, y, z]) for y, z in
               ((-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2))]
    out = [bar_box(corners[k], corners[(k + 1) % 4], th, mat) for k in range(4)]
    if rng.random() < 0.5:  # mullions
        out.append(bar_box((corners[0] + corners[1]) / 2, (corners[2] + corners[3]) / 2, th * 0.6, mat))
        out.append(bar_box((corners[0] + corners[3]) / 2, (corners[1] + corners[2]) / 2, th * 0.6, mat))
    if rng.random() < 0.4:  # bright glass (a window)
        e = float(rng.uniform(0.5, 6.0))
        pane = Box(se3(R, [c[0], c[1], z0 + h / 2]), (0.01, w, h), Material((e, e, e), emissive=True))
        out.append(pane)
    return out


def clutter_boxes(rng, dc, half, bank) -> tuple[list[Box], list[str]]:
    from gatepose.synth.materials import random_surface_material

    boxes = []
    for _ in range(int_in(rng, dc.n_clutter)):
        s = rng.uniform(0.3, 2.5, 3)
        xy = rng.uniform(-half - 1.0, half + 1.0)
        T = se3(rpy_to_matrix([0, 0, rng.uniform(-np.pi, np.pi)]), [xy[0], xy[1], s[2] / 2])
        boxes.append(Box(T, tuple(s.tolist()), random_surface_material(rng, bank)))
    return boxes, ["clutter"] * len(boxes)


def lamp_rows(rng, dc, size) -> tuple[list[Box], list[np.ndarray]]:
    """Rows of emissive light panels just under the ceiling; their centres (world)."""
    sx, sy, sz = size
    boxes, centres = [], []
    tint = np.clip(np.array([1.0, 0.95, 0.85]) * rng.uniform(0.8, 1.2, 3), 0.3, 1.5)
    for _ in range(int_in(rng, dc.lamp_rows)):
        e = log_uniform(rng, *dc.lamp_radiance)
        mat = Material(tuple((tint * e).tolist()), emissive=True)
        along_x = rng.random() < 0.5
        n = int(rng.integers(3, 12))
        pw, pl = float(rng.uniform(0.2, 1.2)), float(rng.uniform(0.2, 2.5))
        off = float(rng.uniform(-0.45, 0.45)) * (sy if along_x else sx)
        z = sz - float(rng.uniform(0.05, 0.3) * sz)
        for k in range(n):
            t = (k + 0.5) / n - 0.5
            p = np.array([t * (sx - 2), off, z]) if along_x else np.array([off, t * (sy - 2), z])
            boxes.append(Box(se3(np.eye(3), p), (pl, pw, 0.05) if along_x else (pw, pl, 0.05), mat))
            centres.append(p)
    return boxes, centres
