"""Figures of the map evaluation: the map vs MoCap (thesis Figure 4.5, with a side view)
and the detection overlays of ``detections.jpg``.

matplotlib (Agg backend, no display) and OpenCV are imported inside the functions.
All writes are atomic (:mod:`gatepose.atomic`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gatepose.atomic import atomic_write_bytes

__all__ = ["MapPlot", "plot_map", "draw_detections", "image_strip", "strip_legend", "CORNER_COLORS_BGR"]

#: Corner dot colours (BGR) in tl, tr, br, bl order: red, green, blue, yellow.
CORNER_COLORS_BGR = ((0, 0, 255), (0, 255, 0), (255, 0, 0), (0, 255, 255))
_TRUTH_BGR = (255, 255, 0)  # cyan: the MoCap gate projected into the image
_MAP_COLORS = ("tab:blue", "tab:orange", "tab:red", "tab:purple")
_MARGIN_M = 2.0  # around the MoCap gates and the trajectory (room for the gate captions)


@dataclass(frozen=True)
class MapPlot:
    """What :func:`plot_map` draws.

    Attributes:
        T_w_g_true: (G, 4, 4) MoCap gates (NaN rows skipped).
        maps: ``{label: (M, 4, 4) estimated gates}`` (e.g. ``{"track mapper": ...}``).
        gate_ids: (G,) the MoCap gates' ids (default 0..G-1), printed beside each gate.
        errors: ``{label: {gate_id: (dt_cm, dr_deg)}}``: each map's final error per gate,
            printed under the gate's name (a gate a map misses prints ``missed``).
        spurious: ``{label: [index into maps[label]]}``: the map gates that match no MoCap
            gate; those outside the view are listed beside it, not drawn.
        trajectory_w: (N, 3) drone positions (NaN rows skipped); its first point is marked.
        title: figure title.
        gate_side: drawn width of the opening (m).
    """

    T_w_g_true: np.ndarray
    maps: dict
    gate_ids: Sequence[int] | None = None
    errors: dict = field(default_factory=dict)
    spurious: dict = field(default_factory=dict)
    trajectory_w: np.ndarray | None = None
    title: str = ""
    gate_side: float = 1.524


def _finite(Ts) -> np.ndarray:
    Ts = np.asarray(Ts, float).reshape(-1, 4, 4)
    return Ts[np.all(np.isfinite(Ts), axis=(1, 2))]


def _opening_w(T_w_g: np.ndarray, side: float) -> np.ndarray:
    """The gate opening's corners (5, 3) in the world, closed (tl, tr, br, bl, tl)."""
    h = side / 2
    c = np.array([[0, h, h], [0, -h, h], [0, -h, -h], [0, h, -h], [0, h, h]], float)
    return c @ T_w_g[:3, :3].T + T_w_g[:3, 3]


def _view_box(plot: MapPlot) -> np.ndarray:
    """``[[xmin, ymin, zmin], [xmax, ymax, zmax]]``: the MoCap gates and the trajectory
    with a margin (the map's gates do not stretch it; spurious ones are listed instead)."""
    pts = [np.concatenate([_opening_w(T, plot.gate_side) for T in _finite(plot.T_w_g_true)])
           if len(_finite(plot.T_w_g_true)) else np.zeros((0, 3))]
    if plot.trajectory_w is not None:
        tr = np.asarray(plot.trajectory_w, float).reshape(-1, 3)
        pts.append(tr[np.all(np.isfinite(tr), axis=1)])
    pts = np.concatenate(pts) if any(len(p) for p in pts) else np.zeros((1, 3))
    lo, hi = pts.min(0) - _MARGIN_M, pts.max(0) + _MARGIN_M
    # heights: the floor and a drone's height in view, a small margin (no captions there)
    lo[2], hi[2] = min(pts[:, 2].min() - 0.4, -0.2), max(pts[:, 2].max() + 0.6, 3.0)
    return np.stack([lo, hi])


def _draw_gates(ax_top, ax_side, Ts: np.ndarray, side: float, style: dict) -> None:
    """Gate openings seen from above (x-y) and from the side (x-z), normal arrows on top."""
    for k, T in enumerate(Ts):
        o = _opening_w(T, side)
        label = style.get("label") if k == 0 else None
        ax_top.plot(o[:, 0], o[:, 1], color=style["color"], lw=style["lw"], ls=style["ls"], label=label, zorder=3)
        ax_side.plot(o[:, 0], o[:, 2], color=style["color"], lw=style["lw"] * 0.7, ls=style["ls"], zorder=3)
        c, n = T[:2, 3], T[:2, 0]
        ax_top.arrow(c[0], c[1], 0.6 * n[0], 0.6 * n[1], color=style["color"], width=0.02, head_width=0.18,
                     length_includes_head=True, zorder=3)


