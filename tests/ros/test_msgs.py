"""Message round trips of ``gatepose.ros.msgs``: every converter through CDR bytes and back
(rosbags' serializer, the bytes a bag holds), checked against independent references
(SciPy rotations, the input arrays, hand-computed values)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gatepose.containers import Detection, GatePose, MapGate
from gatepose.geometry import se3
from gatepose.ros import msgs as M

pytest.importorskip("rosbags")

STORE = M.build_typestore()
F = M.RosbagsFactory(STORE)
NS = 1_691_756_159_816_137_123


def _cdr(msg):
    """Serialise and deserialise (what writing a bag and reading it back does)."""
    typ = msg.__msgtype__
    return STORE.deserialize_cdr(STORE.serialize_cdr(msg, typ), typ)


def _T(seed=0):
    rng = np.random.default_rng(seed)
    return se3(Rotation.random(random_state=seed).as_matrix(), rng.normal(0, 3, 3))


def test_normalize_msgtype():
    assert M.normalize_msgtype("geometry_msgs/PoseStamped") == "geometry_msgs/msg/PoseStamped"
    assert M.normalize_msgtype("geometry_msgs/msg/PoseStamped") == "geometry_msgs/msg/PoseStamped"
    assert M.normalize_msgtype("std_srvs/srv/Trigger") == "std_srvs/srv/Trigger"
    assert M.normalize_msgtype("Bare") == "Bare"


def test_stamp_pose_and_quaternion_convention():
    got = _cdr(M.stamp_msg(F, NS))
    assert (got.sec, got.nanosec) == (NS // 10**9, NS % 10**9) and M.stamp_ns(got) == NS
    T = _T(1)
    pose = _cdr(M.pose_msg(F, T))
    q = pose.orientation
    # ROS quaternions are (x, y, z, w), SciPy's scalar-last too
    np.testing.assert_allclose(Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix(), T[:3, :3], atol=1e-12)
    np.testing.assert_allclose([pose.position.x, pose.position.y, pose.position.z], T[:3, 3])
    np.testing.assert_allclose(M.T_from_pose(pose), T, atol=1e-12)
    tr = _cdr(M.transform_msg(F, T))
    np.testing.assert_allclose(M.T_from_pose(tr), T, atol=1e-12)
    zero = F.new("geometry_msgs/msg/Pose")
    zero.orientation.w = 0.0
    assert np.isnan(M.T_from_pose(zero)).all()  # no rotation at all: NaN, never a garbage matrix


def test_pose_stamped_tf_and_states():
    T1, T2 = _T(2), _T(3)
    ps = _cdr(M.pose_stamped_msg(F, NS, "world", T1))
    assert ps.header.frame_id == "world"
    stamp, T = M.state_from_msg(ps)
    assert stamp == NS
    np.testing.assert_allclose(T, T1, atol=1e-12)
    tf = _cdr(M.tf_msg(F, NS, [("world", "base_link", T1), ("base_link", "camera", T2)]))
    (s,) = M.states_from_msg(tf, "base_link")
    assert s[0] == NS
    np.testing.assert_allclose(s[1], T1, atol=1e-12)
    odom = F.new("nav_msgs/msg/Odometry", header=M.header_msg(F, NS, "world"))
    odom.pose.pose = M.pose_msg(F, T2)
    np.testing.assert_allclose(M.state_from_msg(_cdr(odom))[1], T2, atol=1e-12)
    with pytest.raises(Exception, match="carries no geometry_msgs/Pose"):
        M.state_from_msg(_cdr(M.imu_msg(F, NS, "b", np.zeros(3), np.zeros(3))))


def test_drone_racing_msgs_drone_state_and_gate_poses():
    T = _T(4)
    v, w = np.array([1.5, -2.0, 0.25]), np.array([0.1, 0.2, -0.3])
    msg = _cdr(M.drone_state_msg(F, 1_691_756_159_816_137, T, v, w))
    assert msg.__msgtype__ == "drone_racing_msgs/msg/DroneState" and msg.timestamp == 1_691_756_159_816_137
    stamp, T_back = M.state_from_msg(msg)  # no header: the µs timestamp, in ns
    assert stamp == 1_691_756_159_816_137_000
    np.testing.assert_allclose(T_back, T, atol=1e-12)
    np.testing.assert_allclose([msg.velocity.linear.x, msg.velocity.linear.y, msg.velocity.linear.z], v)
    np.testing.assert_allclose([msg.velocity.angular.x, msg.velocity.angular.y, msg.velocity.angular.z], w)
    gp = _cdr(F.new("drone_racing_msgs/msg/GatePoses", timestamp=7, size=1.524,
                    poses=[M.pose_msg(F, _T(k)) for k in range(5)]))
    ts, size, T_g = M.gate_poses_from_msg(gp)
    assert ts == 7 and size == pytest.approx(1.524, rel=1e-7) and T_g.shape == (5, 4, 4)
    np.testing.assert_allclose(T_g[3], _T(3), atol=1e-12)


def test_images_and_camera_info():
    import cv2

    from gatepose.camera import Camera

    img = np.random.default_rng(0).integers(0, 255, (48, 64, 3), np.uint8)
    raw = _cdr(M.image_msg(F, img, NS, "camera"))
    assert (raw.encoding, raw.step, raw.height, raw.width) == ("bgr8", 64 * 3, 48, 64)
    np.testing.assert_array_equal(M.image_from_msg(raw), img)
    mono = _cdr(M.image_msg(F, img[..., 1], NS, "camera"))
    np.testing.assert_array_equal(M.image_from_msg(mono), cv2.cvtColor(img[..., 1], cv2.COLOR_GRAY2BGR))
    jpg = cv2.imencode(".jpg", img)[1].tobytes()
    comp = _cdr(M.compressed_image_msg(F, jpg, NS, "camera"))
    assert bytes(comp.data) == jpg and comp.format == "jpeg"
    np.testing.assert_array_equal(M.image_from_msg(comp), cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_COLOR))
    cam = Camera.preset("tii-ellipse-lemniscate")
    info = _cdr(M.camera_info_msg(F, cam, NS, "camera"))
    np.testing.assert_allclose(np.reshape(info.k, (3, 3)), cam.K)
    np.testing.assert_allclose(info.d, cam.dist)
    assert info.distortion_model == "plumb_bob" and (info.width, info.height) == (cam.width, cam.height)
    np.testing.assert_allclose(np.reshape(info.p, (3, 4))[:, :3], cam.K)


def test_imu():
    a, g = np.array([0.5, -0.25, 9.81]), np.array([0.01, -0.02, 0.3])
    msg = _cdr(M.imu_msg(F, NS, "base_link", a, g))
    np.testing.assert_allclose([msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z], a)
    np.testing.assert_allclose([msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z], g)
    assert msg.orientation_covariance[0] == -1.0  # REP 145: no orientation estimate


def _det_pose():
    corners = np.array([[110.4, 60.6], [290.0, 55.0], [295.0, 250.0], [105.0, 255.5]])
    det = Detection([100, 50, 300, 260], 0.8, corners, [0.9, 0.8, 0.7, 0.6])
    return det, GatePose(_T(5), reprojection_error_px=0.75)


def test_detection_array_round_trip():
    det, gp = _det_pose()
    bad = GatePose.rejected("behind the camera")
    msg = _cdr(M.detection_array_msg(F, NS, "camera", [det, det], [gp, bad]))
    dets, poses = M.detections_from_msg(msg)
    np.testing.assert_allclose(dets[0].box_xyxy, det.box_xyxy)
    np.testing.assert_allclose(dets[0].corners_px, det.corners_px)
    np.testing.assert_allclose(dets[0].corner_conf, det.corner_conf)
    assert dets[0].score == pytest.approx(0.8)
    np.testing.assert_allclose(poses[0].T_c_g, gp.T_c_g, atol=1e-12)
    assert poses[0].ok and not poses[1].ok


def test_gate_pose_list_round_trip():
    det, gp = _det_pose()
    msg = _cdr(M.gate_pose_list_msg(F, NS, "camera", [det], [gp], (640, 480)))
    assert msg.timestamp == NS // 1000 and (msg.image_width, msg.image_height) == (640, 480)
    assert M.stamp_ns(msg.header.stamp) == NS
    (g,) = M.gate_pose_list_from_msg(msg)
    np.testing.assert_array_equal(g["corners_px_int"], [[110, 61], [290, 55], [295, 250], [105, 256]])
    np.testing.assert_allclose(g["corners_px"], det.corners_px, rtol=1e-6)  # float32
    np.testing.assert_allclose(g["T_c_g"], gp.T_c_g, atol=1e-5)
    np.testing.assert_allclose(g["box_cxcywh"], [200, 155, 200, 210])
    assert g["pose_valid"] and g["reprojection_error_px"] == pytest.approx(0.75) and g["label"] == "gate"


def test_map_messages_round_trip():
    from gatepose.gate import GateModel

    gates = [MapGate(_T(6), 3), MapGate(_T(7), 11)]
    back = M.map_from_msgs(_cdr(M.gate_map_msg(F, NS, "world", gates)))
    assert [g.hits for g in back] == [3, 11]
    np.testing.assert_allclose(back[1].T_w_g, gates[1].T_w_g, atol=1e-12)
    arr = M.map_from_msgs(_cdr(M.pose_array_msg(F, NS, "world", gates)), hits=[1, 2])
    assert [g.hits for g in arr] == [1, 2]
    corners = GateModel().inner_corners()
    ma = _cdr(M.marker_array_msg(F, NS, "world", gates, corners))
    assert ma.markers[0].action == 3 and len(ma.markers) == 3  # DELETEALL, then one per gate
    pts = np.array([[p.x, p.y, p.z] for p in ma.markers[2].points])
    expect = (gates[1].T_w_g[:3, :3] @ corners.T).T + gates[1].T_w_g[:3, 3]
    np.testing.assert_allclose(pts[:4], expect, atol=1e-12)
    np.testing.assert_allclose(pts[4], expect[0])  # closed loop
    det, _ = _det_pose()
    im = _cdr(M.image_marker_msg(F, NS, "camera", [det]))
    assert len(im.points) == 8 and (im.points[0].x, im.points[1].x) == (det.corners_px[0, 0], det.corners_px[1, 0])
