"""gatepose.ros: ROS 2 bags (rosbags, no ROS install) and the detector/mapper nodes.

- :mod:`gatepose.ros.logic`: ``DetectorLogic``, ``MapperLogic`` (plain Python, no ROS).
- :mod:`gatepose.ros.msgs`: message definitions (``ros/msg/<package>/*.msg``), the
  rosbags typestore and conversions between gatepose containers and messages.
- :mod:`gatepose.ros.bags`: ``export_bag``, ``process_bag``, ``read_bag_messages``.
- :mod:`gatepose.ros.nodes`: the rclpy nodes (``gatepose-ros detector|mapper``); rclpy
  is imported only inside its functions.

Nothing is imported here: importing ``gatepose.ros`` loads neither rosbags nor rclpy.
"""