def _gate_captions(ax, plot: MapPlot, box: np.ndarray) -> None:
    """``gate N`` and each map's final error beside every MoCap gate (top view)."""
    T_true = np.asarray(plot.T_w_g_true, float).reshape(-1, 4, 4)
    ids = list(plot.gate_ids) if plot.gate_ids is not None else list(range(len(T_true)))
    centre = np.nanmean(T_true[:, :2, 3], axis=0) if len(T_true) else np.zeros(2)
    for gid, T in zip(ids, T_true):
        if not np.all(np.isfinite(T)):
            continue
        c = T[:2, 3]
        out = c - centre
        out = out / max(np.linalg.norm(out), 1e-9)
        lines = [f"gate {gid}"]
        for label in plot.maps:
            err = plot.errors.get(label, {}).get(gid)
            name = label.replace(" mapper", "")
            lines.append(f"{name}: missed" if err is None or not np.isfinite(err[0])
                         else f"{name}: {err[0]:.0f} cm, {err[1]:.1f}°")
        # away from the track's centre, in points: clear of the gate whatever the scale
        ax.annotate("\n".join(lines), c, xytext=(out[0] * 55, out[1] * 48), textcoords="offset points",
                    fontsize=8, ha="center", va="center", zorder=5,
                    arrowprops=dict(arrowstyle="-", color="0.5", lw=0.6, shrinkA=0, shrinkB=4),
                    bbox=dict(boxstyle="round,pad=0.25", fc="white", ec="0.6", alpha=0.9))


def plot_map(path: str | Path, plot: MapPlot) -> Path:
    """Top view (x-y) and side view (x-z) of the MoCap gates (green), each estimated map
    (blue, orange, ...) and the trajectory, axes fitted to the track; every gate named
    with each map's final error; spurious map gates outside the view listed, not drawn."""
    import io

    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    box = _view_box(plot)
    span = np.maximum(box[1] - box[0], 1.0)
    width_in = 6.4  # both views at one scale: heights follow the track's extent
    h_top, h_side = width_in * span[1] / span[0], width_in * span[2] / span[0]
    fig = plt.figure(figsize=(width_in + 3.2, h_top + h_side + 1.6), dpi=110)
    gs = fig.add_gridspec(2, 1, height_ratios=[h_top, h_side], hspace=0.25)
    ax, ax_s = fig.add_subplot(gs[0]), fig.add_subplot(gs[1])
    if plot.trajectory_w is not None and len(plot.trajectory_w):
        tr = np.asarray(plot.trajectory_w, float).reshape(-1, 3)
        tr = tr[np.all(np.isfinite(tr), axis=1)]
        if len(tr):
            for a, j in ((ax, 1), (ax_s, 2)):
                a.plot(tr[:, 0], tr[:, j], color="0.65", lw=0.8, label="trajectory" if a is ax else None, zorder=1)
                a.plot(tr[0, 0], tr[0, j], "k^", ms=7, label="start" if a is ax else None, zorder=4)
    _draw_gates(ax, ax_s, _finite(plot.T_w_g_true), plot.gate_side,
                {"color": "tab:green", "lw": 4, "ls": "-", "label": "MoCap gates"})
    notes = []
    for k, (label, Ts) in enumerate(plot.maps.items()):
        Ts = np.asarray(Ts, float).reshape(-1, 4, 4)
        spur = list(plot.spurious.get(label, ()))
        inside = [i for i in range(len(Ts)) if np.all(np.isfinite(Ts[i]))
                  and np.all((Ts[i, :3, 3] >= box[0]) & (Ts[i, :3, 3] <= box[1]))]
        outside = [i for i in spur if i not in inside]
        _draw_gates(ax, ax_s, Ts[inside], plot.gate_side,
                    {"color": _MAP_COLORS[k % len(_MAP_COLORS)], "lw": 2, "ls": "-" if k == 0 else "--",
                     "label": f"{label} ({len(Ts)} gates, {len(spur)} spurious)"})
        for i in outside:
            x, y, z = Ts[i, :3, 3]
            notes.append(f"{label.replace(' mapper', '')}: ({x:.1f}, {y:.1f}, {z:.1f})")
    _gate_captions(ax, plot, box)
    ax.set_xlim(box[0, 0], box[1, 0])
    ax_s.set_xlim(box[0, 0], box[1, 0])
    ax.set_ylim(box[0, 1], box[1, 1])
    ax_s.set_ylim(box[0, 2], box[1, 2])
    for a, ylabel, name in ((ax, "y (m)", "top view"), (ax_s, "z (m)", "side view (from -y)")):
        a.set_aspect("equal")
        a.set_ylabel(ylabel, fontsize=10)
        a.grid(True, lw=0.3)
        a.set_title(name, fontsize=9, loc="left")
        a.tick_params(labelsize=9)
    ax_s.set_xlabel("x (m)", fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0)
    if notes:
        more = [f"... and {len(notes) - 8} more"] if len(notes) > 8 else []
        ax.text(1.02, 0.0, "spurious gates outside the view,\nx y z (m):\n" + "\n".join(notes[:8] + more),
                transform=ax.transAxes, fontsize=7.5, va="top", ha="left")
    if plot.title:
        fig.suptitle(plot.title, fontsize=11)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def _text(img: np.ndarray, text: str, org: tuple[int, int], color, scale: float = 0.6) -> None:
    """``text`` at ``org`` (bottom-left) on a dark box, legible after the strip's downscale."""
    import cv2

    font, th = cv2.FONT_HERSHEY_SIMPLEX, 2 if scale >= 0.6 else 1
    (w, h), base = cv2.getTextSize(text, font, scale, th)
    x, y = org
    x = int(np.clip(x, 0, max(0, img.shape[1] - w - 4)))
    y = int(np.clip(y, h + 4, img.shape[0] - base - 2))
    cv2.rectangle(img, (x - 2, y - h - 4), (x + w + 2, y + base + 1), (0, 0, 0), -1)
    cv2.putText(img, text, (x, y), font, scale, color, th, cv2.LINE_AA)


