"""The thesis' track mapper: Algorithms 1 and 2 (thesis 4.6), reproduced as published.

Algorithm 1 (per image)::

    map, map_hits <- map_refinement(map, map_hits, thr)        # before each image
    camera_world <- state_estimate()
    for each detection with 4 visible corners:
        gate_camera <- PnP(kpts)
        gate_world  <- gate_camera x camera_world
        match <- closest_gate(map, gate_world, thr)
        if match: map[match] <- alpha * map[match] + (1 - alpha) * gate_world; hits[match]++
        else:     map.append(gate_world); hits.append(1)

Algorithm 2 (``map_refinement``, requires N >= 2)::

    for i <- 1 to N - 2:
        match <- closest_gate(map[i + 1:], map[i], thr)
        if match:
            match <- match + i + 1
            w_i, w_m <- hits[i] / total, hits[match] / total      (total = hits[i] + hits[match])
            map[i] <- w_i * map[i] + w_m * map[match]; hits[i] += hits[match]
            map.remove(match); hits.remove(match)

Where the printed algorithms are ambiguous, and what this implementation does:

1. **gate_world = gate_camera x camera_world.** Read literally as ``T_c_g @ T_w_c`` it
   is not a valid composition; the only meaningful product is
   ``T_w_g = T_w_c @ T_c_g`` (camera pose in the world times gate pose in the camera).
2. **closest_gate** is the nearest map gate by *translation* distance (Euclidean, m),
   a match only when that distance is strictly below ``thr``; it returns the index or
   "no match". ``if match`` means "a match was found": index 0 counts (in Python,
   ``if match`` on index 0 would be false, an evident slip).
3. **Refinement loop bounds.** ``match + i + 1`` only works with 0-based indices
   (``map[i + 1:]`` starts at index ``i + 1``), yet ``for i <- 1 to N - 2`` reads as
   1-based and, taken literally in either base, never lets the last pair be
   compared (1-based: i = N - 1 is skipped; 0-based: i = 0 is skipped). We take the
   intent, every gate against all later ones: 0-based ``i = 0 .. len(map) - 2``.
   ``refinement_bounds="literal"`` instead takes the print as 1-based pseudo-code,
   i.e. 0-based ``i = 0 .. N - 3`` with N read at the start: the last pair
   ``(N - 2, N - 1)`` is never compared (so with N = 2 nothing is ever merged).
4. **Index shifts after a removal.** ``N`` is read when the loop starts in the print;
   after a removal the list is shorter. We re-evaluate the length every iteration
   (a ``while`` loop), so indices never run past the end. The removed gate is always
   after ``i`` (``match > i``), so ``i`` itself does not shift; the merged gate ``i`` is
   not compared again in the same pass (the print moves on to ``i + 1``); a later pass
   (before the next image) catches a remaining close pair.
5. **Matrix averaging** is element-wise on the 4x4 matrices, as published (both in the
   update with ``alpha`` and in the merge). The averaged 3x3 block is in general not
   a rotation (and degenerates for a gate seen from both sides, whose PnP poses differ
   by the 180 deg flip). The internal state (:attr:`PaperMapper.matrices`) keeps the
   raw matrices so the algorithm runs exactly as printed; :attr:`PaperMapper.gates`
   reports the nearest rotation (SVD) with the unchanged translation, so that
   rotation errors can be measured at all. Translations are unaffected.
6. **alpha** weighs the *old* map entry (0.7), as printed.
7. Refinement runs before every image, also when the image has no detection and
   also for N < 2 (then it does nothing, the printed "Require N >= 2").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gatepose.containers import GatePose, MapGate
from gatepose.errors import ConfigError
from gatepose.geometry import project_to_so3
from gatepose.mapping.base import Mapper, world_gate_poses

__all__ = ["PaperMapper", "PaperMapperConfig", "closest_gate"]


def closest_gate(map_T: Sequence[np.ndarray], T: np.ndarray, thr: float) -> int | None:
    """Index of the map matrix (each (4, 4)) whose translation is nearest to ``T``'s, if < ``thr`` m."""
    if len(map_T) == 0:
        return None
    d = np.linalg.norm(np.asarray(map_T)[:, :3, 3] - np.asarray(T)[:3, 3], axis=1)
    k = int(np.argmin(d))
    return k if d[k] < thr else None


