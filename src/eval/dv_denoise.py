# dv-processing's BackgroundActivityNoiseFilter on a stream `eventpoint eval denoise`
# wrote: argv = events file (13-byte records: t i64, x u16, y u16, p u8), width, height,
# window µs, mask file to write (one byte an event: 1 kept). Prints the filter's own time
# (the stream fed in packets of 10 000 events, as a camera driver hands them on) as JSON.
import datetime
import json
import sys
import time

import dv_processing as dv
import numpy as np

events_path, width, height, window_us, mask_path = sys.argv[1:6]
records = np.fromfile(events_path, dtype=np.dtype([("t", "<i8"), ("x", "<u2"), ("y", "<u2"), ("p", "u1")]))
noise_filter = dv.noise.BackgroundActivityNoiseFilter(
    (int(width), int(height)), backgroundActivityDuration=datetime.timedelta(microseconds=int(window_us))
)
PACKET = 10_000
seconds = 0.0
kept = []
for start in range(0, len(records), PACKET):
    store = dv.EventStore()
    for t, x, y, p in records[start : start + PACKET].tolist():
        store.push_back(t, x, y, bool(p))
    began = time.perf_counter()
    noise_filter.accept(store)
    out = noise_filter.generateEvents()
    seconds += time.perf_counter() - began
    kept.append(out.numpy())
kept = np.concatenate(kept) if kept else np.zeros(0)
# The filter passes a subsequence of its input: walk both in order to mark what it kept.
mask = np.zeros(len(records), dtype=np.uint8)
j = 0
out_t, out_x, out_y = kept["timestamp"].tolist(), kept["x"].tolist(), kept["y"].tolist()
in_t, in_x, in_y = records["t"].tolist(), records["x"].tolist(), records["y"].tolist()
for i in range(len(records)):
    if j < len(out_t) and out_t[j] == in_t[i] and out_x[j] == in_x[i] and out_y[j] == in_y[i]:
        mask[i] = 1
        j += 1
if j != len(out_t):
    sys.exit(f"dv-processing returned {len(out_t)} events, {j} of them found in its input in order")
mask.tofile(mask_path)
print(json.dumps({"seconds": seconds, "kept": int(mask.sum())}))
