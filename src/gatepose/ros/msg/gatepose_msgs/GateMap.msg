# The track map: one pose per mapped gate in the world frame (header.frame_id), with
# how many detections support it (hits). poses[i] and hits[i] belong together.
std_msgs/Header header
geometry_msgs/Pose[] poses
uint32[] hits
