"""Racing-gate model: inner opening, outer frame, depth, stand and base, as 3D solids.

Gate frame (``docs/frames.md``): origin at the centre of the inner opening, x = gate
normal (the direction a drone flies through), y = left, z = up. Inner corners in the
keypoint order tl, tr, br, bl as seen by a camera in front (on the -x side, looking +x).

Solids are axis-aligned boxes in the gate frame, ``(lo (3,), hi (3,))``: four frame bars,
a stand post below the frame and a flat base. They serve both occlusion tests (ray-box
intersection) and rendering (:meth:`GateModel.mesh`). Depends on numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["GateModel", "PART_FRAME", "PART_STAND", "PART_BASE", "CORNER_NAMES", "FLIP_LR"]

PART_FRAME, PART_STAND, PART_BASE = 0, 1, 2

#: The keypoint order of the inner corners: top-left, top-right, bottom-right, bottom-left.
CORNER_NAMES = ("tl", "tr", "br", "bl")
#: Corner index permutation of a left-right mirror (tl<->tr, br<->bl): Ultralytics'
#: ``flip_idx``, and the names of a gate seen from behind.
FLIP_LR = (1, 0, 3, 2)

# Unit cube corners and its 12 triangles (outward, counter-clockwise seen from outside).
_CUBE_V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
_CUBE_F = np.array([
    [0, 1, 3], [0, 3, 2],  # x = 0
    [4, 6, 7], [4, 7, 5],  # x = 1
    [0, 4, 5], [0, 5, 1],  # y = 0
    [2, 3, 7], [2, 7, 6],  # y = 1
    [0, 2, 6], [0, 6, 4],  # z = 0
    [1, 5, 7], [1, 7, 3],  # z = 1
])


@dataclass(frozen=True)
class GateModel:
    """A square racing gate.

    Attributes:
        inner_side: side of the inner opening (m); 1.524 m (5 ft) per the thesis. The
            dataset's tools use 1.5 m for later tracks.
        outer_side: side of the outer edge of the frame (m); 2.7 m per the dataset's tools.
        depth: thickness of the frame along the gate normal x (m).
        stand_height: length of the stand from the frame's bottom edge to the floor (m).
        stand_width: square cross-section of the stand post (m).
        base_side, base_height: flat square base on the floor (m).
    """

    inner_side: float = 1.524
    outer_side: float = 2.7
    depth: float = 0.10
    stand_height: float = 0.6
    stand_width: float = 0.08
    base_side: float = 0.8
    base_height: float = 0.05

    def __post_init__(self) -> None:
        for name in ("inner_side", "outer_side", "depth", "stand_width", "base_side", "base_height"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"GateModel.{name} must be positive, got {v}")
        if not np.isfinite(self.stand_height) or self.stand_height < 0:
            raise ValueError(f"GateModel.stand_height must be >= 0, got {self.stand_height}")
        if self.outer_side <= self.inner_side:
            raise ValueError(f"outer_side ({self.outer_side}) must exceed inner_side ({self.inner_side})")

    @property
    def frame_width(self) -> float:
        """Width of one frame bar in the gate plane (m)."""
        return (self.outer_side - self.inner_side) / 2

    def inner_corners(self) -> np.ndarray:
        """Inner corners (4, 3) in the gate frame, order tl, tr, br, bl seen from the front."""
        h = self.inner_side / 2
        return np.array([[0, h, h], [0, -h, h], [0, -h, -h], [0, h, -h]], dtype=float)

    def outer_corners(self) -> np.ndarray:
        """Outer corners of the frame (4, 3) in the gate frame, same order as :meth:`inner_corners`."""
        h = self.outer_side / 2
        return np.array([[0, h, h], [0, -h, h], [0, -h, -h], [0, h, -h]], dtype=float)

    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Solid parts as axis-aligned boxes in the gate frame.

        Returns ``(boxes (M, 2, 3), part (M,))`` with ``boxes[:, 0]`` the low and
        ``boxes[:, 1]`` the high corner, and ``part`` one of PART_FRAME/STAND/BASE.
        """
        a, b, d = self.inner_side / 2, self.outer_side / 2, self.depth / 2
        bx = [
            [[-d, -b, a], [d, b, b]],     # top bar
            [[-d, -b, -b], [d, b, -a]],   # bottom bar
            [[-d, a, -a], [d, b, a]],     # left bar (+y)
            [[-d, -b, -a], [d, -a, a]],   # right bar (-y)
        ]
        part = [PART_FRAME] * 4
        if self.stand_height > 0:
            w = self.stand_width / 2
            floor = -b - self.stand_height
            bx.append([[-w, -w, floor + self.base_height], [w, w, -b]])
            part.append(PART_STAND)
            s = self.base_side / 2
            bx.append([[-s, -s, floor], [s, s, floor + self.base_height]])
            part.append(PART_BASE)
        return np.asarray(bx, dtype=float), np.asarray(part, dtype=int)

    def floor_z(self) -> float:
        """z of the floor in the gate frame (bottom of the base), for an upright gate (m)."""
        return -self.outer_side / 2 - self.stand_height

    def mesh(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Triangle mesh of the solids in the gate frame.

        Returns ``(vertices (V, 3), faces (F, 3) int, face_part (F,))``.
        """
        boxes, part = self.boxes()
        verts, faces, fpart = [], [], []
        for i, (lo, hi) in enumerate(boxes):
            verts.append(lo + _CUBE_V * (hi - lo))
            faces.append(_CUBE_F + 8 * i)
            fpart.append(np.full(len(_CUBE_F), part[i]))
        return np.concatenate(verts), np.concatenate(faces), np.concatenate(fpart)

    def ray_hits(self, origins_g: np.ndarray, dirs_g: np.ndarray, t_max: np.ndarray) -> np.ndarray:
        """Does each ray hit a solid of this gate before ``t_max``?

        Args:
            origins_g: (N, 3) ray origins in the gate frame.
            dirs_g: (N, 3) ray directions in the gate frame (any length; t is in its units).
            t_max: (N,) or scalar; hits at ``t >= t_max`` do not count.

        Returns:
            (N,) bool. Slab test against every box, vectorised.
        """
        o = np.asarray(origins_g, dtype=float)[:, None, :]
        d = np.asarray(dirs_g, dtype=float)[:, None, :]
        boxes, _ = self.boxes()
        lo, hi = boxes[None, :, 0], boxes[None, :, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1 = (lo - o) * inv
            t2 = (hi - o) * inv
        # A zero direction component: inside the slab means (-inf, inf), outside means empty.
        zero = d == 0
        inside = (o >= lo) & (o <= hi)
        tmin_ax = np.where(zero, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
        tmax_ax = np.where(zero, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
        t_enter = tmin_ax.max(axis=2)
        t_exit = tmax_ax.min(axis=2)
        t_max = np.broadcast_to(np.asarray(t_max, dtype=float), (o.shape[0],))[:, None]
        hit = (t_enter <= t_exit) & (t_exit > 1e-9) & (t_enter < t_max)
        return hit.any(axis=1)
