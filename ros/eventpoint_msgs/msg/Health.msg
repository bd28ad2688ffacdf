# /eventpoint/<camera>/health: whether the daemon keeps up, at every heartbeat
# (stats.period_s), as on the zenoh health topic (docs/consumer.md).
# header.stamp: the heartbeat's wall time; header.frame_id: the camera.
std_msgs/Header header
# Layout version of the EventPoint messages.
uint32 version
# The heartbeat's number.
uint64 seq
# When the message was made, ns since the Unix epoch (the daemon's clock).
uint64 wall_time_ns
# "ok": every frame on time, nothing shed; "degraded": work shed or frames late, none
# lost; "overloaded": frames or events lost, or far behind the sensor.
string state
# Why, in words (empty when ok).
string[] reasons
