# A drone_racing_msgs-like drone state (reconstructed: pose and twist of the drone).
std_msgs/Header header
geometry_msgs/Pose pose
geometry_msgs/Twist twist
