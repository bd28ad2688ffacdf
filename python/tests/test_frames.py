"""Frames and features: Tencode equal to the CLI's ``encode``; the detector, matching
and RANSAC recovering a simulated pair's true homography."""

import json
import subprocess

import cv2
import numpy as np
import pytest

import eventpoint as ep


def _png(path):
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert image is not None, path
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def test_tencode_equals_the_cli_encode(tmp_path, real_data, cli):
    path = real_data / "prophesee/gen3_sparklers_evt2.raw"
    events = ep.read(path, sensor=(640, 480))
    t0_us, window_us = int(events["t"][0]) + 20_000, 10_000
    for repr_name, gray in (("tencode", False), ("tencode-gray", True)):
        png = tmp_path / f"{repr_name}.png"
        subprocess.run(
            [cli, "encode", path, "--sensor", "640x480", "--t", f"{t0_us / 1e6:.6f}", "--window-ms", "10",
             "--repr", repr_name, "--out", png],
            check=True, capture_output=True,
        )
        frame = ep.tencode(events, (640, 480), t0_us + window_us, window_us, gray=gray)
        assert frame.dtype == np.float32
        expected = _png(png)
        if gray:
            assert frame.shape == (480, 640)
            assert np.array_equal(np.round(np.clip(frame, 0, 1) * 255).astype(np.uint8), expected)
        else:
            assert frame.shape == (3, 480, 640)
            assert np.array_equal(np.round(frame * 255).astype(np.uint8), expected.transpose(2, 0, 1))
        assert frame.max() > 0


def test_representations_and_bad_events():
    events = np.zeros(3, dtype=ep.EVENT_DTYPE)
    events["t"], events["x"], events["y"], events["p"] = [100, 200, 300], [1, 2, 3], [1, 1, 1], [1, 0, 1]
    for name in ("tencode-gray", "time-surface", "time-surface-exp", "time-window"):
        frame = ep.encode(events, (8, 4), 400, 400, representation=name)
        assert frame.shape == (4, 8) and frame.dtype == np.float32, name
    assert ep.triplet(events, "8x4", 300, (400, 200, 100)).shape == (3, 4, 8)
    # Metavision's layout (x, y, p int16, t) works by field name.
    metavision = np.zeros(3, dtype=[("x", "<u2"), ("y", "<u2"), ("p", "<i2"), ("t", "<i8")])
    for field in "txyp":
        metavision[field] = events[field]
    assert np.array_equal(ep.tencode(metavision, (8, 4), 400, 400), ep.tencode(events, (8, 4), 400, 400))
    with pytest.raises(ValueError, match="outside the 2x4 sensor"):
        ep.tencode(events, (2, 4), 400, 400)
    with pytest.raises(TypeError, match="fields t, x, y, p"):
        ep.tencode(np.zeros((3, 4)), (8, 4), 400, 400)
    with pytest.raises(ValueError, match="representation"):
        ep.encode(events, (8, 4), 400, 400, representation="voxels")


def _true_homography(truth, t1_us, t2_us):
    """Sensor pixels at t1 → at t2, from the simulator's sensor → texture maps."""
    samples = {s["t_us"]: np.asarray(s["sensor_to_texture"], dtype=float).reshape(3, 3) for s in truth["samples"]}
    return np.linalg.inv(samples[t2_us]) @ samples[t1_us]


def test_detect_match_refine_and_ransac_recover_a_simulated_homography(tmp_path, cli):
    out = tmp_path / "scene.raw"
    subprocess.run(
        [cli, "simulate", "--out", out, "--texture", "shapes", "--sensor", "320x240", "--duration-ms", "200",
         "--seed", "3"],
        check=True, capture_output=True,
    )
    truth = json.loads(out.with_name(out.name + ".gt.json").read_text())
    events = ep.read(out)
    detector = ep.Detector()
    window_us, t1_us, t2_us = 10_000, 60_000, 90_000
    frames = [ep.tencode(events, (320, 240), t + window_us, window_us, gray=True) for t in (t1_us, t2_us)]
    (k1, _, d1), (k2, _, d2) = (detector.detect(frame) for frame in frames)
    assert len(k1) > 50 and d1.shape == (len(k1), detector.descriptor_dim)
    assert np.array_equal(detector.detect_events(events, (320, 240), t1_us + window_us, window_us)[0], k1)
    pairs = ep.match(d1, d2, min_similarity=0.5)
    assert len(pairs) > 30
    a, b = k1[pairs[:, 0]].astype(float), k2[pairs[:, 1]].astype(float)
    refined, zncc = ep.refine(frames[0], frames[1], a, b)
    good = zncc > 0
    assert good.mean() > 0.5
    # Features lie near where the edges were at the window's start (Tencode paints the
    # oldest events brightest; the daemon's features_t_us is when 15 % of the window's
    # events had come): the truth sampled at the two windows' starts.
    true_h = _true_homography(truth, t1_us, t2_us)
    corners = np.array([[0, 0, 1], [319, 0, 1], [319, 239, 1], [0, 239, 1]], dtype=float).T

    def corner_error_px(h):
        projected, true = h @ corners, true_h @ corners
        return np.linalg.norm(projected[:2] / projected[2] - true[:2] / true[2], axis=0)

    h, inliers = ep.find_homography(a[good], refined[good].astype(float))
    assert inliers.sum() >= 20
    assert corner_error_px(h).max() < 2.0, corner_error_px(h)
    # Whole-pixel keypoints alone give a rougher estimate, still nearer than no motion.
    h_raw, _ = ep.find_homography(a, b)
    assert corner_error_px(h_raw).mean() < corner_error_px(np.eye(3)).mean()
    with pytest.raises(ep.NoHomographyError, match="too few"):
        ep.find_homography(a[:3], b[:3])
