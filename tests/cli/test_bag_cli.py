"""``gatepose bag export|process|info`` through the CLI entry point."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gatepose.cli.main import main
from gatepose.ros import bags


@pytest.fixture(scope="module")
def small_flight(tmp_path_factory):
    from tests.factories import make_flight_dir

    return make_flight_dir(tmp_path_factory.mktemp("cli_flight"), n_frames=6, with_images=True)


def test_export_info_json(small_flight, tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["bag", "export", str(small_flight), "--out", str(out), "--format", "sqlite3",
                 "--compressed", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["storage"] == "sqlite3" and res["n_images"] == 6 and res["compressed"] is True
    assert res["topics"][bags.TOPICS["compressed_image"]] == 6
    assert list(out.glob("*.db3")) and (out / "metadata.yaml").exists()
    assert main(["bag", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["topics"]["/drone/pose"] == {"type": "geometry_msgs/msg/PoseStamped", "messages": 6}


def test_process_errors_are_one_line(small_flight, tmp_path, capsys):
    bag = tmp_path / "b.mcap"
    assert main(["bag", "export", str(small_flight), "--out", str(bag)]) == 0
    capsys.readouterr()
    rc = main(["bag", "process", str(bag), "--model", "m.onnx", "--out", str(tmp_path / "o.mcap"),
               "--pose-topic", "/odom"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "no topic '/odom'" in err and "/drone/pose (geometry_msgs/msg/PoseStamped, 6 msgs)" in err
    rc = main(["bag", "process", str(bag), "--model", str(tmp_path / "m.onnx"), "--out", str(tmp_path / "o.mcap")])
    assert rc == 2 and "model file not found" in capsys.readouterr().err
    assert main(["bag", "export", str(small_flight), "--out", str(bag)]) == 2
    assert "exists already" in capsys.readouterr().err
    assert main(["bag", "info", str(tmp_path / "none.mcap")]) == 2
    assert not (tmp_path / "o.mcap").exists()


def _calibration_file(path, flight_name: str, offset_s: float):
    """A calibration file in ``gatepose calibrate``'s layout (drone_to_camera.json + camera
    calibration + time_offset_s): the flight's mount turned by 0.5 deg and moved by 5 mm,
    fx 0.5 % longer."""
    from gatepose import geometry as geo
    from gatepose.dataset.tii import camera_for_flight, load_T_b_c

    T = load_T_b_c(flight_name=flight_name) @ geo.se3(geo.axis_angle_to_matrix(np.radians([0.5, 0, 0])),
                                                       [0.005, 0, 0])
    cam = camera_for_flight(flight_name)
    K = cam.K.copy()
    K[0, 0] *= 1.005
    q = geo.matrix_to_quat_wxyz(T[:3, :3])
    path.write_text(json.dumps({
        "translation": dict(zip("xyz", T[:3, 3].tolist())), "rotation": {"ellipse": dict(zip("wxyz", q.tolist()))},
        "mtx": K.tolist(), "dist": [cam.dist.tolist()], "width": cam.width, "height": cam.height,
        "time_offset_s": offset_s}))
    return T, K


def test_export_with_calibration_writes_its_mount_camera_and_stamps(small_flight, tmp_path):
    from gatepose.dataset.tii import read_flight
    from gatepose.ros import msgs as M

    T, K = _calibration_file(tmp_path / "calib.json", small_flight.name, 0.004)
    bag = tmp_path / "b.mcap"
    assert main(["bag", "export", str(small_flight), "--out", str(bag), "--calibration", str(tmp_path / "calib.json")]) == 0
    flight = read_flight(small_flight, read_labels=False)
    msgs = bags.read_bag_messages(bag, [bags.TOPICS["image"], bags.TOPICS["camera_info"], bags.TOPICS["drone_pose"],
                                        bags.TOPICS["tf_static"]])
    csv_ns = [int(t) * 1000 for t in flight.timestamps_us]
    for topic in (bags.TOPICS["image"], bags.TOPICS["camera_info"]):
        got = [(t, M.stamp_ns(m.header.stamp)) for tp, t, m in msgs if tp == topic]
        assert got == [(ns + 4_000_000, ns + 4_000_000) for ns in csv_ns]  # on the MoCap's clock
    assert [t for tp, t, _ in msgs if tp == bags.TOPICS["drone_pose"]] == csv_ns  # the state as it was
    info = next(m for tp, _, m in msgs if tp == bags.TOPICS["camera_info"])
    np.testing.assert_allclose(np.asarray(info.k).reshape(3, 3), K)
    (static,) = [m for tp, _, m in msgs if tp == bags.TOPICS["tf_static"]]
    np.testing.assert_allclose(M.T_from_pose(static.transforms[0].transform), T, atol=1e-9)


def test_process_with_calibration_equals_a_bag_exported_with_it(tmp_path, capsys):
    """``bag process --calibration`` on a raw bag (offset applied when pairing image and
    state, the file's camera and mount) gives the map of a plain ``bag process`` of the bag
    ``bag export --calibration`` wrote (images re-stamped, its camera_info and /tf_static)."""
    from tests.factories import make_flight_dir
    from tests.ros.conftest import TINY_ONNX, draw_flight_gates

    flight = make_flight_dir(tmp_path / "f", n_frames=40, with_images=True)
    draw_flight_gates(flight)
    calib = tmp_path / "calib.json"
    _calibration_file(calib, flight.name, 0.003)
    runs = {}
    for name, export_extra, process_extra in (("process", [], ["--calibration", str(calib)]),
                                              ("export", ["--calibration", str(calib)], []), ("plain", [], [])):
        bag = tmp_path / f"{name}.mcap"
        assert main(["bag", "export", str(flight), "--out", str(bag), *export_extra]) == 0
        capsys.readouterr()
        assert main(["bag", "process", str(bag), "--model", str(TINY_ONNX), "--conf", "0.1", "--mapper", "paper", "--out",
                     str(tmp_path / f"{name}_out.mcap"), "--json", *process_extra]) == 0
        runs[name] = json.loads(capsys.readouterr().out)
    a, b = runs["process"], runs["export"]
    assert a["n_unsynced"] == b["n_unsynced"] == 0 and a["n_poses_ok"] == b["n_poses_ok"] > 0
    assert len(a["final_map"]) == len(b["final_map"]) > 0
    for ga, gb in zip(a["final_map"], b["final_map"]):
        np.testing.assert_allclose(ga["T_w_g"], gb["T_w_g"], atol=1e-6)
    # and the calibration matters: without it the map lies elsewhere
    plain = np.array([g["T_w_g"] for g in runs["plain"]["final_map"]])
    assert plain.shape == np.shape([g["T_w_g"] for g in a["final_map"]])
    assert np.abs(plain[:, :3, 3] - np.array([g["T_w_g"] for g in a["final_map"]])[:, :3, 3]).max() > 1e-3
