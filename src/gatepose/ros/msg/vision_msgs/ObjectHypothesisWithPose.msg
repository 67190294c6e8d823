# vision_msgs/ObjectHypothesisWithPose (vision_msgs 4.x)
ObjectHypothesis hypothesis
geometry_msgs/PoseWithCovariance pose
