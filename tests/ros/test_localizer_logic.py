"""The localizer node's logic without ROS: stamps in ns, the start pose, IMU and detections."""

import numpy as np

from gatepose.localization.localizer import LocalizerConfig
from gatepose.ros import nodes
from gatepose.ros.logic import FrameDetections, LocalizerLogic
from tests.localization.helpers import sim_flight


def test_localizer_logic_follows_a_simulated_flight():
    f = sim_flight(start_s=2.0, duration_s=1.0)
    cfg = LocalizerConfig(camera_delay_s=0.0, imu_lowpass_hz=(0.0, 0.0))
    logic = LocalizerLogic(f.gate_map, f.camera, f.T_b_c, f.gate_model, cfg)
    t0 = 1_700_000_000_000_000_000
    ns = lambda t: t0 + int(round(t * 1e9))  # noqa: E731
    assert logic.add_detections(FrameDetections(ns(0.0), [], [])) is None  # not started
    assert logic.set_start(ns(0.0), f.T_w_b[0], f.velocity[0]) and not logic.set_start(ns(0.0), f.T_w_b[0])
    i, errs = 0, []
    for k in range(1, len(f.t_s)):
        while i < len(f.imu.t_s) and f.imu.t_s[i] <= f.t_s[k]:
            logic.add_imu(ns(f.imu.t_s[i]), f.imu.accel_b[i], f.imu.gyro_b[i])
            i += 1
        out = logic.add_detections(FrameDetections(ns(f.t_s[k]), f.detections[k], [None] * len(f.detections[k])))
        assert out.stamp_ns == ns(f.t_s[k]) and out.sigma_m.shape == (3,)
        errs.append(np.linalg.norm(out.T_w_b[:3, 3] - f.T_w_b[k, :3, 3]))
    assert max(errs) < 0.01


def test_localizer_is_a_gatepose_ros_command(capsys):
    assert "map" in nodes.LOCALIZER_PARAMS and nodes.LOCALIZER_PARAMS["imu_topic"] == "/imu"
    try:
        nodes.main(["--help"])
    except SystemExit:
        pass
    assert "localizer" in capsys.readouterr().out
