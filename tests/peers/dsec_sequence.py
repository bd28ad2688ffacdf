#!/usr/bin/env python3
"""An independent DSEC writer and checker (h5py, hdf5plugin, OpenCV from PyPI) for
tests/dsec.rs.

  dsec_sequence.py write DIR [--no-ms-to-idx] [--disparity-size WxH]
      writes a small stereo sequence in DSEC's layout, as DSEC's own tools do, and
      DIR/expected.json with what a reader must find in it;
  dsec_sequence.py check DIR
      reads a sequence (e.g. `eventpoint simulate --stereo`'s) with h5py and OpenCV,
      checks DSEC's layout, and prints a JSON summary.
"""
import json
import os
import sys

import cv2
import h5py
import hdf5plugin
import numpy as np

W, H = 64, 48
T_OFFSET = 51_000_123


def write(root, with_ms_to_idx=True, disparity_size=(W, H)):
    rng = np.random.default_rng(3)
    expected = {"windows": [], "rectify": [], "disparity": []}
    maps = {}
    for side in ("left", "right"):
        d = os.path.join(root, "events", side)
        os.makedirs(d, exist_ok=True)
        n = 5000
        t = np.sort(rng.integers(0, 250_000, n)).astype(np.uint32)
        x = rng.integers(0, W, n).astype(np.uint16)
        y = rng.integers(0, H, n).astype(np.uint16)
        p = rng.integers(0, 2, n).astype(np.uint8)
        blosc = hdf5plugin.Blosc(cname="zstd", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE)
        with h5py.File(os.path.join(d, "events.h5"), "w") as f:
            g = f.create_group("events")
            for name, data in (("x", x), ("y", y), ("t", t), ("p", p)):
                g.create_dataset(name, data=data, chunks=(1024,), **blosc)
            f.create_dataset("t_offset", data=np.int64(T_OFFSET))
            if with_ms_to_idx:
                last_ms = int(t[-1]) // 1000 + 1
                f.create_dataset("ms_to_idx", data=np.searchsorted(t, np.arange(last_ms + 1) * 1000).astype(np.uint64))
        # Windows a reader must cut exactly: [t0, t1) on the absolute clock.
        for t0, t1 in ((10_000, 60_000), (123_456, 173_457), (249_000, 300_000)):
            keep = (t.astype(np.int64) + T_OFFSET >= T_OFFSET + t0) & (t.astype(np.int64) + T_OFFSET < T_OFFSET + t1)
            expected["windows"].append({
                "side": side, "t0_us": T_OFFSET + t0, "t1_us": T_OFFSET + t1,
                "count": int(keep.sum()),
                "sum_t": int((t[keep].astype(np.int64) + T_OFFSET).sum()),
                "sum_x": int(x[keep].astype(np.int64).sum()),
                "sum_y": int(y[keep].astype(np.int64).sum()),
                "sum_p": int(p[keep].astype(np.int64).sum()),
            })
        # A smooth map: a shift and a slight scale about the centre, as float32.
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        shift = 0.0 if side == "left" else 0.75
        rect = np.stack([(xx - W / 2) * 0.98 + W / 2 + shift, (yy - H / 2) * 0.98 + H / 2], axis=-1).astype(np.float32)
        maps[side] = rect
        with h5py.File(os.path.join(d, "rectify_map.h5"), "w") as f:
            f.create_dataset("rectify_map", data=rect)
        for (px, py) in ((0, 0), (W - 1, H - 1), (17, 29)):
            expected["rectify"].append({"side": side, "x": px, "y": py, "rx": float(rect[py, px, 0]), "ry": float(rect[py, px, 1])})
    os.makedirs(os.path.join(root, "calibration"), exist_ok=True)
    with open(os.path.join(root, "calibration", "cam_to_cam.yaml"), "w") as f:
        f.write(
            "intrinsics:\n"
            "  camRect0:\n    camera_model: pinhole\n"
            f"    camera_matrix: [56.0, 56.0, {W / 2 - 0.5}, {H / 2 - 0.5}]\n"
            f"    resolution: [{W}, {H}]\n"
            "disparity_to_depth:\n  cams_03:\n"
            f"  - [1.0, 0.0, 0.0, {-(W / 2 - 0.5)}]\n  - [0.0, 1.0, 0.0, {-(H / 2 - 0.5)}]\n"
            "  - [0.0, 0.0, 0.0, 56.0]\n  - [0.0, 0.0, 2.5, 0.0]\n"
        )
    disp_dir = os.path.join(root, "disparity", "event")
    os.makedirs(disp_dir, exist_ok=True)
    stamps = []
    for k, t_ms in enumerate((60, 160, 260)):
        dw, dh = disparity_size
        disp = (rng.integers(0, 40 * 256, (dh, dw)) * (rng.random((dh, dw)) < 0.5)).astype(np.uint16)
        cv2.imwrite(os.path.join(disp_dir, "%06d.png" % (2 * k)), disp)
        stamps.append(T_OFFSET + t_ms * 1000)
        for (px, py) in ((3, 4), (40, 30), (63, 47)):
            if px < dw and py < dh:
                v = int(disp[py, px])
                expected["disparity"].append({"index": 2 * k, "x": px, "y": py, "d": v / 256.0 if v else None})
    with open(os.path.join(root, "disparity", "timestamps.txt"), "w") as f:
        f.write("".join("%d\n" % s for s in stamps))
    expected["timestamps"] = stamps
    with open(os.path.join(root, "expected.json"), "w") as f:
        json.dump(expected, f)


