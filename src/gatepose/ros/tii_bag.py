"""``ros2bag_<flight>/`` as the TII dataset has it: a sqlite3 bag of the flight controller's
and the MoCap's streams in the real ``drone_racing_msgs`` types (no images), written with
rosbags from a flight's ``csv_raw/`` tables (:class:`gatepose.dataset.tii_raw.RawStreams`).

Topics: :data:`gatepose.ros.topics.TII_TOPICS`. Each message's ``timestamp`` is the row's
µs stamp, the bag time the same in ns. ``DroneState.velocity`` is the MoCap velocity of
:func:`gatepose.dataset.tii_raw.mocap_velocities` (linear and angular, world frame).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gatepose import geometry as geo
from gatepose.dataset.tii_raw import RAW_CHANNEL_COLUMNS, RawStreams, mocap_velocities
from gatepose.ros import msgs as M
from gatepose.ros.topics import TII_TOPICS

__all__ = ["write_tii_bag"]


def _rows(raw: RawStreams, f: Any) -> list[tuple[int, str, Any]]:
    """(ns, key of TII_TOPICS, message) of every row of the raw streams."""
    out = []
    imu = raw.imu
    for ts, *v in imu[["timestamp", "accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"]].itertuples(
            index=False):
        out.append((int(ts), "imu", f.new(TII_TOPICS["imu"][1], timestamp=int(ts), **dict(zip(
            ("accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"), map(float, v))))))
    for ts, vbat in raw.battery[["timestamp", "vbat"]].itertuples(index=False):
        out.append((int(ts), "battery", f.new(TII_TOPICS["battery"][1], timestamp=int(ts), vbat=float(vbat))))
    th = raw.motors_thrust[[f"thrust[{i}]" for i in range(4)]].to_numpy(np.float32)
    for ts, v in zip(raw.motors_thrust["timestamp"].to_numpy(np.int64), th):
        out.append((int(ts), "motors_thrust", f.new(TII_TOPICS["motors_thrust"][1], timestamp=int(ts), thrust=v.copy())))
    ch = np.clip(raw.channels[RAW_CHANNEL_COLUMNS].to_numpy(), 0, 65535).astype(np.uint16)
    for ts, v in zip(raw.channels["timestamp"].to_numpy(np.int64), ch):
        out.append((int(ts), "channels", f.new(TII_TOPICS["channels"][1], timestamp=int(ts), channels=v.copy())))
    mo = raw.mocap
    lin, ang = mocap_velocities(mo)
    R = geo.rotation_from_column_major(mo[[f"drone_rot[{k}]" for k in range(9)]].to_numpy(float))
    T = geo.se3(R, mo[[f"drone_{a}" for a in "xyz"]].to_numpy(float))
    for k, ts in enumerate(mo["timestamp"].to_numpy(np.int64)):
        out.append((int(ts), "drone_state", M.drone_state_msg(f, int(ts), T[k], lin[k], ang[k])))
    return out


def write_tii_bag(raw: RawStreams, out: str | Path, *, distro: str = "humble", overwrite: bool = False) -> dict:
    """Write the raw streams as a sqlite3 bag directory ``out``; returns messages per topic.

    Raises MissingDependencyError without rosbags, InputError when ``out`` exists and not
    ``overwrite``. Atomic: written under a temporary name, renamed when complete.
    """
    from gatepose.ros.bag_write import BagOut as _Out, atomic_bag as _atomic_bag

    store = M.build_typestore(distro)
    f = M.RosbagsFactory(store)
    rows = sorted(_rows(raw, f), key=lambda r: r[0])
    with _atomic_bag(Path(out), "sqlite3", overwrite) as writer:
        o = _Out(writer, store)
        for topic, typ in TII_TOPICS.values():
            o.add(topic, typ)
        for ts_us, key, msg in rows:
            o.write(TII_TOPICS[key][0], ts_us * 1000, msg)
        return dict(o.counts)
