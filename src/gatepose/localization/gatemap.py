"""The known map the drone localises on: gate poses ``T_w_g`` in the world frame.

Three sources, one container (:class:`GateMap`):

- the flight's **MoCap gates** (:func:`map_from_flight`, ``--map mocap``): the static
  rigid-body poses of :func:`gatepose.dataset.tii.gate_poses`;
- a **``gatepose map`` result** (``map_<mapper>.json`` written by ``gatepose map --out``:
  its ``map_T_w_g``), i.e. the map our own mapper built, without its rarely seen gates;
- a **track file**: JSON ``{"gates": [{"id": 1, "T_w_g": [[...4x4...]]}, ...]}`` or, per
  gate, ``"position": [x, y, z]`` and ``"yaw_deg"`` (gate normal's heading, upright gate).

A gate's pose is known only modulo its symmetries (docs/frames.md): the filter matches
the corners under all of them, so any representative will do. A track file may give
``"sigma_m"``, how well it knows its gates (default 2 cm).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gatepose import geometry as geo
from gatepose.errors import InputError
from gatepose.jsonio import read_json
from gatepose.gate import GateModel

__all__ = ["GateMap", "MAP_SIGMA_M", "load_gate_map", "map_from_flight"]


#: How well each kind of map knows its gates (m, per axis): the filter's map noise.
MAP_SIGMA_M = {"mocap": 0.003, "gatepose map": 0.05, "track file": 0.02}


@dataclass(frozen=True, eq=False)
class GateMap:
    """Gates ``T_w_g`` (G, 4, 4), their ids (G,), where the map came from and how well it
    knows its gates (``sigma_m``, m per axis: :data:`MAP_SIGMA_M`, or a track file's
    ``"sigma_m"``)."""

    T_w_g: np.ndarray
    gate_ids: np.ndarray
    source: str = ""
    sigma_m: float = 0.0

    def __post_init__(self) -> None:
        T = np.array(self.T_w_g, dtype=float).reshape(-1, 4, 4)
        ok = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
        ids = np.asarray(self.gate_ids, dtype=int).reshape(-1)
        if len(ids) != len(T):
            raise ValueError(f"GateMap: {len(T)} gates but {len(ids)} ids")
        object.__setattr__(self, "T_w_g", T[ok])
        object.__setattr__(self, "gate_ids", ids[ok])

    def __len__(self) -> int:
        return int(len(self.T_w_g))

    def corners_w(self, gate_model: GateModel) -> np.ndarray:
        """Inner corners (G, 4, 3) in the world frame, gate order tl, tr, br, bl."""
        c = gate_model.inner_corners()
        return np.einsum("gij,kj->gki", self.T_w_g[:, :3, :3], c) + self.T_w_g[:, None, :3, 3]

    def to_dict(self) -> dict:
        return {"source": self.source,
                "gates": [{"id": int(i), "T_w_g": T.tolist()} for i, T in zip(self.gate_ids, self.T_w_g)]}


def map_from_flight(flight, gate_source: str = "rigid-body") -> GateMap:
    """The flight's MoCap gates (:func:`gatepose.dataset.tii.gate_poses`) as a :class:`GateMap`."""
    from gatepose.dataset.tii import gate_poses

    return GateMap(gate_poses(flight, source=gate_source), flight.gate_ids, f"mocap ({gate_source})",
                   MAP_SIGMA_M["mocap"])


def _gate_from_entry(entry, where: str) -> np.ndarray:
    if not isinstance(entry, dict):
        raise InputError(f"{where}: a gate must be an object with 'T_w_g' or 'position'")
    try:
        if "T_w_g" in entry:
            T = np.asarray(entry["T_w_g"], dtype=float)
            if T.shape != (4, 4):
                raise InputError(f"{where}.T_w_g: must be 4x4, got shape {T.shape}")
            return T
        if "position" in entry:
            p = np.asarray(entry["position"], dtype=float).reshape(-1)
            if p.shape != (3,):
                raise InputError(f"{where}.position: must have 3 values")
            return geo.se3(geo.rpy_to_matrix(np.array([0.0, 0.0, np.radians(float(entry.get("yaw_deg", 0.0)))])), p)
    except (TypeError, ValueError) as e:
        if isinstance(e, InputError):
            raise
        raise InputError(f"{where}: not numeric ({e})") from None
    raise InputError(f"{where}: a gate needs 'T_w_g' or 'position'")


def load_gate_map(path: str | Path, min_hits_frac: float = 0.2) -> GateMap:
    """A :class:`GateMap` from a ``gatepose map`` result JSON or a track file (module docstring).

    A ``gatepose map`` result's gates with fewer hits than ``min_hits_frac`` times its
    best-seen gate's are left out (``map_hits``).

    Raises:
        InputError: the file is missing, not JSON, or a field is missing or malformed
            (the message names the file and the field).
    """
    path = Path(path)
    data = read_json(path, missing="map file not found", invalid="not a JSON map")
    if not isinstance(data, dict):
        raise InputError(f"{path}: a map must be a JSON object with 'gates' or 'map_T_w_g'")
    if "map_T_w_g" in data:  # gatepose map result: gates in the mapper's order, no ids
        T = [_gate_from_entry({"T_w_g": T}, f"{path}: map_T_w_g[{i}]") for i, T in enumerate(data["map_T_w_g"])]
        src = f"gatepose map ({data.get('mapper', '?')}, {data.get('source', '?')})"
        ids = list(range(len(T)))
        sigma = MAP_SIGMA_M["gatepose map"]
        hits = data.get("map_hits")
        if isinstance(hits, list) and len(hits) == len(T) and all(isinstance(h, (int, float)) for h in hits) and T:
            # a gate seen a handful of times is a mapping artefact (a doubled gate, a false
            # detection): a localiser matching detections to it would be pulled off
            keep = [i for i, h in enumerate(hits) if h >= min_hits_frac * max(hits)]
            T, ids = [T[i] for i in keep], [ids[i] for i in keep]
    elif isinstance(data.get("gates"), list):
        T = [_gate_from_entry(g, f"{path}: gates[{i}]") for i, g in enumerate(data["gates"])]
        ids = [int(g.get("id", i)) if isinstance(g.get("id", i), (int, float)) else i
               for i, g in enumerate(data["gates"])]
        src = str(data.get("source", "track file"))
        sigma = data.get("sigma_m", MAP_SIGMA_M["track file"])
        if not isinstance(sigma, (int, float)) or not (np.isfinite(sigma) and sigma >= 0):
            raise InputError(f"{path}: sigma_m must be a number >= 0, got {sigma!r}")
    else:
        raise InputError(f"{path}: a map needs a 'gates' list or 'map_T_w_g' (a gatepose map result)")
    if not T:
        raise InputError(f"{path}: the map has no gates")
    m = GateMap(np.array(T), ids, f"{src}: {path.name}", float(sigma))
    if len(m) == 0:
        raise InputError(f"{path}: no gate of the map is finite")
    return m
