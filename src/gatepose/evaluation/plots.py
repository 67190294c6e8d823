"""Figures of the map evaluation: top-down map vs MoCap (thesis Figure 4.5) and detection overlays.

matplotlib (Agg backend, no display) and OpenCV are imported inside the functions.
All writes are atomic (temp file in the same folder, then ``os.replace``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gatepose.atomic import atomic_write_bytes

__all__ = ["plot_map_top_down", "draw_detections", "image_strip"]


def _gate_segment(T_w_g: np.ndarray, side: float) -> np.ndarray:
    """End points (2, 2) in x-y of the gate's opening seen from above (along its y axis)."""
    c = T_w_g[:3, 3]
    y = T_w_g[:3, 1]
    return np.stack([c + y * side / 2, c - y * side / 2])[:, :2]


def plot_map_top_down(path: str | Path, T_w_g_true: np.ndarray, maps: dict, trajectory_w: np.ndarray | None = None,
                      title: str = "", gate_side: float = 1.524) -> Path:
    """Top-down (x-y) plot: MoCap gates (green), each estimated map (blue, orange, ...), trajectory.

    Args:
        path: PNG to write.
        T_w_g_true: (G, 4, 4) MoCap gates (NaN rows skipped).
        maps: ``{label: (M, 4, 4) estimated gates}``.
        trajectory_w: (N, 3) drone positions (NaN rows skipped); its first point is marked.
        gate_side: drawn width of the opening (m).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import io

    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    if trajectory_w is not None and len(trajectory_w):
        tr = np.asarray(trajectory_w, float)
        tr = tr[np.all(np.isfinite(tr), axis=1)]
        if len(tr):
            ax.plot(tr[:, 0], tr[:, 1], color="0.7", lw=0.8, label="trajectory", zorder=1)
            ax.plot(tr[0, 0], tr[0, 1], "k^", ms=7, label="start", zorder=4)

    def draw(Ts, color, label, lw, ls="-"):
        first = True
        for T in np.asarray(Ts, float).reshape(-1, 4, 4):
            if not np.all(np.isfinite(T)):
                continue
            seg = _gate_segment(T, gate_side)
            ax.plot(seg[:, 0], seg[:, 1], color=color, lw=lw, ls=ls, label=label if first else None, zorder=3)
            c, n = T[:2, 3], T[:2, 0]
            ax.arrow(c[0], c[1], 0.6 * n[0], 0.6 * n[1], color=color, width=0.02, head_width=0.18,
                     length_includes_head=True, zorder=3)
            first = False

    draw(T_w_g_true, "tab:green", "MoCap gates", 4)
    colors = ["tab:blue", "tab:orange", "tab:red", "tab:purple"]
    for k, (label, Ts) in enumerate(maps.items()):
        draw(Ts, colors[k % len(colors)], label, 2, "-" if k == 0 else "--")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=7)
    if title:
        ax.set_title(title, fontsize=9)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def draw_detections(image_bgr: np.ndarray, detections: Sequence, poses: Sequence | None = None,
                    text: str = "") -> np.ndarray:
    """A copy of ``image_bgr`` (H, W, 3) with boxes, corners (tl red, tr green, br blue, bl yellow)
    and each pose's distance (green) or rejection reason (red)."""
    import cv2

    img = np.ascontiguousarray(image_bgr.copy())
    colors = [(0, 0, 255), (0, 255, 0), (255, 0, 0), (0, 255, 255)]
    for k, d in enumerate(detections):
        x1, y1, x2, y2 = (int(round(v)) for v in d.box_xyxy)
        cv2.rectangle(img, (x1, y1), (x2, y2), (255, 255, 255), 1)
        pts = np.round(np.nan_to_num(d.corners_px)).astype(int)
        vis = np.asarray(d.corner_conf) >= 0.5  # corners not visible carry no position (labels: 0, 0)
        if vis.all():
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], True, (200, 200, 200), 1)
        for j in range(4):
            if vis[j]:
                cv2.circle(img, tuple(int(v) for v in pts[j]), 3, colors[j], -1)
        if poses is not None and k < len(poses):
            p = poses[k]
            label = f"{p.distance_m:.1f} m" if p.ok else p.reason
            cv2.putText(img, label, (x1, max(12, y1 - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (0, 255, 0) if p.ok else (0, 0, 255), 1, cv2.LINE_AA)
    if text:
        cv2.putText(img, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def image_strip(images: Sequence[np.ndarray], cols: int = 4, scale: float = 0.5) -> np.ndarray:
    """Tile images (each (H, W, 3), same size) into one grid image, each scaled by ``scale``."""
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
    return out
