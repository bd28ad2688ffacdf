"""The Tracker: the daemon's chain on pushed events, frame for frame what ``eventpoint
run`` publishes for the same file; given points followed; the daemon's zenoh topics
through ``eventpoint.subscribe``."""

import json
import socket
import subprocess
import threading

import numpy as np
import pytest

import eventpoint as ep

RECORDING = "aedat4/dvxplorer_head.aedat4"


def _config(tmp_path, real_data, extra=""):
    path = tmp_path / "daemon.toml"
    # As fast as it reads, every frame processed: the daemon is then deterministic.
    path.write_text(
        f"""
[source]
path = "{real_data / RECORDING}"
speed = "max"
[inference]
overload = "block"
{extra}
"""
    )
    return path


def test_the_tracker_gives_what_the_daemon_publishes(tmp_path, real_data, cli):
    config = _config(tmp_path, real_data)
    run = subprocess.run([cli, "run", "--config", config, "--json"], capture_output=True, text=True, check=True)
    published = [json.loads(line) for line in run.stdout.splitlines()]
    assert len(published) >= 10

    reader = ep.EventReader(real_data / RECORDING, n_events=7_000)
    tracker = ep.Tracker(reader.sensor, config=config)
    frames = [frame for events in reader for frame in tracker.push(events)] + tracker.finish()
    assert [frame.to_dict() for frame in frames] == published

    for frame, expected in zip(frames, published):
        assert frame.seq == expected["seq"]
        assert np.array_equal(frame.keypoints, [[k["x"], k["y"]] for k in expected["keypoints"]])
        assert frame.track_ids.tolist() == expected["track_ids"]
        assert (frame.age_frames == frame.seq - frame.born_seq).all()
        tracks = frame.tracks
        assert tracks.dtype == ep.TRACK_DTYPE and len(tracks) == len(expected["tracks"])
        if expected["homography_to_previous"] is not None:
            assert np.allclose(frame.homography_to_previous, expected["homography_to_previous"])
        matches = frame.matches_to_previous
        assert matches.dtype == ep.MATCH_DTYPE and len(matches) == len(expected["matches_to_previous"])
        assert matches["inlier"].sum() == expected["inliers_to_previous"]
    stats = tracker.stats
    assert stats["slicer"]["frames"] >= len(frames) and stats["filter"]["events_in"] == 111_954


def test_given_points_are_followed_and_reported(tmp_path, real_data):
    events = ep.read(real_data / RECORDING)
    points = np.array([[100.0, 80.0], [160.0, 120.0], [220.0, 160.0]], dtype=np.float32)
    start_us = int(events["t"][0]) + 200_000
    tracker = ep.Tracker((320, 240), points=points, points_start_us=start_us)
    frames = tracker.push(events) + tracker.finish()
    given = [f.tracks[f.tracks["given"] >= 0] for f in frames]
    first = next(k for k, g in enumerate(given) if len(g))
    assert frames[first].window[1] >= start_us
    assert sorted(given[first]["given"].tolist()) == [0, 1, 2]
    assert np.allclose(np.sort(given[first][["x", "y"]].tolist(), axis=0), np.sort(points, axis=0), atol=0.01)
    # Each given point keeps its track from frame to frame while it lives.
    ids = {int(g["given"]): int(g["track_id"]) for g in given[first]}
    for g in given[first + 1:]:
        for point in g:
            assert ids[int(point["given"])] == int(point["track_id"])


def test_tracker_errors_are_typed(tmp_path):
    with pytest.raises(ValueError, match="slicer"):
        bad = tmp_path / "bad.toml"
        bad.write_text("[slicer]\nperiod_mss = 5\n")
        ep.Tracker((320, 240), config=bad)
    with pytest.raises(ep.ModelError, match="no_model.onnx"):
        ep.Tracker((320, 240), model=tmp_path / "no_model.onnx")
    tracker = ep.Tracker((32, 24))
    events = np.zeros(2, dtype=ep.EVENT_DTYPE)
    events["x"] = [1, 40]
    with pytest.raises(ValueError, match="outside the 32x24 sensor"):
        tracker.push(events)
    tracker.finish()
    with pytest.raises(ep.EventPointError, match="finished"):
        tracker.push(events[:1])


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_subscribe_yields_the_daemons_messages(tmp_path, real_data, cli):
    pytest.importorskip("zenoh", reason="eventpoint.subscribe needs eclipse-zenoh (scripts/setup installs it)")
    port = _free_port()
    config = _config(
        tmp_path,
        real_data,
        f"""
[zenoh]
enabled = true
listen = ["tcp/127.0.0.1:{port}"]
multicast_scouting = false
""",
    ).read_text().replace('speed = "max"', 'speed = "realtime"\nloop = true')
    (tmp_path / "live.toml").write_text(config)
    daemon = subprocess.Popen([cli, "run", "--config", tmp_path / "live.toml"], stderr=subprocess.PIPE, text=True)
    try:
        stderr = []
        threading.Thread(target=lambda: stderr.extend(daemon.stderr), daemon=True).start()
        messages = []
        for message in ep.subscribe(connect=[f"tcp/127.0.0.1:{port}"], multicast=False, timeout_s=20):
            messages.append(message)
            if sum(m.topic == "features" for m in messages) >= 5:
                break
        features = [m for m in messages if m.topic == "features"]
        assert len(features) >= 5, "".join(stderr)[-2000:]
        for m in features:
            assert m.keypoints.shape == (len(m.body["keypoints"]), 2) and m.keypoints.dtype == np.float32
            assert len(m.track_ids) == len(m.keypoints) and m.tracks.shape[1] == 2
        homographies = [m for m in messages if m.topic == "homography"]
        assert any(m.homography() is not None for m in homographies)
        with pytest.raises(AttributeError, match="features messages"):
            homographies[0].keypoints
    finally:
        daemon.terminate()
        daemon.wait(timeout=30)
