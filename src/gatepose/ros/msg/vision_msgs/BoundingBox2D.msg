# vision_msgs/BoundingBox2D (vision_msgs 4.x): box centre and full size, in pixels.
Pose2D center
float64 size_x
float64 size_y
