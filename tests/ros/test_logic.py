"""Node logic without ROS: DetectorLogic (image -> detections + PnP) and MapperLogic (sync + map)."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose import geometry as geo
from gatepose.camera import Camera
from gatepose.containers import Detection, GatePose
from gatepose.errors import ConfigError, InputError
from gatepose.gate import GateModel
from gatepose.mapping.paper import PaperMapper
from gatepose.ros.logic import DetectorLogic, FrameDetections, MapperLogic, SyncConfig

CAM = Camera.preset("tii-ellipse-lemniscate")
GM = GateModel()
MS = 1_000_000  # ns per ms


def _T_c_g(x=0.3, y=-0.2, z=6.0, yaw=0.2):
    # gate in front of the camera: gate normal (x_g) along the camera's +z, gate up = camera -y
    R_c_g0 = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    return geo.se3(R_c_g0 @ geo.rpy_to_matrix([0.0, 0.0, yaw]), [x, y, z])


class ProjectingDetector:
    """Returns the projection of known gates (an independent reference for PnP)."""

    def __init__(self, T_c_g_list, conf=(0.9, 0.9, 0.9, 0.9)):
        self.T = T_c_g_list
        self.conf = conf
        self.calls = 0

    def detect(self, image_bgr):
        self.calls += 1
        out = []
        for T in self.T:
            px, ok = CAM.project(geo.transform_points(T, GM.inner_corners()))
            assert ok.all()
            out.append(Detection([*px.min(0), *px.max(0)], 0.8, px, self.conf))
        return out


def test_detector_logic_recovers_projected_gate_poses():
    Ts = [_T_c_g(), _T_c_g(x=-1.0, z=9.0, yaw=-0.3)]
    logic = DetectorLogic(ProjectingDetector(Ts), CAM, GM)
    frame = logic.process(np.zeros((480, 640, 3), np.uint8), 123 * MS)
    assert isinstance(frame, FrameDetections) and frame.stamp_ns == 123 * MS
    assert frame.image_size == (640, 480) and len(frame) == 2
    for pose, T in zip(frame.poses, Ts):
        assert pose.ok
        dt, dr = geo.gate_pose_distance(pose.T_c_g, T)
        assert dt < 1e-6 and dr < 1e-6


def test_detector_logic_low_corner_confidence_rejects_pose():
    # PnP needs all four corners visible (thesis Algorithm 1): one at 0.2 < kpt_conf 0.5
    logic = DetectorLogic(ProjectingDetector([_T_c_g()], conf=(0.9, 0.2, 0.9, 0.9)), CAM, GM)
    frame = logic.process(np.zeros((480, 640, 3), np.uint8), 0)
    assert len(frame) == 1 and not frame.poses[0].ok
    assert frame.poses[0].reason == "fewer than 4 visible corners"
    relaxed = DetectorLogic(ProjectingDetector([_T_c_g()], conf=(0.9, 0.2, 0.9, 0.9)), CAM, GM, kpt_conf=0.1)
    assert relaxed.process(np.zeros((480, 640, 3), np.uint8), 0).poses[0].ok


@pytest.mark.parametrize("shape", [(240, 320, 3), (480, 641, 3)])
def test_detector_logic_rejects_image_of_other_size(shape):
    logic = DetectorLogic(ProjectingDetector([]), CAM, GM)
    with pytest.raises(InputError, match="calibration"):
        logic.process(np.zeros(shape, np.uint8), 0)


def test_detector_logic_bad_refine_mode():
    with pytest.raises(ConfigError):
        DetectorLogic(ProjectingDetector([]), CAM, GM, refine="sharpen")


def test_detector_logic_from_config_equals_the_pipeline_and_passes_threads(recorded_refiner):
    from gatepose.runtime.config import DetectorConfig, PipelineConfig, RefinementConfig

    seen = recorded_refiner
    Ts = [_T_c_g()]
    config = PipelineConfig(detector=DetectorConfig(threads=1, kpt_conf=0.3), refine=RefinementConfig(mode="crop"))
    logic = DetectorLogic.from_config(ProjectingDetector(Ts), CAM, config, GM)
    assert seen["mode"] == "crop" and seen["threads"] == 1 and logic.refine == "crop"
    frame = logic.process(np.zeros((480, 640, 3), np.uint8), 0)
    assert frame.poses[0].ok and geo.gate_pose_distance(frame.poses[0].T_c_g, Ts[0])[0] < 1e-6
    # the config's corner threshold, not the default 0.5
    low = DetectorLogic.from_config(ProjectingDetector(Ts, conf=(0.9, 0.4, 0.9, 0.9)), CAM, config, GM)
    assert low.process(np.zeros((480, 640, 3), np.uint8), 0).poses[0].ok


# --------------------------------------------------------------------------- mapper
T_B_C = geo.se3(geo.rpy_to_matrix([0.1, -0.9, 0.05]), [0.1, 0.0, 0.05])


def _body(k):
    """A body pose at step k (moving along x, turning about z)."""
    return geo.se3(geo.rpy_to_matrix([0.0, 0.0, 0.05 * k]), [0.5 * k, 0.1 * k, 1.5])


def _frame(k, stamp_ns):
    T = _T_c_g(x=0.1 * np.sin(k), z=6.0 + 0.05 * k)
    det = Detection([0, 0, 1, 1], 0.9, np.zeros((4, 2)), np.ones(4))
    return FrameDetections(stamp_ns, [det, det], [GatePose(T), GatePose.rejected("test")])


def _reference_map(T_w_b_list, frames):
    m = PaperMapper()
    for T_w_b, fr in zip(T_w_b_list, frames):
        m.update(T_w_b @ T_B_C, list(fr.poses))
    return m.gates


def _same_map(a, b, tol=1e-12):
    assert len(a) == len(b)
    for g, h in zip(a, b):
        assert g.hits == h.hits
        np.testing.assert_allclose(g.T_w_g, h.T_w_g, atol=tol)


@pytest.mark.parametrize("order", ["state-first", "detection-first", "states-all-first"])
def test_mapper_logic_exact_stamps_equal_direct_mapper(order):
    n = 12
    stamps = [1_000 * MS + k * 8 * MS for k in range(n)]
    frames = [_frame(k, stamps[k]) for k in range(n)]
    logic = MapperLogic(PaperMapper(), T_B_C, SyncConfig(mode="interpolate", tolerance_s=0.002))
    updates = []
    if order == "states-all-first":
        for k in range(n):
            updates += logic.add_state(stamps[k], _body(k))
        for k in range(n):
            updates += logic.add_detections(frames[k])
    else:
        for k in range(n):
            if order == "state-first":
                updates += logic.add_state(stamps[k], _body(k))
                updates += logic.add_detections(frames[k])
            else:
                updates += logic.add_detections(frames[k])
                updates += logic.add_state(stamps[k], _body(k))
    updates += logic.flush()
    assert [u.stamp_ns for u in updates] == stamps
    assert all(u.n_poses == 1 for u in updates)
    for k, u in enumerate(updates):
        np.testing.assert_allclose(u.T_w_c, _body(k) @ T_B_C, atol=1e-12)
    _same_map(logic.gates, _reference_map([_body(k) for k in range(n)], frames))
    assert logic.n_updates == n and logic.n_unsynced == 0 and logic.n_pending == 0


def test_mapper_logic_interpolates_between_states():
    # states 10 ms apart, detection in the middle: translation midpoint, half the yaw
    A = geo.se3(geo.rpy_to_matrix([0, 0, 0.0]), [0.0, 0.0, 1.0])
    B = geo.se3(geo.rpy_to_matrix([0, 0, 0.2]), [1.0, 2.0, 1.0])
    logic = MapperLogic(PaperMapper(), T_B_C, SyncConfig(mode="interpolate", tolerance_s=0.01))
    logic.add_state(0, A)
    assert logic.add_detections(_frame(0, 5 * MS)) == []  # waits for a later state
    (u,) = logic.add_state(10 * MS, B)
    expected = geo.se3(geo.rpy_to_matrix([0, 0, 0.1]), [0.5, 1.0, 1.0]) @ T_B_C
    np.testing.assert_allclose(u.T_w_c, expected, atol=1e-12)


def test_mapper_logic_nearest_and_tolerance():
    A = _body(0)
    B = _body(5)
    logic = MapperLogic(PaperMapper(), T_B_C, SyncConfig(mode="nearest", tolerance_s=0.004))
    logic.add_state(0, A)
    logic.add_state(10 * MS, B)
    (u,) = logic.add_detections(_frame(0, 7 * MS))  # 3 ms from B, 7 ms from A
    np.testing.assert_allclose(u.T_w_c, B @ T_B_C, atol=1e-12)
    assert logic.add_detections(_frame(1, 5 * MS)) == []  # 5 ms from both: beyond 4 ms
    assert logic.n_unsynced == 1 and logic.n_updates == 1
    # interpolate mode falls back to the nearest state when one side is too far
    il = MapperLogic(PaperMapper(), T_B_C, SyncConfig(mode="interpolate", tolerance_s=0.004))
    il.add_state(0, A)
    il.add_state(10 * MS, B)
    (u,) = il.add_detections(_frame(0, 8 * MS))
    np.testing.assert_allclose(u.T_w_c, B @ T_B_C, atol=1e-12)


def test_mapper_logic_wait_expires_and_flush():
    logic = MapperLogic(PaperMapper(), T_B_C, SyncConfig(mode="interpolate", tolerance_s=0.02,
                                                             max_wait_s=0.05))
    logic.add_state(0, _body(0))
    assert logic.add_detections(_frame(0, 10 * MS)) == []
    assert logic.n_pending == 1
    # a later detection 60 ms on: the first has waited longer than max_wait, uses the nearest
    ups = logic.add_detections(_frame(1, 70 * MS))
    assert [u.stamp_ns for u in ups] == [10 * MS]
    np.testing.assert_allclose(ups[0].T_w_c, _body(0) @ T_B_C, atol=1e-12)
    assert logic.n_pending == 1
    assert logic.flush() == [] and logic.n_unsynced == 1  # 70 ms from the only state


def test_mapper_logic_ignores_non_finite_state_and_validates():
    logic = MapperLogic(PaperMapper(), T_B_C)
    assert logic.add_state(0, np.full((4, 4), np.nan)) == []
    assert logic.n_states == 0
    with pytest.raises(ConfigError):
        MapperLogic(PaperMapper(), np.eye(3))
    with pytest.raises(ConfigError):
        SyncConfig(mode="latest")
    m = MapperLogic.from_kind("track", T_B_C)
    assert m.mapper.name == "track"
    with pytest.raises(ConfigError):
        MapperLogic.from_kind("kalman", T_B_C)


def test_sync_time_offset_takes_the_later_state():
    """A calibration's time offset: the image at stamp t uses the state at t + offset."""
    import numpy as np

    from gatepose import geometry as geo
    from gatepose.ros.logic import FrameDetections, MapperLogic, SyncConfig

    logic = MapperLogic.from_kind("track", np.eye(4), SyncConfig(time_offset_s=0.005))
    for ms in (0, 10):
        logic.add_state(ms * 1_000_000, geo.se3(np.eye(3), [ms / 1000.0, 0.0, 0.0]))
    ups = logic.add_detections(FrameDetections(0, (), ())) + logic.flush()
    assert len(ups) == 1 and np.isclose(ups[0].T_w_c[0, 3], 0.005)  # halfway: 5 ms later
