# One keypoint of a frame: pixel centres at integers.
float32 x
float32 y
# Detector probability, 0..1.
float32 score
# Its track: the same id as the keypoint it matched in the previous frame.
uint64 track_id
