#!/usr/bin/env python3
"""Reads an event recording, tracks it with EventPoint and plots the last frame's
keypoints and the tracks that reached it over its Tencode picture.

    pip install "./python[plot]"
    python3 python/examples/track_and_plot.py recording.raw --out tracks.png

Prints one line per frame (keypoints, live tracks, inliers to the previous frame).
"""

import argparse
import collections

import matplotlib

matplotlib.use("Agg")  # files, no window: runs on a server too
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import eventpoint as ep  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", help="any format eventpoint reads (EVT2/3, DAT, AEDAT4, MCAP, ...)")
    parser.add_argument("--sensor", help="WIDTHxHEIGHT where the file does not say")
    parser.add_argument("--out", default="tracks.png", help="the picture to write")
    parser.add_argument("--frames", type=int, default=0, help="stop after this many frames (0: the whole file)")
    args = parser.parse_args()

    reader = ep.EventReader(args.recording, window_us=50_000, sensor=args.sensor)
    if reader.sensor is None:
        parser.error("the file gives no sensor size: pass --sensor WIDTHxHEIGHT")
    tracker = ep.Tracker(reader.sensor)
    paths = collections.defaultdict(list)  # track id -> [(x, y), ...]
    # The newest slices: a window stretched in a quiet scene reaches back up to 100 ms.
    recent = collections.deque(maxlen=3)
    last = None
    for events in reader:
        recent.append(events)
        for frame in tracker.push(events):
            for point in frame.tracks:
                paths[int(point["track_id"])].append((float(point["x"]), float(point["y"])))
            inliers = int(frame.matches_to_previous["inlier"].sum())
            print(f"frame {frame.seq}: {len(frame.keypoints)} keypoints, {len(frame.tracks)} tracks, {inliers} inliers")
            last = frame
        if args.frames and last is not None and last.seq + 1 >= args.frames:
            break
    if last is None:
        frames = tracker.finish()
        if not frames:
            raise SystemExit("no frame: the recording is too short or too sparse to track")
        last = frames[-1]

    t0_us, t1_us = last.window
    picture = ep.tencode(np.concatenate(recent), reader.sensor, t1_us, t1_us - t0_us).transpose(1, 2, 0)
    figure, axes = plt.subplots(figsize=(10, 10 * reader.sensor[1] / reader.sensor[0]))
    axes.imshow(picture)
    live = {int(p["track_id"]) for p in last.tracks}
    for track_id in live:
        path = np.asarray(paths[track_id][-20:])
        if len(path) > 1:
            axes.plot(path[:, 0], path[:, 1], linewidth=0.8)
    axes.scatter(last.keypoints[:, 0], last.keypoints[:, 1], s=6, c="white", edgecolors="black", linewidths=0.3)
    axes.set_title(f"frame {last.seq}: {len(last.keypoints)} keypoints, {len(live)} tracks (last 20 frames)")
    axes.set_axis_off()
    figure.savefig(args.out, dpi=100, bbox_inches="tight")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
