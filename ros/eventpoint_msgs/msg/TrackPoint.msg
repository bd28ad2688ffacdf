# A live track's point in a frame: carried on from the previous frame by the homography and
# refined on the frame's patches, so that it follows the point the track was born on,
# whether or not a keypoint shows it in this frame.
uint64 track_id
float32 x
float32 y
# The seq of the track's first frame.
uint64 born_seq
# The time (window end) of the track's first frame, sensor µs.
int64 born_t_us
# Frames since the track's first: 0 in it, one more in each frame after.
uint64 age_frames
# The index in keypoints of the keypoint that shows it in this frame, -1 for none.
int32 keypoint
# Frames in a row without a keypoint of its own, this one included (0: it has one).
uint32 missed_frames
# Whether the patches placed it in this frame (else it was born here, or the homography or
# its keypoint alone placed it).
bool refined
# ZNCC of its patches in the previous frame and this one, -1..1 (0 when not refined).
float32 zncc
# For a point a user asked to follow ([tracker] points, eventpoint track --points), its
# index in that list; -1 for a track a keypoint started.
int32 given
