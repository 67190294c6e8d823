"""The known map the drone localises on: gate poses ``T_w_g`` in the world frame.

Three sources, one container (:class:`GateMap`):

- the flight's **MoCap gates** (:func:`map_from_flight`, ``--map mocap``): the static
  rigid-body poses of :func:`gatepose.dataset.tii.gate_poses`;
- a **``gatepose map`` result** (``map_<mapper>.json`` written by ``gatepose map --out``:
  its ``map_T_w_g``), i.e. the map our own mapper built, without its rarely seen gates;
- a **track file**: JSON ``{"gates": [{"id": 1, "T_w_g": [[...4x4...]]}, ...]}`` or, per
  gate, ``"position": [x, y, z]`` and ``"yaw_deg"`` (gate normal's heading, upright gate).

A gate's pose is known only modulo its symmetries (docs/frames.md): the filter matches
the corners under all of them, so any representative will do.

How well the map knows each gate (``sigma_m`` per axis of its position, ``sigma_deg`` per
axis of its rotation) is the prior of the gate's pose in the filter's state
(:meth:`gatepose.localization.eskf.Eskf.set_landmarks`): the MoCap gates to millimetres
(:data:`MAP_SIGMA_M`, :data:`MAP_SIGMA_DEG`); a ``gatepose map`` result per gate, from its
``map_sigma_m`` / ``map_sigma_deg`` where the mapper wrote them, else the defaults here; a
track file from its ``"sigma_m"`` / ``"sigma_deg"`` (top level, or per gate).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gatepose import geometry as geo
from gatepose.errors import InputError
from gatepose.jsonio import read_json
from gatepose.gate import GateModel

__all__ = ["GateMap", "MAP_SIGMA_M", "MAP_SIGMA_DEG", "load_gate_map", "map_from_flight"]


#: How well each kind of map knows its gates' positions (m, per axis), when it does not say.
#: MoCap: the gate-definition prior of ``gatepose calibrate`` (2 mm rigid body); a
#: ``gatepose map`` map without per-gate sigmas: about its measured error (1-4 cm per gate).
MAP_SIGMA_M = {"mocap": 0.003, "gatepose map": 0.02, "track file": 0.02}
#: ... and their rotations (deg, per axis).
MAP_SIGMA_DEG = {"mocap": 0.2, "gatepose map": 3.0, "track file": 1.0}


def _per_gate(value, n: int, name: str) -> np.ndarray:
    v = np.array(value, dtype=float).reshape(-1)
    if len(v) == 1:
        v = np.repeat(v, n)
    if len(v) != n:
        raise ValueError(f"GateMap: {n} gates but {len(v)} values of {name}")
    return v


@dataclass(frozen=True, eq=False)
class GateMap:
    """Gates ``T_w_g`` (G, 4, 4), their ids (G,), where the map came from and how well it
    knows each gate: ``sigma_m`` (G,) m per axis of its position, ``sigma_deg`` (G,) deg per
    axis of its rotation (a scalar is every gate's; :data:`MAP_SIGMA_M`, :data:`MAP_SIGMA_DEG`)."""

    T_w_g: np.ndarray
    gate_ids: np.ndarray
    source: str = ""
    sigma_m: np.ndarray | float = 0.0
    sigma_deg: np.ndarray | float = 0.0

    def __post_init__(self) -> None:
        T = np.array(self.T_w_g, dtype=float).reshape(-1, 4, 4)
        ok = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
        ids = np.asarray(self.gate_ids, dtype=int).reshape(-1)
        if len(ids) != len(T):
            raise ValueError(f"GateMap: {len(T)} gates but {len(ids)} ids")
        object.__setattr__(self, "T_w_g", T[ok])
        object.__setattr__(self, "gate_ids", ids[ok])
        for name in ("sigma_m", "sigma_deg"):
            v = _per_gate(getattr(self, name), len(T), name)
            if not np.all(np.isfinite(v) & (v >= 0)):
                raise ValueError(f"GateMap: {name} must be finite and >= 0")
            object.__setattr__(self, name, v[ok])

    def __len__(self) -> int:
        return int(len(self.T_w_g))

    def corners_w(self, gate_model: GateModel) -> np.ndarray:
        """Inner corners (G, 4, 3) in the world frame, gate order tl, tr, br, bl."""
        c = gate_model.inner_corners()
        return np.einsum("gij,kj->gki", self.T_w_g[:, :3, :3], c) + self.T_w_g[:, None, :3, 3]

    def to_dict(self) -> dict:
        """A track file (module docstring) of this map, with its per-gate sigmas."""
        return {"source": self.source,
                "gates": [{"id": int(i), "T_w_g": T.tolist(), "sigma_m": float(s), "sigma_deg": float(d)}
                          for i, T, s, d in zip(self.gate_ids, self.T_w_g, self.sigma_m, self.sigma_deg)]}


def map_from_flight(flight, gate_source: str = "rigid-body") -> GateMap:
    """The flight's MoCap gates (:func:`gatepose.dataset.tii.gate_poses`) as a :class:`GateMap`."""
    from gatepose.dataset.tii import gate_poses

    return GateMap(gate_poses(flight, source=gate_source), flight.gate_ids, f"mocap ({gate_source})",
                   MAP_SIGMA_M["mocap"], MAP_SIGMA_DEG["mocap"])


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


def _sigma_list(value, n: int, default: float, where: str) -> list[float]:
    """``n`` sigmas from a number, a list of ``n`` numbers or nothing (``default``)."""
    if value is None:
        return [default] * n
    vals = value if isinstance(value, list) else [value] * n
    if len(vals) != n or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v > 0
                                 for v in vals):
        raise InputError(f"{where}: must be a number > 0 or a list of {n} of them, got {value!r}")
    return [float(v) for v in vals]