def draw_detections(image_bgr: np.ndarray, detections: Sequence, poses: Sequence | None = None,
                    text: str = "", truth_px: Sequence[np.ndarray] = ()) -> np.ndarray:
    """A copy of ``image_bgr`` (H, W, 3) with each detection's box (white), corners
    (:data:`CORNER_COLORS_BGR`, tl tr br bl), its pose's distance (green) or rejection
    reason (red), the MoCap gates' openings ``truth_px`` (each (4, 2) px, cyan) and a caption."""
    import cv2

    img = np.ascontiguousarray(image_bgr.copy())
    for q in truth_px:
        q = np.asarray(q, float)
        if np.all(np.isfinite(q)):
            cv2.polylines(img, [np.round(q).astype(np.int32).reshape(-1, 1, 2)], True, _TRUTH_BGR, 1, cv2.LINE_AA)
    for k, d in enumerate(detections):
        x1, y1, x2, y2 = (int(round(v)) for v in d.box_xyxy)
        cv2.rectangle(img, (x1, y1), (x2, y2), (255, 255, 255), 1)
        pts = np.round(np.nan_to_num(d.corners_px)).astype(int)
        vis = np.asarray(d.corner_conf) >= 0.5  # corners not visible carry no position (labels: 0, 0)
        if vis.all():
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], True, (200, 200, 200), 1)
        for j in range(4):
            if vis[j]:
                cv2.circle(img, tuple(int(v) for v in pts[j]), 5, CORNER_COLORS_BGR[j], -1, cv2.LINE_AA)
        if poses is not None and k < len(poses):
            p = poses[k]
            _text(img, f"{p.distance_m:.1f} m" if p.ok else p.reason, (x1, y1 - 6),
                  (0, 255, 0) if p.ok else (0, 0, 255))
    if text:
        _text(img, text, (6, 26), (255, 255, 255), 0.7)
    return img


def strip_legend(width: int, height: int = 40) -> np.ndarray:
    """A (height, width, 3) band explaining the overlay colours of :func:`draw_detections`."""
    import cv2

    band = np.full((height, width, 3), 32, np.uint8)
    y, x = height // 2 + 6, 10
    items = [("tl", CORNER_COLORS_BGR[0]), ("tr", CORNER_COLORS_BGR[1]), ("br", CORNER_COLORS_BGR[2]),
             ("bl", CORNER_COLORS_BGR[3])]
    font = cv2.FONT_HERSHEY_SIMPLEX
    for name, col in items:
        cv2.circle(band, (x + 7, y - 6), 7, col, -1, cv2.LINE_AA)
        cv2.putText(band, name, (x + 18, y), font, 0.6, (230, 230, 230), 1, cv2.LINE_AA)
        x += 62
    for sample, text, col in (("[ ]", "detection box", (255, 255, 255)), ("[ ]", "MoCap gate", _TRUTH_BGR),
                              ("2.3 m", "pose accepted", (0, 255, 0)), ("reason", "pose rejected", (0, 0, 255))):
        cv2.putText(band, sample, (x, y), font, 0.6, col, 2, cv2.LINE_AA)
        x += cv2.getTextSize(sample, font, 0.6, 2)[0][0] + 6
        cv2.putText(band, text, (x, y), font, 0.6, (230, 230, 230), 1, cv2.LINE_AA)
        x += cv2.getTextSize(text, font, 0.6, 1)[0][0] + 22
    return band


def image_strip(images: Sequence[np.ndarray], cols: int = 4, scale: float = 0.5, legend: bool = False) -> np.ndarray:
    """Tile images (each (H, W, 3), same size) into one grid image, each scaled by ``scale``;
    ``legend``: :func:`strip_legend` below it."""
    import cv2

    if not images:
        return np.zeros((8, 8, 3), np.uint8)
    small = [cv2.resize(im, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) for im in images]
    h, w = small[0].shape[:2]
    rows = int(np.ceil(len(small) / cols))
    cols = min(cols, len(small))
    out = np.zeros((rows * h, cols * w, 3), np.uint8)
    for k, im in enumerate(small):
        r, c = divmod(k, cols)
        out[r * h:(r + 1) * h, c * w:(c + 1) * w] = im[:h, :w]
    return np.concatenate([out, strip_legend(out.shape[1])]) if legend else out
