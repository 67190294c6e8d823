# One detected gate in one image: the fields of the onboard stack's gate-pose list
# (thesis 4.5), plus the sub-pixel values gatepose computes.
#
# Frames: pixels follow OpenCV (pixel centres at integer coordinates); the pose is the
# gate frame g (origin at the centre of the inner opening, x = gate normal, y left, z up)
# in the camera frame c (OpenCV optical: x right, y down, z forward).

# Inner corners as seen in the image, rounded to whole pixels: [x, y].
int32[2] top_left
int32[2] top_right
int32[2] bottom_right
int32[2] bottom_left

# Gate pose in the camera frame from PnP: axis-angle of R_c_g (rad) and t_c_g (m).
# Zero when pose_valid is false.
float32[3] rotation
float32[3] translation

# Bounding box centre and size (pixels).
float32 center_x
float32 center_y
float32 width
float32 height

# Class label ("gate") and the detector's box score in [0, 1].
string label
float32 score

# Sub-pixel corners tl, tr, br, bl as [x0, y0, x1, y1, ...] and each corner's
# visibility score in [0, 1] (the pose head's keypoint confidence).
float32[8] corners
float32[4] corner_confidence

# PnP outcome: false when the pose was rejected (then rotation/translation are zero).
bool pose_valid
float32 reprojection_error   # RMS corner reprojection error (pixels), NaN if rejected
