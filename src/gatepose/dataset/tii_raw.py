"""``csv_raw/``: the per-sensor streams a TII flight's two sync CSVs are built from, and that build.

Files (``<name>`` = flight name; :class:`~gatepose.dataset.tii_layout.FlightLayout.raw_csv`)::

    csv_raw/camera_<name>.csv         timestamp, filename
    csv_raw/mocap_<name>.csv          timestamp, frame, drone_x y z roll pitch yaw, drone_residual,
                                      drone_rot[0..8], then per gate gate{i}_int_x .. rot[8]
    csv_raw/gate_corners_<name>.csv   timestamp, gate{i}_marker{j}_x y z
    csv_raw/ros2bag_dump/imu_<name>.csv            timestamp, accel_x y z, gyro_x y z
    csv_raw/ros2bag_dump/motors_thrust_<name>.csv  timestamp, thrust[0..3]
    csv_raw/ros2bag_dump/channels_<name>.csv       timestamp, roll, pitch, thrust, yaw, aux1..aux4
    csv_raw/ros2bag_dump/battery_<name>.csv        timestamp, vbat

Timestamps are integer µs on one clock. The columns and their order are what TII's
``data_interpolation.py`` reads; :func:`sync_raw` is the same synchronisation, so that
script regenerates the sync CSVs of a flight gatepose writes (``docs/dataset.md``):

- every column of every stream linearly interpolated (and extrapolated) at the reference
  timestamps, the ``*_rot[0..8]`` blocks (column-major) by SLERP;
- RC channels truncated to integers;
- MoCap velocities from the raw MoCap rows: linear = finite difference low-passed at
  100 Hz (``v_k = b v_{k-1} + (1 - b) dp/dt``, ``b = exp(-2 pi 100 dt)``, ``v_0 = 0``),
  angular = the world-frame rate ``(R_k - R_{k-1}) / dt R_k^T`` (its skew part);
- reference ``cam``: the camera timestamps with their file names; ``500hz``: every 2 ms
  from the first camera timestamp up to (not including) the last, and (as the released
  500 Hz CSVs have, TII's script not) the nearest frame's name.

A MoCap dropout in a raw stream is a gap (no row: the sync interpolates across it) or a
run of repeated rows (the last good value: "frozen", which the sync CSVs show as frozen
rows). NaN never appears in a raw stream: TII's SLERP and velocity filter cannot take it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose import geometry as geo
from gatepose.atomic import atomic_path
from gatepose.dataset.tii_layout import FlightLayout
from gatepose.dataset.tii_table import (DRONE_COLUMNS, column_order, gate_int_columns, gate_marker_columns,
                                        nearest_names)
from gatepose.errors import InputError

__all__ = ["RawStreams", "RAW_CHANNEL_COLUMNS", "VELOCITY_LOWPASS_HZ", "write_raw", "read_raw", "sync_raw",
           "mocap_velocities", "mocap_table", "gate_corners_table", "signal_table"]

#: Column names of ``channels_<name>.csv`` (renamed ``channels_*`` in the sync CSVs; aux kept).
RAW_CHANNEL_COLUMNS = ["roll", "pitch", "thrust", "yaw", "aux1", "aux2", "aux3", "aux4"]
VELOCITY_LOWPASS_HZ = 100.0
_VEL = [c for c in DRONE_COLUMNS if "velocity" in c]


@dataclass(frozen=True)
class RawStreams:
    """The seven ``csv_raw/`` tables (pandas DataFrames), each with an int µs ``timestamp``."""

    camera: object
    imu: object
    motors_thrust: object
    channels: object
    battery: object
    mocap: object
    gate_corners: object

    @property
    def gate_ids(self) -> list[int]:
        from gatepose.dataset.tii import detect_gate_ids

        return detect_gate_ids([c for c in self.mocap.columns if "_int_" in c])


def _sensors() -> list[str]:
    return [f.name for f in fields(RawStreams)]


# --------------------------------------------------------------------------- building
def mocap_table(timestamps_us: np.ndarray, T_w_b: np.ndarray, residual_m: np.ndarray, T_w_g: np.ndarray,
                gate_ids: Sequence[int]):
    """``mocap_<name>.csv`` rows from finite poses: body (N, 4, 4), residual (N,), gates (N, G, 4, 4).

    ``frame`` is the row number (TII's script drops it)."""
    import pandas as pd

    ts = np.asarray(timestamps_us, dtype=np.int64)
    R, p = T_w_b[:, :3, :3], T_w_b[:, :3, 3]
    data = {"timestamp": ts, "frame": np.arange(len(ts))}
    rpy = geo.matrix_to_rpy(R)
    for k, a in enumerate("xyz"):
        data[f"drone_{a}"] = p[:, k]
    for k, a in enumerate(("roll", "pitch", "yaw")):
        data[f"drone_{a}"] = rpy[:, k]
    data["drone_residual"] = np.asarray(residual_m, float)
    rot = geo.rotation_to_column_major(R)
    for k in range(9):
        data[f"drone_rot[{k}]"] = rot[:, k]
    for g, i in enumerate(gate_ids):
        cols = gate_int_columns(int(i))
        Tg = T_w_g[:, g]
        grpy = geo.matrix_to_rpy(Tg[:, :3, :3])
        vals = [Tg[:, k, 3] for k in range(3)] + [grpy[:, k] for k in range(3)] + [np.full(len(ts), 0.0004)]
        grot = geo.rotation_to_column_major(Tg[:, :3, :3])
        vals += [grot[:, k] for k in range(9)]
        data.update(zip(cols, vals))
    return pd.DataFrame(data)


def gate_corners_table(timestamps_us: np.ndarray, markers_w: np.ndarray, gate_ids: Sequence[int]):
    """``gate_corners_<name>.csv`` rows from markers (N, G, 4, 3)."""
    import pandas as pd

    data = {"timestamp": np.asarray(timestamps_us, dtype=np.int64)}
    for g, i in enumerate(gate_ids):
        data.update(zip(gate_marker_columns(int(i)), np.asarray(markers_w)[:, g].reshape(len(data["timestamp"]), 12).T))
    return pd.DataFrame(data)


def signal_table(timestamps_us: np.ndarray, columns: Sequence[str], values: dict, defaults: dict):
    """A flight-controller stream: ``timestamp`` and ``columns`` from ``values`` (N,) or ``defaults``."""
    import pandas as pd

    ts = np.asarray(timestamps_us, dtype=np.int64)
    data = {"timestamp": ts}
    for c in columns:
        v = values.get(c, defaults.get(c))
        data[c] = np.broadcast_to(np.asarray(v), ts.shape).copy()
    return pd.DataFrame(data)


# --------------------------------------------------------------------------- files
def write_raw(layout: FlightLayout, raw: RawStreams) -> list[Path]:
    """Write the seven CSVs under ``layout.raw_dir`` (atomic, full float precision)."""
    out = []
    for sensor in _sensors():
        path = layout.raw_csv(sensor)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            getattr(raw, sensor).to_csv(tmp, index=False)
        out.append(path)
    return out


def read_raw(flight_dir: str | Path) -> RawStreams:
    """Read ``csv_raw/`` of a flight folder; InputError naming the first missing file."""
    import pandas as pd

    layout = FlightLayout.from_dir(flight_dir)
    tables = {}
    for sensor in _sensors():
        path = layout.raw_csv(sensor)
        if not path.is_file():
            raise InputError(f"{path}: raw CSV not found (csv_raw/ needs {', '.join(_sensors())})")
        tables[sensor] = pd.read_csv(path)
    return RawStreams(**tables)


# --------------------------------------------------------------------------- sync
def _interp(x: np.ndarray, y: np.ndarray, xq: np.ndarray) -> np.ndarray:
    """Linear interpolation of y (N, K) at xq (M,), extrapolated past the ends (N >= 2)."""
    i = np.clip(np.searchsorted(x, xq), 1, len(x) - 1)
    lo, hi = i - 1, i
    slope = (y[hi] - y[lo]) / (x[hi] - x[lo])[:, None]
    return slope * (xq - x[lo])[:, None] + y[lo]


def _slerp_colmajor(x: np.ndarray, rot9: np.ndarray, xq: np.ndarray) -> np.ndarray:
    """SLERP of column-major rotations (N, 9) at xq (M,) (held at the ends)."""
    from scipy.spatial.transform import Rotation, Slerp

    R = Rotation.from_matrix(geo.rotation_from_column_major(rot9))
    q = Slerp(x, R)(np.clip(xq, x[0], x[-1])).as_matrix()
    return geo.rotation_to_column_major(q)


def mocap_velocities(mocap) -> tuple[np.ndarray, np.ndarray]:
    """``(linear (N, 3) m/s, angular (N, 3) rad/s)`` of the raw MoCap rows (module docstring)."""
    ts = mocap["timestamp"].to_numpy(np.int64)
    p = mocap[[f"drone_{a}" for a in "xyz"]].to_numpy(float)
    R = geo.rotation_from_column_major(mocap[[f"drone_rot[{k}]" for k in range(9)]].to_numpy(float))
    n = len(ts)
    lin, ang = np.zeros((n, 3)), np.zeros((n, 3))
    if n < 2:
        return lin, ang
    dt = np.diff(ts) / 1e6
    raw_v = np.diff(p, axis=0) / dt[:, None]
    beta = np.exp(-VELOCITY_LOWPASS_HZ * 2.0 * np.pi * dt)
    for k in range(1, n):
        lin[k] = beta[k - 1] * lin[k - 1] + (1 - beta[k - 1]) * raw_v[k - 1]
    W = ((R[1:] - R[:-1]) / dt[:, None, None]) @ np.swapaxes(R[1:], 1, 2)
    ang[1:] = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)
    return lin, ang


