# /eventpoint/<camera>/matches: a frame's matches to the previous frame and the keyframe
# (empty where there was none: the first frame after a start or a clock reset).
std_msgs/Header header
uint32 version
uint64 seq
uint64 wall_time_ns
int64 t_us
MatchSet[<=1] to_previous
MatchSet[<=1] to_keyframe
