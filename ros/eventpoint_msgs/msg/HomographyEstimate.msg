# A homography from an earlier frame's pixels to this frame's: row-major 3x3, empty when
# too few matches agreed on one.
FrameRef earlier
float64[<=9] h
uint64 matches
uint64 inliers
