"""The 4-gate track both trajectories fly through, and the arena around it.

Gates stand where the ellipse and the lemniscate cross (``(+-2.86, +-1.42)`` m in the
world frame): both curves then pass through the centre of every opening. Each gate's
normal (gate x) is the bisector of the two curves' directions of travel there (they
differ by 14 deg), so each trajectory crosses its gates within 7 deg of the normal.

Height: the paths fly at z = 0.7 m (the dataset's generator). A thesis gate has a
1.524 m inner opening; with a 0.29 m frame bar (outer side 2.1 m) on a 0.1 m stand,
the opening's centre is at 1.15 m, its bottom edge at 0.39 m: the path passes 0.31 m
above the bottom bar and 1.15 m below the top bar, with the frame standing on the floor.

Arena (thesis 3.3): 24 x 9.7 x 7 m, centred on the MoCap origin, floor at z = 0; the
clutter is boxes along the walls (safety nets, tables, cases) for the renderer.

Non-square gates (an error source of the label baseline, thesis 4.6) are a per-gate
affine deformation in the gate plane: ``T_w_g @ D`` with ``D`` scaling gate y and z and
shearing them, so the true inner corners differ from the model square by a few mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from gatepose.gate import GateModel
from gatepose.geometry import se3

__all__ = ["FLIGHT_GATE_MODEL", "ArenaLayout", "TrackLayout", "default_track", "gate_deformations",
           "marker_points"]

#: Thesis gate (1.524 m opening) with a frame that fits between the floor and a 0.7 m path.
FLIGHT_GATE_MODEL = GateModel(inner_side=1.524, outer_side=2.1, depth=0.10, stand_height=0.10,
                              stand_width=0.10, base_side=0.9, base_height=0.05)


@dataclass(frozen=True)
class ArenaLayout:
    """The flight arena in the world frame (m).

    Attributes:
        size: (3,) length x, width y, height z; thesis: 24 x 9.7 x 7 m.
        clutter_boxes: (K, 2, 3) axis-aligned boxes (lo, hi) standing in the arena.
        clutter_colours: (K, 3) BGR colours in [0, 1].
        light_positions: (L, 3) ceiling light positions.
    """

    size: tuple = (24.0, 9.7, 7.0)
    clutter_boxes: np.ndarray = field(default_factory=lambda: _default_clutter()[0])
    clutter_colours: np.ndarray = field(default_factory=lambda: _default_clutter()[1])
    light_positions: np.ndarray = field(default_factory=lambda: np.array(
        [[-8.0, -2.5, 6.8], [-8.0, 2.5, 6.8], [0.0, -2.5, 6.8], [0.0, 2.5, 6.8],
         [8.0, -2.5, 6.8], [8.0, 2.5, 6.8]]))

    @property
    def lo(self) -> np.ndarray:
        """Lower corner (3,) of the arena box: (-x/2, -y/2, 0)."""
        return np.array([-self.size[0] / 2, -self.size[1] / 2, 0.0])

    @property
    def hi(self) -> np.ndarray:
        """Upper corner (3,) of the arena box: (x/2, y/2, z)."""
        return np.array([self.size[0] / 2, self.size[1] / 2, self.size[2]])


def _default_clutter() -> tuple[np.ndarray, np.ndarray]:
    """Fixed clutter along the walls (not random: the same arena in every flight)."""
    boxes = [
        # (lo, hi): safety-net posts, tables, flight cases, a pilots' booth
        [[-11.8, -4.7, 0.0], [-10.6, -2.9, 1.0]],
        [[-11.8, 2.0, 0.0], [-11.0, 4.7, 2.2]],
        [[10.4, -4.7, 0.0], [11.8, -3.3, 0.8]],
        [[10.9, 1.5, 0.0], [11.8, 4.7, 1.6]],
        [[-6.0, 4.1, 0.0], [-3.5, 4.8, 0.75]],
        [[3.0, 4.2, 0.0], [5.5, 4.8, 1.2]],
        [[-2.0, -4.8, 0.0], [1.5, -4.1, 0.9]],
        [[6.5, -4.8, 0.0], [7.3, -4.0, 2.5]],
        [[-8.5, -4.8, 0.0], [-7.7, -4.0, 2.5]],
        [[-0.3, 4.5, 0.0], [0.3, 4.8, 3.0]],
    ]
    colours = [
        [0.25, 0.25, 0.3], [0.5, 0.45, 0.4], [0.2, 0.3, 0.55], [0.35, 0.35, 0.35],
        [0.6, 0.6, 0.62], [0.15, 0.15, 0.2], [0.45, 0.5, 0.3], [0.1, 0.1, 0.1],
        [0.1, 0.1, 0.1], [0.7, 0.7, 0.7],
    ]
    return np.asarray(boxes, dtype=float), np.asarray(colours, dtype=float)


@dataclass(frozen=True)
class TrackLayout:
    """Gates of the track (true poses, world frame) and the arena.

    Attributes:
        gate_model: the gates' geometry (all gates identical).
        T_w_g: (G, 4, 4) true rigid gate poses (origin at the opening's centre,
            x = normal along the direction of travel, z up).
        gate_ids: (G,) MoCap gate numbers (the ``i`` of ``gate{i}_*`` columns), 1-based.
        arena: the arena.
    """

    gate_model: GateModel
    T_w_g: np.ndarray
    gate_ids: np.ndarray
    arena: ArenaLayout

    @property
    def n_gates(self) -> int:
        return int(self.T_w_g.shape[0])


def _crossings() -> list[tuple[np.ndarray, np.ndarray]]:
    """The 4 crossings of ellipse and lemniscate near (+-2.86, +-1.42): (xy (2,), normal (2,))."""
    from gatepose.synth.trajectories import _curve  # local: same parametrisation

    u = np.linspace(0, 2 * np.pi, 200001)
    p, d1, _ = _curve("lemniscate", u, (0, 0, 0))
    f = (p[:, 0] / 9.0) ** 2 + (p[:, 1] / 1.5) ** 2 - 1
    idx = np.where(np.diff(np.sign(f)) != 0)[0]
    out = []
    for i in idx:
        w = f[i] / (f[i] - f[i + 1])
        xy = (1 - w) * p[i, :2] + w * p[i + 1, :2]
        if abs(abs(xy[0]) - 2.86) > 0.3:
            continue  # keep the inner four crossings
        tl = d1[i, :2] / np.linalg.norm(d1[i, :2])
        th = np.arctan2(xy[1] / 1.5, xy[0] / 9.0)
        te = np.array([-9.0 * np.sin(th), 1.5 * np.cos(th)])
        te /= np.linalg.norm(te)
        if np.dot(tl, te) < 0:
            tl = -tl
        n = tl + te
        out.append((xy, n / np.linalg.norm(n)))
    return out


@lru_cache(maxsize=4)
def _default_gate_poses(centre_height: float) -> np.ndarray:
    poses = []
    cr = _crossings()
    # order: start at (+x, +y) and follow the ellipse counter-clockwise
    cr.sort(key=lambda c: np.mod(np.arctan2(c[0][1] / 1.5, c[0][0] / 9.0), 2 * np.pi))
    for xy, n in cr:
        x = np.array([n[0], n[1], 0.0])
        z = np.array([0.0, 0.0, 1.0])
        R = np.stack([x, np.cross(z, x), z], axis=1)
        poses.append(se3(R, np.array([xy[0], xy[1], centre_height])))
    return np.asarray(poses)


def default_track(gate_model: GateModel = FLIGHT_GATE_MODEL) -> TrackLayout:
    """The shared 4-gate layout: gates upright on the floor at the curves' crossings."""
    centre_height = -gate_model.floor_z()  # the base stands on the floor (z = 0)
    T = _default_gate_poses(float(centre_height)).copy()
    return TrackLayout(gate_model, T, np.arange(1, len(T) + 1), ArenaLayout())


