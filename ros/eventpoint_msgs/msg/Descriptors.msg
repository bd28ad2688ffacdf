# Descriptors of a frame's keypoints, row after row (keypoints x dim floats, unit rows).
uint32 dim
float32[] values
