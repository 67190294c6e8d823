# A drone_racing_msgs-like list of gate poses for one image (reconstructed, see GatePose).
uint64 timestamp           # microseconds
uint32 image_width
uint32 image_height
GatePose[] gates
