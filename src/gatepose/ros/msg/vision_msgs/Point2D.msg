# vision_msgs/Point2D (vision_msgs 4.x, ROS 2 Humble/Jazzy): a point in image pixels.
float64 x
float64 y
