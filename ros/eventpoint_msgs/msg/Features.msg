# /eventpoint/<camera>/features: a frame's keypoints, strongest first (docs/consumer.md).
# header.stamp: the frame's time on the ROS clock where its events came from ROS 2 packets
# (their header stamps), else on the event clock (sensor time); header.frame_id: the camera.
std_msgs/Header header
# Layout version of the EventPoint messages.
uint32 version
# The frame's number in the daemon's output; a gap is frames dropped at overload.
uint64 seq
# When the message was made, ns since the Unix epoch (the daemon's clock).
uint64 wall_time_ns
# The frame's window [t0_us, t_us), sensor µs.
int64 t0_us
int64 t_us
# When the keypoints' and tracks' positions hold, sensor µs: the time by which 15 % of the
# window's events had come, where a Tencode frame shows its edges; homographies map
# positions at these times.
int64 features_t_us
uint64 events
# Whether the window was stretched past the configured slicer.window_ms: that held too few
# events to show the scene (t_us - t0_us is its length).
bool window_stretched
# How far behind the sensor's clock the frame was published, ms (from when its newest
# events were made: a live source's receipt, a paced replay's due time); -1 without real
# time (a replay as fast as it reads).
float64 lag_ms
Keypoint[] keypoints
# Every live track's point, oldest track first: the tracks to follow.
TrackPoint[] tracks
# Present when the daemon publishes descriptors ([zenoh] descriptors = true).
Descriptors[<=1] descriptors
