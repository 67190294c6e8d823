"""The TII flight table: released columns in released order, and the signals a pose-only
flight can derive (velocities, IMU) or must fill with constants (thrust, RC, vbat).

Used by :func:`gatepose.dataset.tii.write_flight` and the simulator; re-exported from
:mod:`gatepose.dataset.tii`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from gatepose import geometry as geo
from gatepose.dataset.tii_layout import frame_filename

__all__ = ["column_order", "build_table", "TableColumns", "IMU_COLUMNS", "THRUST_COLUMNS", "RC_COLUMNS", "DRONE_COLUMNS",
           "gate_int_columns", "gate_marker_columns", "nearest_names", "DEFAULT_SIGNALS",
           "markers_from_gate_pose"]

# Column groups in released order (the order inside a group is ours, documented in docs/dataset.md).
_HEAD = ["elapsed_time", "timestamp", "img_filename"]
IMU_COLUMNS = [f"accel_{a}" for a in "xyz"] + [f"gyro_{a}" for a in "xyz"]
THRUST_COLUMNS = [f"thrust[{i}]" for i in range(4)]
RC_COLUMNS = [f"channels_{c}" for c in ("roll", "pitch", "thrust", "yaw")] + [f"aux{i}" for i in range(1, 5)]
DRONE_COLUMNS = ([f"drone_{a}" for a in "xyz"] + [f"drone_{a}" for a in ("roll", "pitch", "yaw")]
          + [f"drone_velocity_linear_{a}" for a in "xyz"] + [f"drone_velocity_angular_{a}" for a in "xyz"]
          + ["drone_residual"] + [f"drone_rot[{k}]" for k in range(9)])

# Constants for signals a simulator cannot derive (plausible values of a hovering quad).
DEFAULT_SIGNALS = {"thrust[0]": 0.45, "thrust[1]": 0.45, "thrust[2]": 0.45, "thrust[3]": 0.45,
             "channels_roll": 1500.0, "channels_pitch": 1500.0, "channels_thrust": 1500.0,
             "channels_yaw": 1500.0, "aux1": 2000.0, "aux2": 1000.0, "aux3": 1000.0, "aux4": 1000.0,
             "vbat": 16.2, "drone_residual": 0.0005}
_GATE_RESIDUAL = 0.0004
_GRAVITY = 9.80665


def gate_int_columns(i: int) -> list[str]:
    p = f"gate{i}_int_"
    return ([p + a for a in "xyz"] + [p + a for a in ("roll", "pitch", "yaw")] + [p + "residual"]
            + [f"{p}rot[{k}]" for k in range(9)])


def gate_marker_columns(i: int) -> list[str]:
    return [f"gate{i}_marker{j}_{a}" for j in range(1, 5) for a in "xyz"]


def column_order(gate_ids: Sequence[int], with_image: bool = True) -> list[str]:
    """The released column order for gates ``gate_ids``.

    Groups: head, IMU, thrust, RC, vbat, drone, then every gate's rigid body
    (``gate{i}_int_x y z roll pitch yaw residual rot[0..8]``, gate by gate), then every
    gate's markers (``gate{i}_marker{j}_x y z``, gate by gate, marker 1..4).
    This is the order TII's ``data_interpolation.py`` produces from ``csv_raw/`` (the
    groups by the README's numbering). ``with_image=False`` drops ``img_filename``
    (what that script's 500 Hz CSV lacks; the released 500 Hz CSVs have it).
    """
    head = _HEAD if with_image else [c for c in _HEAD if c != "img_filename"]
    cols = head + IMU_COLUMNS + THRUST_COLUMNS + RC_COLUMNS + ["vbat"] + DRONE_COLUMNS
    for i in gate_ids:
        cols += gate_int_columns(int(i))
    for i in gate_ids:
        cols += gate_marker_columns(int(i))
    return cols


def markers_from_gate_pose(T_w_g: np.ndarray, gate_model: Any = None) -> np.ndarray:
    """Marker positions (..., 4, 3) in the world of gate poses (..., 4, 4).

    Markers 1..4 sit at the outer frame corners tl, tr, br, bl (front view) at mid-depth,
    so their mean is the gate origin. ``gate_model`` defaults to ``GateModel()``.
    """
    if gate_model is None:
        from gatepose.gate import GateModel
        gate_model = GateModel()
    P = gate_model.outer_corners()  # (4, 3)
    T = np.asarray(T_w_g, dtype=float)
    return np.einsum("...ij,kj->...ki", T[..., :3, :3], P) + T[..., None, :3, 3]


def nearest_names(t_query: np.ndarray, t_frames: np.ndarray, names: Sequence[str]) -> list[str]:
    """Per query time (M,), the name of the frame (N,) nearest in time (ties: the earlier);
    how the released 500 Hz CSVs fill ``img_filename``."""
    tf = np.asarray(t_frames, dtype=np.int64)
    tq = np.asarray(t_query, dtype=np.int64)
    if len(tf) == 0:
        return [""] * len(tq)
    i1 = np.clip(np.searchsorted(tf, tq), 1, max(1, len(tf) - 1)) if len(tf) > 1 else np.zeros(len(tq), int)
    i0 = np.maximum(i1 - 1, 0)
    pick = np.where(np.abs(tq - tf[i0]) <= np.abs(tf[i1] - tq), i0, i1)
    return [names[int(k)] for k in pick]


def _finite_diff(t_s: np.ndarray, x: np.ndarray) -> np.ndarray:
    """d x / d t (N, ...) by central differences (one-sided at the ends); NaN rows stay NaN."""
    if len(t_s) < 2:
        return np.zeros_like(x)
    return np.gradient(x, t_s, axis=0)


def _angular_velocity_body(t_s: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Body-frame angular velocity (N, 3) rad/s of rotations R_w_b (N, 3, 3)."""
    n = len(R)
    w = np.zeros((n, 3))
    if n < 2:
        return w
    dR = np.swapaxes(R[:-1], 1, 2) @ R[1:]
    dt = np.diff(t_s)
    step = np.full((n - 1, 3), np.nan)
    good = np.all(np.isfinite(dR.reshape(n - 1, -1)), axis=1) & (dt > 0)
    step[good] = geo.matrix_to_axis_angle(dR[good]) / dt[good, None]
    w[:-1] = step
    w[1:-1] = 0.5 * (step[:-1] + step[1:])
    w[-1] = step[-1]
    return w


@dataclass(frozen=True, eq=False)
class TableColumns:
    """The columns of a :func:`build_table` table that are given rather than derived.

    Attributes:
        img_filenames: N JPEG names (default the released ``{row:05d}_{timestamp}.jpg``).
        extra: column -> value (N,) or scalar, overriding the derived or constant ones
            (IMU, thrust, RC channels, velocities, residuals, ...).
        with_image: include ``img_filename`` (False for the 500 Hz CSV).
    """

    img_filenames: Sequence[str] | None = None
    extra: Mapping[str, Any] | None = None
    with_image: bool = True


def build_table(name: str, timestamps_us: np.ndarray, T_w_b: np.ndarray, T_w_g_rigid: np.ndarray,
                gate_markers: np.ndarray | None, gate_ids: Sequence[int],
                columns: TableColumns = TableColumns()):
    """A flight table (pandas DataFrame) with the released columns in the released order.

    Args:
        name: flight name (for messages).
        timestamps_us: (N,) int µs.
        T_w_b: (N, 4, 4) body poses (NaN rows = MoCap dropout, written as empty fields).
        T_w_g_rigid: (N, G, 4, 4) or static (G, 4, 4) gate rigid-body poses.
        gate_markers: (N, G, 4, 3) or (G, 4, 3) markers; None = derived from the rigid
            bodies with :func:`markers_from_gate_pose`.
        gate_ids: (G,) the ``i`` of ``gate{i}_*``.
        columns: image names, overriding columns and whether ``img_filename`` is written
            (:class:`TableColumns`).

    Velocities come from finite differences of the poses, the IMU from them (specific
    force in the body frame, gyro = body angular velocity); signals that cannot be
    derived (thrust, RC channels, aux, vbat) are plausible constants.
    """
    import pandas as pd

    img_filenames, extra, with_image = columns.img_filenames, columns.extra, columns.with_image
    ts = np.asarray(timestamps_us).astype(np.int64).reshape(-1)
    n = len(ts)
    T_w_b = np.asarray(T_w_b, dtype=float)
    gate_ids = [int(i) for i in gate_ids]
    g = len(gate_ids)
    if T_w_b.shape != (n, 4, 4):
        raise ValueError(f"{name}: T_w_b must be ({n}, 4, 4), got {T_w_b.shape}")
    T_g = np.asarray(T_w_g_rigid, dtype=float)
    if T_g.shape == (g, 4, 4):
        T_g = np.broadcast_to(T_g, (n, g, 4, 4))
    if T_g.shape != (n, g, 4, 4):
        raise ValueError(f"{name}: T_w_g_rigid must be ({n}, {g}, 4, 4) or ({g}, 4, 4), got {T_g.shape}")
    if gate_markers is None:
        M = markers_from_gate_pose(T_g)
    else:
        M = np.asarray(gate_markers, dtype=float)
        if M.shape == (g, 4, 3):
            M = np.broadcast_to(M, (n, g, 4, 3))
        if M.shape != (n, g, 4, 3):
            raise ValueError(f"{name}: gate_markers must be ({n}, {g}, 4, 3) or ({g}, 4, 3), got {M.shape}")
    t_s = (ts - ts[0]) / 1e6 if n else np.zeros(0)
    R = T_w_b[:, :3, :3]
    p = T_w_b[:, :3, 3]
    data: dict[str, Any] = {"elapsed_time": t_s, "timestamp": ts}
    if with_image:
        data["img_filename"] = (list(img_filenames) if img_filenames is not None
                                else [frame_filename(k, t) for k, t in enumerate(ts)])
        if len(data["img_filename"]) != n:
            raise ValueError(f"{name}: img_filenames must have {n} entries")
    v = _finite_diff(t_s, p)
    a_w = _finite_diff(t_s, v)
    w_b = _angular_velocity_body(t_s, R)
    f_b = np.einsum("nji,nj->ni", R, a_w + np.array([0.0, 0.0, _GRAVITY]))  # R^T (a + g)
    for k, ax in enumerate("xyz"):
        data[f"accel_{ax}"] = f_b[:, k]
    for k, ax in enumerate("xyz"):
        data[f"gyro_{ax}"] = w_b[:, k]
    for c in THRUST_COLUMNS + RC_COLUMNS + ["vbat"]:
        data[c] = DEFAULT_SIGNALS[c]
    rpy = geo.matrix_to_rpy(R)
    for k, ax in enumerate("xyz"):
        data[f"drone_{ax}"] = p[:, k]
    for k, ax in enumerate(("roll", "pitch", "yaw")):
        data[f"drone_{ax}"] = rpy[:, k]
    for k, ax in enumerate("xyz"):
        data[f"drone_velocity_linear_{ax}"] = v[:, k]
    for k, ax in enumerate("xyz"):
        data[f"drone_velocity_angular_{ax}"] = w_b[:, k]
    data["drone_residual"] = np.where(np.isfinite(p[:, 0]), DEFAULT_SIGNALS["drone_residual"], np.nan)
    rot = geo.rotation_to_column_major(R)
    for k in range(9):
        data[f"drone_rot[{k}]"] = rot[:, k]
    for gk, i in enumerate(gate_ids):
        Tg = T_g[:, gk]
        pre = f"gate{i}_int_"
        for k, ax in enumerate("xyz"):
            data[pre + ax] = Tg[:, k, 3]
        grpy = geo.matrix_to_rpy(Tg[:, :3, :3])
        for k, ax in enumerate(("roll", "pitch", "yaw")):
            data[pre + ax] = grpy[:, k]
        data[pre + "residual"] = np.where(np.isfinite(Tg[:, 0, 3]), _GATE_RESIDUAL, np.nan)
        grot = geo.rotation_to_column_major(Tg[:, :3, :3])
        for k in range(9):
            data[f"{pre}rot[{k}]"] = grot[:, k]
    for gk, i in enumerate(gate_ids):
        for j in range(4):
            for k, ax in enumerate("xyz"):
                data[f"gate{i}_marker{j + 1}_{ax}"] = M[:, gk, j, k]
    cols = column_order(gate_ids, with_image=with_image)
    if extra:
        for c, val in extra.items():
            if c not in cols:
                raise ValueError(f"{name}: extra column {c!r} is not a released column")
            data[c] = val
    return pd.DataFrame({c: (np.broadcast_to(data[c], (n,)) if np.ndim(data[c]) == 0 else data[c])
                         for c in cols})
