"""A simulated flight's files in the TII layout: ``csv_raw/``, the two sync CSVs built from it
(as TII's ``data_interpolation.py`` builds them) and ``ros2bag_<flight>/``.

The simulator measures the MoCap at the camera and the 500 Hz times
(:func:`gatepose.synth.flight.plan_flight`); its raw streams hold a row at each of these
times (the union, sorted), so the synchronisation (:func:`gatepose.dataset.tii_raw.sync_raw`)
reproduces every measured row exactly and TII's script regenerates both CSVs from
``csv_raw/``. A real recording's streams run at their own rates (MoCap 275 Hz); that is
the one difference. Dropouts: a NaN MoCap row is a gap in ``mocap_<name>.csv`` (both sync
CSVs interpolate across it), a frozen one stays a repeated row.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from gatepose.dataset.tii_layout import FlightLayout
from gatepose.dataset.tii_raw import (RAW_CHANNEL_COLUMNS, RawStreams, gate_corners_table, mocap_table,
                                      signal_table, sync_raw, write_raw)
from gatepose.dataset.tii_table import DEFAULT_SIGNALS, IMU_COLUMNS, THRUST_COLUMNS

__all__ = ["raw_streams_from_plan", "write_tii_files"]

log = logging.getLogger(__name__)


def _union_rows(plan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(union timestamps (U,), union index of each camera row (N,), of each 500 Hz row (M,))."""
    ts_cam = np.asarray(plan.timestamps_us, dtype=np.int64)
    t0 = int(ts_cam[0]) - int(round(float(plan.t_s[0]) * 1e6))
    ts500 = t0 + np.round(np.asarray(plan.t500_s) * 1e6).astype(np.int64)
    ts_all = np.union1d(ts_cam, ts500)
    return ts_all, np.searchsorted(ts_all, ts_cam), np.searchsorted(ts_all, ts500)


def _merged(cam: np.ndarray, hz: np.ndarray, i_cam: np.ndarray, i_hz: np.ndarray, n: int) -> np.ndarray:
    """Rows of both samplings on the union (the camera row where both exist)."""
    cam, hz = np.asarray(cam, float), np.asarray(hz, float)
    out = np.full((n,) + cam.shape[1:], np.nan)
    out[i_hz] = hz
    out[i_cam] = cam
    return out


def _hold_ends(keep: np.ndarray, *arrays: np.ndarray) -> np.ndarray:
    """Keep the first and last union rows (the sync must not extrapolate MoCap), filled with
    the nearest finite row when they are dropouts; returns the row mask."""
    good = np.flatnonzero(keep)
    for end, src in ((0, good[0]), (len(keep) - 1, good[-1])):
        for a in arrays:
            a[end] = a[src]
    keep = keep.copy()
    keep[[0, -1]] = True
    return keep


def raw_streams_from_plan(plan) -> RawStreams:
    """The ``csv_raw/`` tables of a :class:`~gatepose.synth.flight.FlightPlan`."""
    ts_all, i_c, i_5 = _union_rows(plan)
    n = len(ts_all)
    ids = [int(i) for i in plan.track.gate_ids]
    T_b = _merged(plan.T_w_b_meas, plan.T_w_b_500, i_c, i_5, n)
    T_g = _merged(plan.T_w_g_meas, plan.T_w_g_500, i_c, i_5, n)
    mk = _merged(plan.markers_meas, plan.markers_500, i_c, i_5, n)
    sig = {c: _merged(plan.extra[c], plan.extra500[c], i_c, i_5, n)
           for c in set(plan.extra) & set(plan.extra500)}
    res = sig.get("drone_residual", np.full(n, DEFAULT_SIGNALS["drone_residual"]))
    res = np.where(np.isfinite(res), res, DEFAULT_SIGNALS["drone_residual"])
    keep = np.all(np.isfinite(T_b.reshape(n, -1)), axis=1) & np.all(np.isfinite(T_g.reshape(n, -1)), axis=1)
    if not keep.any():
        raise ValueError(f"{plan.config.flight_name}: no MoCap row without a dropout")
    keep = _hold_ends(keep, T_b, T_g, mk, res)
    rc = {c: sig.get(f"channels_{c}" if c in ("roll", "pitch", "thrust", "yaw") else c) for c in RAW_CHANNEL_COLUMNS}
    rc_default = {c: DEFAULT_SIGNALS[f"channels_{c}" if c in ("roll", "pitch", "thrust", "yaw") else c]
                  for c in RAW_CHANNEL_COLUMNS}
    channels = {c: np.rint(v).astype(int) for c, v in rc.items() if v is not None}
    import pandas as pd

    camera = pd.DataFrame({"timestamp": np.asarray(plan.timestamps_us, np.int64), "filename": plan.img_filenames})
    return RawStreams(
        camera=camera,
        imu=signal_table(ts_all, IMU_COLUMNS, sig, DEFAULT_SIGNALS),
        motors_thrust=signal_table(ts_all, THRUST_COLUMNS, sig, DEFAULT_SIGNALS),
        channels=signal_table(ts_all, RAW_CHANNEL_COLUMNS, channels, {c: int(v) for c, v in rc_default.items()}),
        battery=signal_table(ts_all, ["vbat"], sig, DEFAULT_SIGNALS),
        mocap=mocap_table(ts_all[keep], T_b[keep], res[keep], T_g[keep], ids),
        gate_corners=gate_corners_table(ts_all[keep], mk[keep], ids))


def _write_csv(df, path: Path) -> None:
    from gatepose.atomic import atomic_path

    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False)  # full float precision


def write_tii_files(plan, out_root: str | Path, write_500hz: bool = True, write_bag: bool = True) -> FlightLayout:
    """Write ``csv_raw/``, ``<name>_cam_ts_sync.csv``, ``<name>_500hz_freq_sync.csv`` and
    ``ros2bag_<name>/`` (when rosbags is installed) of a flight plan; returns the layout."""
    layout = FlightLayout.of(out_root, plan.config.flight_name)
    layout.dir.mkdir(parents=True, exist_ok=True)
    raw = raw_streams_from_plan(plan)
    write_raw(layout, raw)
    _write_csv(sync_raw(raw, "cam"), layout.csv_cam)
    if write_500hz and len(raw.camera) >= 2:
        _write_csv(sync_raw(raw, "500hz"), layout.csv_500hz)
    if write_bag:
        from gatepose.ros.tii_bag import write_tii_bag

        try:
            write_tii_bag(raw, layout.bag_dir, overwrite=True)
        except ImportError as e:  # MissingDependencyError: rosbags is an optional dependency
            log.warning("%s not written: %s", layout.bag_dir.name, e)
    return layout