def gate_deformations(rng: np.random.Generator, n_gates: int, sigma_m: float, side: float) -> np.ndarray:
    """Per-gate in-plane affine deformations ``D`` (G, 4, 4) in the gate frame.

    Gate y and z are scaled by ``1 + e`` and sheared, with ``e`` and the shear drawn so
    that each inner corner moves by about ``sigma_m`` (m, RMS) from the perfect square of
    side ``side``; the true corners are ``T_w_g @ D @ corner``. ``sigma_m = 0`` gives identities.
    """
    D = np.tile(np.eye(4), (n_gates, 1, 1))
    if sigma_m <= 0:
        return D
    rel = sigma_m / (side / 2)  # relative corner displacement
    for g in range(n_gates):
        sy, sz, sh = rng.normal(0.0, rel / np.sqrt(2), 3)
        D[g, 1, 1] = 1 + sy
        D[g, 2, 2] = 1 + sz
        D[g, 1, 2] = sh
    return D


def marker_points(gate_model: GateModel) -> np.ndarray:
    """The 4 MoCap markers (4, 3) of a gate in its frame: mid-bar at the frame corners.

    Symmetric about the opening's centre (their mean is the gate origin) and in the gate
    plane (their smallest singular vector is the normal), as the dataset's tools assume.
    """
    r = (gate_model.inner_side + gate_model.outer_side) / 4
    return np.array([[0, r, r], [0, -r, r], [0, -r, -r], [0, r, -r]], dtype=float)