@dataclass(frozen=True)
class PaperMapperConfig:
    """Settings of :class:`PaperMapper` (the thesis' values)."""

    alpha: float = 0.7          # thesis Algorithm 1: weight of the existing map entry
    threshold_m: float = 2.0    # thesis: match and merge threshold
    refinement_bounds: str = "all"

    def __post_init__(self) -> None:
        if not 0.0 <= self.alpha <= 1.0:
            raise ConfigError(f"PaperMapper alpha must be in [0, 1], got {self.alpha}")
        if not self.threshold_m > 0:
            raise ConfigError(f"PaperMapper threshold_m must be positive, got {self.threshold_m}")
        if self.refinement_bounds not in ("all", "literal"):
            raise ConfigError(f"refinement_bounds must be 'all' or 'literal', got {self.refinement_bounds!r}")


class PaperMapper(Mapper):
    """Thesis Algorithms 1 and 2 (see the module docstring for the choices made).

    Args:
        alpha: update coefficient, weight of the existing map entry (thesis: 0.7).
        threshold_m: match and merge threshold on translation distance (thesis: 2.0 m).
        refinement_bounds: ``"all"`` (every pair, default) or ``"literal"`` (the printed
            1-based ``i = 1 .. N - 2``, which never compares the last pair).
    """

    name = "paper"

    def __init__(self, alpha: float = PaperMapperConfig.alpha, threshold_m: float = PaperMapperConfig.threshold_m,
                 refinement_bounds: str = PaperMapperConfig.refinement_bounds):
        cfg = PaperMapperConfig(alpha, threshold_m, refinement_bounds)  # checks the values
        self.alpha = float(cfg.alpha)
        self.threshold_m = float(cfg.threshold_m)
        self.refinement_bounds = cfg.refinement_bounds
        self._map: list[np.ndarray] = []
        self._hits: list[int] = []

    def reset(self) -> None:
        self._map, self._hits = [], []

    # ------------------------------------------------------------------ Algorithm 2
    def refine(self) -> None:
        """Algorithm 2: merge map gates closer than the threshold (hit-weighted element-wise mean)."""
        m, h = self._map, self._hits
        i = 0
        last = len(m) - 3  # literal: 1-based i = 1 .. N - 2, N read once
        while i <= len(m) - 2:
            if self.refinement_bounds == "literal" and i > last:
                break
            match = closest_gate(m[i + 1:], m[i], self.threshold_m)
            if match is not None:
                match = match + i + 1
                total = h[i] + h[match]
                w_i, w_m = h[i] / total, h[match] / total
                m[i] = w_i * m[i] + w_m * m[match]
                h[i] = h[i] + h[match]
                del m[match]
                del h[match]
            i += 1

    # ------------------------------------------------------------------ Algorithm 1
    def update(self, T_w_c: np.ndarray, gate_poses: Sequence[GatePose]) -> None:
        """One image of Algorithm 1: refinement, then every accepted pose matched or appended."""
        self.refine()
        for T_w_g, _ in world_gate_poses(T_w_c, gate_poses):
            match = closest_gate(self._map, T_w_g, self.threshold_m)
            if match is not None:
                self._map[match] = self.alpha * self._map[match] + (1 - self.alpha) * T_w_g
                self._hits[match] += 1
            else:
                self._map.append(np.array(T_w_g, dtype=float))
                self._hits.append(1)

    # ------------------------------------------------------------------ state
    @property
    def matrices(self) -> list[np.ndarray]:
        """The raw map entries (4, 4) exactly as the algorithm holds them (copies)."""
        return [T.copy() for T in self._map]

    @property
    def hits(self) -> list[int]:
        return list(self._hits)

    @property
    def gates(self) -> list[MapGate]:
        """Map gates; rotation = nearest rotation to the averaged 3x3 block (module docstring, 5)."""
        out = []
        for T, h in zip(self._map, self._hits):
            G = T.copy()
            G[:3, :3] = project_to_so3(T[:3, :3])
            G[3] = (0.0, 0.0, 0.0, 1.0)
            out.append(MapGate(G, h))
        return out