def _sync_stream(df, xq: np.ndarray) -> dict:
    """Every column but ``timestamp`` of a raw stream at ``xq``; ``*_rot[0..8]`` by SLERP."""
    x = df["timestamp"].to_numpy(np.int64).astype(float)
    cols = [c for c in df.columns if c != "timestamp"]
    if len(x) < 2:
        raise InputError(f"a raw stream needs at least 2 rows to interpolate (has {len(x)}: {cols[:3]}...)")
    out = {}
    lin = [c for c in cols if "_rot[" not in c]
    if lin:
        vals = _interp(x, df[lin].to_numpy(float), xq)
        out.update({c: vals[:, k] for k, c in enumerate(lin)})
    for c in cols:
        if c.endswith("_rot[0]"):
            block = [c[:-2] + f"{k}]" for k in range(9)]
            rot = _slerp_colmajor(x, df[block].to_numpy(float), xq)
            out.update({b: rot[:, k] for k, b in enumerate(block)})
    return {c: out[c] for c in cols}


def sync_raw(raw: RawStreams, reference: str = "cam", freq_hz: int = 500):
    """One sync CSV (DataFrame, released columns and order) from the raw streams.

    ``reference="cam"``: one row per camera timestamp (``<name>_cam_ts_sync.csv``);
    ``"500hz"``: every ``1/freq_hz`` s over the camera's span (``<name>_500hz_freq_sync.csv``).
    """
    import pandas as pd

    cam_ts = raw.camera["timestamp"].to_numpy(np.int64)
    names = raw.camera["filename"].astype(str).tolist()
    if reference == "cam":
        ref = cam_ts
    elif reference == "500hz":
        ref = np.arange(cam_ts[0], cam_ts[-1], 1e6 / freq_hz).astype(np.int64)
    else:
        raise ValueError(f"reference must be 'cam' or '500hz', got {reference!r}")
    xq = ref.astype(float)
    data: dict = {"elapsed_time": (ref - ref[0]) / 1e6, "timestamp": ref,
                  "img_filename": names if reference == "cam" else nearest_names(ref, cam_ts, names)}
    data.update(_sync_stream(raw.imu, xq))
    data.update(_sync_stream(raw.motors_thrust, xq))
    ch = _sync_stream(raw.channels, xq)
    data.update({("channels_" + c if c in ("roll", "pitch", "thrust", "yaw") else c): v.astype(int)
                 for c, v in ch.items()})
    data.update(_sync_stream(raw.battery, xq))
    mocap = raw.mocap.drop(columns=["frame"])
    lin, ang = mocap_velocities(mocap)
    mocap = mocap.assign(**{c: (lin if "linear" in c else ang)[:, "xyz".index(c[-1])] for c in _VEL})
    data.update(_sync_stream(mocap, xq))
    data.update(_sync_stream(raw.gate_corners, xq))
    cols = column_order(raw.gate_ids)
    missing = [c for c in cols if c not in data]
    if missing:
        raise InputError(f"csv_raw/: columns missing for the sync CSVs: {', '.join(missing[:6])}")
    return pd.DataFrame({c: data[c] for c in cols})