def check(root):
    summary = {}
    for side in ("left", "right"):
        with h5py.File(os.path.join(root, "events", side, "events.h5"), "r") as f:
            ev = f["events"]
            dtypes = {k: str(ev[k].dtype) for k in ("x", "y", "t", "p")}
            assert dtypes == {"x": "uint16", "y": "uint16", "t": "uint32", "p": "uint8"}, dtypes
            for k in ("x", "y", "t", "p"):
                assert "32001" in ev[k]._filters, (k, ev[k]._filters)  # Blosc, as DSEC's
            t = ev["t"][:]
            assert np.all(np.diff(t.astype(np.int64)) >= 0), "time-sorted"
            assert f["t_offset"].dtype == np.int64
            idx = f["ms_to_idx"][:]
            assert idx.dtype == np.uint64
            want = np.searchsorted(t, np.arange(len(idx)) * 1000)
            assert np.array_equal(idx, want), "ms_to_idx[k] is the first event at or after k ms"
            assert len(idx) * 1000 > int(t[-1]), "ms_to_idx covers every event"
            summary[side] = {"events": int(len(t)), "t_offset": int(f["t_offset"][()]), "p_on": int(ev["p"][:].sum())}
        with h5py.File(os.path.join(root, "events", side, "rectify_map.h5"), "r") as f:
            m = f["rectify_map"]
            assert m.dtype == np.float32 and m.ndim == 3 and m.shape[2] == 2, (m.dtype, m.shape)
            summary[side]["rectify_shape"] = list(m.shape)
            summary[side]["rectify_max_shift_px"] = float(
                np.abs(m[:] - np.stack(np.mgrid[0:m.shape[0], 0:m.shape[1]][::-1], axis=-1)).max())
    with open(os.path.join(root, "calibration", "cam_to_cam.yaml")) as f:
        text = f.read()
    assert "camRect0" in text and "cams_03" in text
    stamps = [int(l) for l in open(os.path.join(root, "disparity", "timestamps.txt")) if l.strip()]
    pngs = sorted(os.listdir(os.path.join(root, "disparity", "event")))
    assert len(pngs) == len(stamps), (len(pngs), len(stamps))
    d = cv2.imread(os.path.join(root, "disparity", "event", pngs[-1]), cv2.IMREAD_ANYDEPTH)
    assert d.dtype == np.uint16, d.dtype
    valid = d > 0
    summary["disparity"] = {
        "maps": len(pngs), "names": pngs[:2], "shape": list(d.shape),
        "valid_share": float(valid.mean()), "min": float(d[valid].min() / 256.0), "max": float(d[valid].max() / 256.0),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    mode, root = sys.argv[1], sys.argv[2]
    if mode == "write":
        size = (W, H)
        if "--disparity-size" in sys.argv:
            size = tuple(int(v) for v in sys.argv[sys.argv.index("--disparity-size") + 1].split("x"))
        write(root, with_ms_to_idx="--no-ms-to-idx" not in sys.argv, disparity_size=size)
    else:
        check(root)
