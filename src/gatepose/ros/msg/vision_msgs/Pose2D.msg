# vision_msgs/Pose2D (vision_msgs 4.x): a 2D pose in image pixels.
Point2D position
float64 theta
