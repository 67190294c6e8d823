# All gates detected in one image (the onboard stack's gate-pose list).
std_msgs/Header header     # stamp of the image, frame_id of the camera (optical frame)
uint64 timestamp           # the image stamp in microseconds
uint32 image_width
uint32 image_height
GatePose[] gates
