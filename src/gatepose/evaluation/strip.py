"""Which frames the detection strip (``detections.jpg``) shows: frames with MoCap gates
in view, half of them spread over the flight and half the hardest ones (gates in view
that no accepted pose found, then the largest pose error against MoCap).

Frame quantities (:func:`frame_info`): a MoCap gate is *in view* when it is in front of
the camera within :data:`MAX_VIEW_M`, all four inner corners project into the image and
its centre is not behind a nearer gate's frame; an accepted pose *finds* it when its gate centre (``T_w_c @
T_c_g``) lies within :data:`FOUND_M` of the MoCap centre, and its error is that distance.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["StripFrame", "frame_info", "pick_strip_frames", "MAX_VIEW_M", "FOUND_M"]

MAX_VIEW_M = 12.0
FOUND_M = 1.0


@dataclass
class StripFrame:
    """One processed frame: its row, detections, poses and how hard it was.

    ``truth_px``: the (4, 2) pixel openings of the MoCap gates in view (for the overlay).
    """

    row: int
    detections: list
    poses: list
    n_visible: int = 0
    n_missed: int = 0
    worst_cm: float = 0.0
    truth_px: list = field(default_factory=list)
    hard: bool = False

    def caption(self) -> str:
        worst = f", worst {self.worst_cm:.0f} cm" if self.n_visible > self.n_missed else ""
        return (f"{'HARD ' if self.hard else ''}#{self.row}: {self.n_visible} in view, "
                f"{self.n_missed} missed{worst}")


def _in_view(camera, gate_model, T_c_w: np.ndarray, T_w_g_true: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """``(gate index, inner corners (4, 2) px)`` of the MoCap gates in view (module
    docstring), nearest first; a gate whose centre hides behind a nearer gate's frame is not."""
    import cv2

    seen = []
    for j, T_w_g in enumerate(np.asarray(T_w_g_true, float).reshape(-1, 4, 4)):
        if not np.all(np.isfinite(T_w_g)):
            continue
        T_c_g = T_c_w @ T_w_g
        if not 0.0 < T_c_g[2, 3] < MAX_VIEW_M:
            continue
        px, ok = camera.project(gate_model.inner_corners() @ T_c_g[:3, :3].T + T_c_g[:3, 3])
        outer, _ = camera.project(gate_model.outer_corners() @ T_c_g[:3, :3].T + T_c_g[:3, 3],
                                  require_in_image=False)
        if ok.all():
            seen.append((T_c_g[2, 3], j, px, outer))
    seen.sort(key=lambda s: s[0])
    out = []
    for k, (_, j, px, _) in enumerate(seen):
        c = tuple(float(v) for v in px.mean(0))
        behind = any(np.all(np.isfinite(o)) and cv2.pointPolygonTest(o.astype(np.float32), c, False) >= 0
                     for _, _, _, o in seen[:k])
        if not behind:
            out.append((j, px))
    return out


def frame_info(frame: StripFrame, camera, gate_model, T_w_c: np.ndarray, T_w_g_true: np.ndarray) -> StripFrame:
    """Fill ``frame``'s visibility, misses, worst error and ``truth_px`` (module docstring)."""
    T_true = np.asarray(T_w_g_true, float).reshape(-1, 4, 4)
    centres = np.array([(T_w_c @ p.T_c_g)[:3, 3] for p in frame.poses if p.ok]).reshape(-1, 3)
    errs = []
    for j, px in _in_view(camera, gate_model, np.linalg.inv(T_w_c), T_true):
        frame.n_visible += 1
        frame.truth_px.append(px)
        d = np.linalg.norm(centres - T_true[j, :3, 3], axis=1) if len(centres) else np.zeros(0)
        if len(d) and d.min() < FOUND_M:
            errs.append(float(d.min()) * 100)
        else:
            frame.n_missed += 1
    frame.worst_cm = max(errs) if errs else 0.0
    return frame


def pick_strip_frames(frames: list[StripFrame], n: int) -> list[StripFrame]:
    """Up to ``n`` frames with a gate in view (else with a detection, else any), in flight
    order: the ``n // 2`` hardest (most missed, then worst error; marked ``hard``) and the
    rest spread evenly over the flight. Hard frames lie more than 1/(4 n) of the flight apart."""
    showing = [f for f in frames if f.n_visible > 0] or [f for f in frames if f.detections] or list(frames)
    if n <= 0 or not showing:
        return []
    by_hardness = sorted(showing, key=lambda f: (f.n_missed, f.worst_cm), reverse=True)
    # hard frames apart from each other: neighbouring frames of one moment look alike
    gap = (showing[-1].row - showing[0].row) / max(4 * n, 1)
    hard: list[StripFrame] = []
    for f in by_hardness:
        if len(hard) == n // 2:
            break
        if (f.n_missed > 0 or f.worst_cm > 0) and all(abs(f.row - h.row) > gap for h in hard):
            hard.append(f)
    for f in hard:
        f.hard = True
    rest = [f for f in showing if not f.hard]
    k = min(n - len(hard), len(rest))
    spread = [rest[i] for i in np.linspace(0, len(rest) - 1, k).round().astype(int)] if k > 0 else []
    return sorted({id(f): f for f in hard + spread}.values(), key=lambda f: f.row)
