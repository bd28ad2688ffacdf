# Keypoint i of the earlier frame is keypoint j of this one, at (x, y) in this frame
# (refined when the tracker refines); inlier: kept by the homography's RANSAC.
uint32 i
uint32 j
float32 x
float32 y
bool inlier
