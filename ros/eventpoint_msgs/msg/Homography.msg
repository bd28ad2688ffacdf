# /eventpoint/<camera>/homography: the frame's motion from the previous frame and the keyframe.
std_msgs/Header header
uint32 version
uint64 seq
uint64 wall_time_ns
int64 t_us
HomographyEstimate[<=1] to_previous
HomographyEstimate[<=1] to_keyframe
