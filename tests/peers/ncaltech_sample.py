#!/usr/bin/env python3
"""An independent N-Caltech101 writer (numpy, from the dataset's documented layout) for
tests/ncaltech.rs: ncaltech_sample.py ROOT writes ROOT/Caltech101/ant/image_0001.bin with
a timestamp-overflow marker (y = 240) among its events, and
ROOT/Caltech101_annotations/ant/annotation_0001.bin, and ROOT/expected.json with what a
reader must find, decoded as the dataset's own reader (eventvision.py) decodes it."""
import json
import os
import sys

import numpy as np

root = sys.argv[1]
rng = np.random.default_rng(5)
n = 3000
t = np.sort(rng.integers(0, 300_000, n)).astype(np.int64)
x = rng.integers(0, 233, n).astype(np.uint8)
y = rng.integers(0, 172, n).astype(np.uint8)
p = rng.integers(0, 2, n).astype(np.uint8)
y[1500] = 240  # a timestamp overflow marker, not an event
rec = np.zeros((n, 5), np.uint8)
rec[:, 0] = x
rec[:, 1] = y
rec[:, 2] = (p << 7) | ((t >> 16) & 0x7F).astype(np.uint8)
rec[:, 3] = (t >> 8) & 0xFF
rec[:, 4] = t & 0xFF
sample = os.path.join(root, "Caltech101", "ant")
os.makedirs(sample, exist_ok=True)
rec.tofile(os.path.join(sample, "image_0001.bin"))

# The reference decoding: every timestamp from the marker on gets 2^13 us more.
ts = t.copy()
ts[1500:] += 2 ** 13
keep = y != 240
expected = {
    "count": int(keep.sum()),
    "sum_t": int(ts[keep].sum()), "sum_x": int(x[keep].astype(np.int64).sum()),
    "sum_y": int(y[keep].astype(np.int64).sum()), "sum_p": int(p[keep].astype(np.int64).sum()),
    "first": [int(ts[0]), int(x[0]), int(y[0]), int(p[0])],
}

ann_dir = os.path.join(root, "Caltech101_annotations", "ant")
os.makedirs(ann_dir, exist_ok=True)
box = np.array([[20, 20], [200, 20], [200, 150], [20, 150]], np.int16)
contour = np.array([[30, 30], [180, 40], [150, 140], [40, 120], [25, 70]], np.int16)
with open(os.path.join(ann_dir, "annotation_0001.bin"), "wb") as f:
    for pts in (box, contour):
        # As MATLAB's fwrite of a 2 x N int16 matrix: rows, cols, then column by column.
        np.array([2, len(pts)], np.int16).tofile(f)
        pts.astype(np.int16).reshape(-1).tofile(f)
expected["bbox"] = box.tolist()
expected["contour"] = contour.tolist()
with open(os.path.join(root, "expected.json"), "w") as f:
    json.dump(expected, f)
