# One keypoint of a frame: pixel centres at integers.
float32 x
float32 y
# Detector probability, 0..1.
float32 score
# Its track: the same id as the keypoint it matched in the previous frame; an id is
# never given to another track.
uint64 track_id
# The seq of the track's first frame.
uint64 born_seq
# The time (window end) of the track's first frame, sensor µs.
int64 born_t_us
# Frames since the track's first: 0 in it, one more in each frame after.
uint64 age_frames
