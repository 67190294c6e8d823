# vision_msgs/Detection2DArray (vision_msgs 4.x)
std_msgs/Header header
Detection2D[] detections
