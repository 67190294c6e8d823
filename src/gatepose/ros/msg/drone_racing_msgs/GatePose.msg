# A drone_racing_msgs-like gate pose, RECONSTRUCTED by gatepose from the field
# description of the onboard stack (docs/ros2.md); the real package's field names and
# order may differ: register the real .msg files (--msg-dir) to read real bags.
int32[2] top_left
int32[2] top_right
int32[2] bottom_right
int32[2] bottom_left
float32[3] rotation        # axis-angle of the gate in the camera frame (rad)
float32[3] translation     # gate in the camera frame (m)
float32 center_x
float32 center_y
float32 width
float32 height
string label
