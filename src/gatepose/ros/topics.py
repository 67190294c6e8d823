"""Default ROS topic names and frame ids: one table for the bag tools and the nodes.

``{i}`` is the gate id of the CSV's ``gate{i}_*`` columns. Frames: world (MoCap), body
(FLU at the IMU), camera (optical: x right, y down, z forward). See ``docs/ros2.md``.
"""

from __future__ import annotations

__all__ = ["TOPICS", "FRAMES", "TII_TOPICS"]

#: Default topic names.
TOPICS = {
    "image": "/camera/image_raw",
    "compressed_image": "/camera/image_raw/compressed",
    "camera_info": "/camera/camera_info",
    "imu": "/imu",
    "drone_pose": "/drone/pose",
    "gate_pose": "/gates/gate{i}/pose",
    "tf": "/tf",
    "tf_static": "/tf_static",
    "detections": "/gatepose/detections",
    "gate_poses": "/gatepose/gate_poses",
    "map": "/gatepose/map",
    "gate_map": "/gatepose/gate_map",
    "markers": "/gatepose/map_markers",
    "image_markers": "/gatepose/image_markers",
}
#: Frame ids.
FRAMES = {"world": "world", "body": "base_link", "camera": "camera", "gate": "gate{i}"}

#: Topics and ``drone_racing_msgs`` types of the dataset's ``ros2bag_<flight>/`` as gatepose
#: writes it. ``/sensors/imu`` and ``/perception/drone_state`` are the names TII's
#: ``create_std_bag.py`` reads; the other three are ours (the released bags' names for
#: them are not published; ``csv_raw/ros2bag_dump/`` holds the same streams as CSV).
TII_TOPICS = {
    "imu": ("/sensors/imu", "drone_racing_msgs/msg/SensorImu"),
    "drone_state": ("/perception/drone_state", "drone_racing_msgs/msg/DroneState"),
    "battery": ("/sensors/battery", "drone_racing_msgs/msg/SensorBattery"),
    "motors_thrust": ("/actuators/motors_thrust", "drone_racing_msgs/msg/SetpointMotorsThrust"),
    "channels": ("/actuators/rc_channels", "drone_racing_msgs/msg/RcChannels"),
}