def _from_mapper_result(data: dict, path: Path, min_hits_frac: float) -> tuple:
    T = [_gate_from_entry({"T_w_g": T}, f"{path}: map_T_w_g[{i}]") for i, T in enumerate(data["map_T_w_g"])]
    n = len(T)
    src = f"gatepose map ({data.get('mapper', '?')}, {data.get('source', '?')})"
    ids = list(range(n))
    s_m = _sigma_list(data.get("map_sigma_m"), n, MAP_SIGMA_M["gatepose map"], f"{path}: map_sigma_m")
    s_d = _sigma_list(data.get("map_sigma_deg"), n, MAP_SIGMA_DEG["gatepose map"], f"{path}: map_sigma_deg")
    hits = data.get("map_hits")
    if isinstance(hits, list) and len(hits) == n and all(isinstance(h, (int, float)) for h in hits) and T:
        # a gate seen a handful of times is a mapping artefact (a doubled gate, a false
        # detection): a localiser matching detections to it would be pulled off
        keep = [i for i, h in enumerate(hits) if h >= min_hits_frac * max(hits)]
        T, ids, s_m, s_d = ([x[i] for i in keep] for x in (T, ids, s_m, s_d))
    return T, ids, src, s_m, s_d


def _from_track_file(data: dict, path: Path) -> tuple:
    gates = data["gates"]
    T = [_gate_from_entry(g, f"{path}: gates[{i}]") for i, g in enumerate(gates)]
    ids = [int(g.get("id", i)) if isinstance(g.get("id", i), (int, float)) else i for i, g in enumerate(gates)]
    src = str(data.get("source", "track file"))
    out = []
    for key, table in (("sigma_m", MAP_SIGMA_M), ("sigma_deg", MAP_SIGMA_DEG)):
        top = _sigma_list(data.get(key), 1, table["track file"], f"{path}: {key}")[0]
        out.append([_sigma_list(g.get(key), 1, top, f"{path}: gates[{i}].{key}")[0] for i, g in enumerate(gates)])
    return T, ids, src, out[0], out[1]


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
        T, ids, src, s_m, s_d = _from_mapper_result(data, path, min_hits_frac)
    elif isinstance(data.get("gates"), list):
        T, ids, src, s_m, s_d = _from_track_file(data, path)
    else:
        raise InputError(f"{path}: a map needs a 'gates' list or 'map_T_w_g' (a gatepose map result)")
    if not T:
        raise InputError(f"{path}: the map has no gates")
    m = GateMap(np.array(T), ids, f"{src}: {path.name}", s_m, s_d)
    if len(m) == 0:
        raise InputError(f"{path}: no gate of the map is finite")
    return m
