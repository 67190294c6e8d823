"""Triangle soups of the scene's solids (gates, boxes, the arena), tessellated so that
per-vertex lighting follows point lights, and their box-projection texture coordinates."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from gatepose.gate import GateModel

# Unit cube: 12 triangles, outward counter-clockwise, each with its face's 4 corners.
_CUBE_V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
_CUBE_F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                    [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])


def _soup(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangle soup (T*3, 3) and flat normals (T*3, 3) of a mesh."""
    tri = verts[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return tri.reshape(-1, 3), np.repeat(n, 3, axis=0)


@lru_cache(maxsize=512)
def _unit_grid(nb: int, nc: int) -> np.ndarray:
    """Triangles (nb * nc * 6, 2) of an nb x nc grid of the unit square."""
    gb, gc = np.linspace(0, 1, nb + 1), np.linspace(0, 1, nc + 1)
    B0, C0 = np.meshgrid(gb[:-1], gc[:-1], indexing="ij")
    B1, C1 = np.meshgrid(gb[1:], gc[1:], indexing="ij")
    quad = np.stack([np.stack([B0, C0], -1), np.stack([B1, C0], -1),
                     np.stack([B1, C1], -1), np.stack([B0, C1], -1)], axis=2).reshape(-1, 4, 2)
    out = quad[:, [0, 1, 2, 0, 2, 3]].reshape(-1, 2)
    out.setflags(write=False)
    return out


def _tess_box(lo, hi, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Triangle soup (N, 3) and normals (N, 3) of a box whose faces are cut into a grid of
    cells no larger than ``cell`` (m), so per-vertex lighting follows point lights."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    size = hi - lo
    pos, nrm = [], []
    for ax in range(3):
        b, c = [i for i in range(3) if i != ax]
        unit = _unit_grid(max(1, int(np.ceil(size[b] / cell))), max(1, int(np.ceil(size[c] / cell))))
        for side, val in ((-1.0, lo[ax]), (1.0, hi[ax])):
            p = np.empty((len(unit), 3))
            p[:, ax] = val
            p[:, b] = lo[b] + unit[:, 0] * size[b]
            p[:, c] = lo[c] + unit[:, 1] * size[c]
            n = np.zeros((len(unit), 3))
            n[:, ax] = side
            pos.append(p)
            nrm.append(n)
    return np.concatenate(pos), np.concatenate(nrm)


@lru_cache(maxsize=512)
def _gate_soup(model: GateModel, cell: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The solids of :meth:`GateModel.boxes` (the boxes :meth:`GateModel.mesh` is made
    of), tessellated: positions (N, 3), normals (N, 3) in the gate frame, part (N,)."""
    boxes, part = model.boxes()
    pos, nrm, prt = [], [], []
    for (lo, hi), k in zip(boxes, part):
        p, n = _tess_box(lo, hi, cell)
        pos.append(p)
        nrm.append(n)
        prt.append(np.full(len(p), k))
    return np.concatenate(pos), np.concatenate(nrm), np.concatenate(prt)


@lru_cache(maxsize=256)
def _box_soup(size_xyz: tuple, cell: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(size_xyz, float)
    return _tess_box(-s / 2, s / 2, cell)


@lru_cache(maxsize=16)
def _arena_soup(size_xyz: tuple, cell: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    sx, sy, sz = size_xyz
    return _tess_box((-sx / 2, -sy / 2, 0.0), (sx / 2, sy / 2, sz), cell)


def _planar_uv(pos_local: np.ndarray, nrm_local: np.ndarray, scale: float) -> np.ndarray:
    """Box-projection UVs (N, 2): the two coordinates across each face's dominant axis."""
    ax = np.argmax(np.abs(nrm_local), axis=1)
    u = np.where(ax == 0, pos_local[:, 1], pos_local[:, 0])
    v = np.where(ax == 2, pos_local[:, 1], pos_local[:, 2])
    return np.stack([u, v], axis=1) / scale
