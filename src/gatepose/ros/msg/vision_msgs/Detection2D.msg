# vision_msgs/Detection2D (vision_msgs 4.x)
std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox2D bbox
string id
