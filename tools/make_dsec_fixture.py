#!/usr/bin/env python3
"""Writes tests/data/dsec_mini.h5, a small file in the DSEC `events.h5` layout
(events/{x,y,t,p} Blosc-Zstd compressed, t_offset, ms_to_idx), and the same events as
tests/data/dsec_mini.csv for comparison. Needs `pip install h5py hdf5plugin numpy`.
The outputs are committed; run this only to change them."""
import os

import h5py
import hdf5plugin
import numpy as np

here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data")
rng = np.random.default_rng(7)
n = 6000
t = np.sort(rng.integers(0, 30_000, n)).astype(np.uint32)
x = rng.integers(0, 640, n).astype(np.uint16)
y = rng.integers(0, 480, n).astype(np.uint16)
p = rng.integers(0, 2, n).astype(np.uint8)
t_offset = 64_000_123
ms_to_idx = np.searchsorted(t, np.arange(0, 31) * 1000).astype(np.uint64)
blosc = hdf5plugin.Blosc(cname="zstd", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE)
with h5py.File(os.path.join(here, "dsec_mini.h5"), "w") as f:
    g = f.create_group("events")
    for name, data in [("x", x), ("y", y), ("t", t), ("p", p)]:
        g.create_dataset(name, data=data, chunks=(1000,), **blosc)
    f.create_dataset("t_offset", data=np.int64(t_offset))
    f.create_dataset("ms_to_idx", data=ms_to_idx)
with open(os.path.join(here, "dsec_mini.csv"), "w") as f:
    f.write("t_us,x,y,p\n")
    for row in zip(t.astype(np.int64) + t_offset, x, y, p):
        f.write("%d,%d,%d,%d\n" % row)
