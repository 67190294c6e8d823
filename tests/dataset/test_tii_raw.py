"""csv_raw/ streams and their synchronisation into the two sync CSVs (hand-computed cases,
SciPy's SLERP), and the simulator's csv_raw/ + ros2bag_<flight>/ reproducing its CSVs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation, Slerp

from gatepose import geometry as geo
from gatepose.dataset import tii, tii_raw
from gatepose.dataset.tii_table import IMU_COLUMNS, THRUST_COLUMNS
from gatepose.errors import InputError

T0 = 1_700_000_000_000_000


def _raw(n_mocap=5):
    """Hand-built raw streams: 3 frames at 0, 10, 20 ms; signals at 0, 8, 16, 24 ms; MoCap every 6 ms."""
    cam = pd.DataFrame({"timestamp": T0 + np.array([0, 10_000, 20_000]), "filename": ["a.jpg", "b.jpg", "c.jpg"]})
    ts = T0 + np.array([0, 8_000, 16_000, 24_000])
    sig = {c: np.array([0.0, 0.8, 1.6, 2.4]) for c in tii.column_order([])}
    sig.update({"roll": np.array([1500, 1600, 1500, 1500]), "vbat": np.array([16.0, 15.0, 14.0, 13.0])})
    tm = T0 + 6_000 * np.arange(n_mocap)
    yaw = np.radians(10.0) * np.arange(n_mocap)
    R = Rotation.from_euler("z", yaw[:, None]).as_matrix()
    T_b = geo.se3(R, np.c_[np.arange(n_mocap) * 0.06, np.zeros(n_mocap), np.full(n_mocap, 1.0)])
    T_g = np.broadcast_to(geo.se3(np.eye(3), [5.0, 0.0, 1.5]), (n_mocap, 1, 4, 4))
    mk = np.broadcast_to(np.arange(12.0).reshape(4, 3), (n_mocap, 1, 4, 3))
    return tii_raw.RawStreams(
        camera=cam, imu=tii_raw.signal_table(ts, IMU_COLUMNS, sig, {}),
        motors_thrust=tii_raw.signal_table(ts, THRUST_COLUMNS, sig, {}),
        channels=tii_raw.signal_table(ts, tii_raw.RAW_CHANNEL_COLUMNS, sig, {c: 1000 for c in tii_raw.RAW_CHANNEL_COLUMNS}),
        battery=tii_raw.signal_table(ts, ["vbat"], sig, {}),
        mocap=tii_raw.mocap_table(tm, T_b, np.full(n_mocap, 5e-4), T_g, [3]),
        gate_corners=tii_raw.gate_corners_table(tm, mk, [3])), R, yaw


def test_sync_by_hand():
    raw, R, yaw = _raw()
    cam = tii_raw.sync_raw(raw, "cam")
    assert list(cam.columns) == tii.column_order([3])
    assert cam["img_filename"].tolist() == ["a.jpg", "b.jpg", "c.jpg"]
    np.testing.assert_allclose(cam["elapsed_time"], [0.0, 0.01, 0.02])
    np.testing.assert_allclose(cam["accel_x"], [0.0, 1.0, 2.0])  # 0.8 per 8 ms, linear
    # RC channels are truncated to integers (1600 at 8 ms, 1500 at 16 ms: 1575 at 10 ms)
    assert cam["channels_roll"].tolist() == [1500, 1575, 1500] and cam["aux1"].tolist() == [0, 1, 2]
    np.testing.assert_allclose(cam["drone_x"], [0.0, 0.1, 0.2])
    # SLERP between the MoCap rows at 6 and 12 ms for the frame at 10 ms (SciPy as the reference)
    ref = Slerp([0, 6, 12, 18, 24], Rotation.from_matrix(R))([10.0]).as_matrix()[0]
    got = geo.rotation_from_column_major(cam[[f"drone_rot[{k}]" for k in range(9)]].to_numpy())[1]
    np.testing.assert_allclose(got, ref, atol=1e-12)
    np.testing.assert_allclose(cam["drone_yaw"], np.radians([0.0, 100 / 6, 200 / 6]), atol=1e-12)  # linear too
    # velocities: low-passed finite differences of the raw MoCap rows (10 m/s in x)
    lin, ang = tii_raw.mocap_velocities(raw.mocap)
    dt = 0.006
    b = np.exp(-2 * np.pi * 100 * dt)
    v = [0.0]
    for _ in range(4):
        v.append(b * v[-1] + (1 - b) * 10.0)
    np.testing.assert_allclose(lin[:, 0], v)
    rate = np.radians(10.0) / dt  # yaw rate: the skew part of dR/dt R^T ~ rate (finite difference)
    assert ang[0].tolist() == [0, 0, 0] and np.allclose(ang[1:, 2], rate, rtol=0.01) and np.allclose(ang[1:, :2], 0)
    np.testing.assert_allclose(cam["drone_velocity_linear_x"], np.interp([0, 10, 20], [0, 6, 12, 18, 24], v))
    hz = tii_raw.sync_raw(raw, "500hz")
    assert hz["timestamp"].tolist() == (T0 + np.arange(0, 20_000, 2_000)).tolist()  # last camera time excluded
    assert hz["img_filename"].tolist() == ["a.jpg"] * 3 + ["b.jpg"] * 5 + ["c.jpg"] * 2
    np.testing.assert_allclose(hz["vbat"], 16.0 - np.arange(10) * 0.25)


def test_extrapolation_and_write_read(tmp_path):
    raw, _, _ = _raw(n_mocap=3)  # MoCap ends at 12 ms: positions are extrapolated, rotations held
    cam = tii_raw.sync_raw(raw, "cam")
    np.testing.assert_allclose(cam["drone_x"], [0.0, 0.1, 0.2])
    layout = tii.FlightLayout.of(tmp_path, "flight-01a-ellipse")
    paths = tii_raw.write_raw(layout, raw)
    assert [p.relative_to(layout.dir).as_posix() for p in paths] == [
        "csv_raw/camera_flight-01a-ellipse.csv", "csv_raw/ros2bag_dump/imu_flight-01a-ellipse.csv",
        "csv_raw/ros2bag_dump/motors_thrust_flight-01a-ellipse.csv",
        "csv_raw/ros2bag_dump/channels_flight-01a-ellipse.csv", "csv_raw/ros2bag_dump/battery_flight-01a-ellipse.csv",
        "csv_raw/mocap_flight-01a-ellipse.csv", "csv_raw/gate_corners_flight-01a-ellipse.csv"]
    back = tii_raw.read_raw(layout.dir)
    pd.testing.assert_frame_equal(tii_raw.sync_raw(back, "cam"), cam)
    paths[3].unlink()
    with pytest.raises(InputError, match="channels_flight-01a-ellipse.csv: raw CSV not found"):
        tii_raw.read_raw(layout.dir)


@pytest.fixture(scope="module")
def sim_flight(tmp_path_factory):
    from gatepose.synth.flight import FlightErrors, FlightSimConfig, simulate_flight
    from gatepose.synth.mocap import MocapConfig

    err = replace(FlightErrors(), mocap=replace(MocapConfig(), dropout_rate_hz=8.0))
    cfg = FlightSimConfig(trajectory="ellipse", duration_s=0.5, speed_scale=0.5, start_s=5.0, seed=3, render=False,
                          progress=False, name="flight-01a-ellipse", errors=err)
    return simulate_flight(tmp_path_factory.mktemp("sim") / "autonomous", cfg).flight_dir


def test_simulated_csvs_are_the_sync_of_their_raw_streams(sim_flight):
    layout = tii.FlightLayout.from_dir(sim_flight)
    raw = tii_raw.read_raw(sim_flight)
    for ref, path in (("cam", layout.csv_cam), ("500hz", layout.csv_500hz)):
        written = pd.read_csv(path)
        pd.testing.assert_frame_equal(tii_raw.sync_raw(raw, ref), written, check_exact=False, rtol=1e-12,
                                      atol=1e-12)
        pose = [f"drone_{a}" for a in "xyz"] + [f"drone_rot[{k}]" for k in range(9)]
        assert not written[pose].isna().any().any()  # no empty pose fields in either CSV
    cam = pd.read_csv(layout.csv_cam)
    assert cam["img_filename"].tolist() == raw.camera["filename"].tolist()
    assert cam["img_filename"][3] == f"00003_{cam['timestamp'][3]}.jpg"


def test_simulated_ros2bag_holds_the_raw_streams(sim_flight):
    from gatepose.ros import bags
    from gatepose.ros.topics import TII_TOPICS

    bag = sim_flight / f"ros2bag_{sim_flight.name}"
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", f"ros2bag_{sim_flight.name}.db3"]
    raw = tii_raw.read_raw(sim_flight)
    with bags.open_bag(bag) as (reader, _):
        topics = bags.bag_topics(reader)
    assert {t: typ for t, (typ, _) in topics.items()} == dict(TII_TOPICS.values())
    msgs = bags.read_bag_messages(bag)
    imu = [m for t, _, m in msgs if t == "/sensors/imu"]
    assert [m.timestamp for m in imu] == raw.imu["timestamp"].tolist()
    np.testing.assert_allclose([m.gyro_z for m in imu], raw.imu["gyro_z"], rtol=1e-6, atol=1e-6)  # float32
    states = [(t, m) for t, _, m in msgs if t == "/perception/drone_state"]
    assert len(states) == len(raw.mocap)
    ts, T = bags.M.state_from_msg(states[5][1])
    assert ts == raw.mocap["timestamp"][5] * 1000
    np.testing.assert_allclose(T[:3, 3], raw.mocap.loc[5, ["drone_x", "drone_y", "drone_z"]].to_numpy(float))
    ch = [m for t, _, m in msgs if t == "/actuators/rc_channels"]
    np.testing.assert_array_equal(ch[0].channels, raw.channels.loc[0, tii_raw.RAW_CHANNEL_COLUMNS].to_numpy(int))
