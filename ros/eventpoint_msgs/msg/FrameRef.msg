# An earlier frame: its sequence number and time (window end, sensor µs).
uint64 seq
int64 t_us
