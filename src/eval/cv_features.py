# OpenCV ORB, SIFT and ECC for EventPoint's evaluation baselines, run as a worker by
# `eventpoint::eval::baseline` (embedded in the binary; needs `opencv-python-headless`,
# which scripts/setup installs). Protocol, one request per frame (ORB, SIFT) or frame
# pair (ECC) on stdin:
#   a JSON line {"method": "orb"|"sift", "width": W, "height": H, "max_keypoints": K}
#   then W*H bytes of 8-bit gray pixels, row-major; or
#   a JSON line {"method": "ecc", "width": W, "height": H, "levels": L, "blur_sigma": S}
#   then two such frames; or
#   a JSON line {"method": "describe", "width": W, "height": H, "keypoints": [[x, y, score], ...]}
#   then one frame: ORB descriptors of the given keypoints (the event-corner baselines); or
#   a JSON line {"method": "klt", "width": W, "height": H, "points": [[x, y], ...]}
#   then two frames: the points of the first followed into the second by pyramidal
#   Lucas-Kanade (the tracks' baseline);
# one JSON line per reply on stdout:
#   {"keypoints": [[x, y, response], ...], "descriptor_bytes": D, "descriptors": "<hex>"}
# (ORB and describe: 32 bytes each, only for the keypoints ORB keeps, away from the border;
# SIFT: 128 little-endian f32 each), or for ECC
#   {"homography": [[h11, h12, h13], [h21, h22, h23], [h31, h32, h33]] | null}
# (frame-1 pixels to frame-2 pixels; null when ECC does not converge), or for KLT
#   {"points": [[x, y] | null, ...]} (null where Lucas-Kanade lost the point), or
# {"error": "..."}.
import json
import sys

import cv2
import numpy as np

detectors = {}


def detector(method, k):
    key = (method, k)
    if key not in detectors:
        if method == "orb":
            detectors[key] = cv2.ORB_create(nfeatures=k)
        elif method == "sift":
            detectors[key] = cv2.SIFT_create(nfeatures=k)
        else:
            raise ValueError("unknown method %r" % method)
    return detectors[key]


def ecc(first, second, levels, blur_sigma):
    """Coarse-to-fine ECC homography alignment: blurred frames, a pyramid of `levels`,
    the estimate of each level scaled up to start the next; None if a level fails."""
    blur = lambda img: cv2.GaussianBlur(img.astype(np.float32) / 255.0, (0, 0), blur_sigma)
    pyramid = [(blur(first), blur(second))]
    for _ in range(levels - 1):
        a, b = pyramid[-1]
        pyramid.append((cv2.pyrDown(a), cv2.pyrDown(b)))
    warp = np.eye(3, dtype=np.float32)
    up = np.diag([2.0, 2.0, 1.0]).astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-5)
    for level, (a, b) in enumerate(reversed(pyramid)):
        if level > 0:
            warp = up @ warp @ np.linalg.inv(up)
        try:
            # Template a, input b: b(W x) ~ a(x), so W maps frame-1 pixels to frame-2 pixels.
            _, warp = cv2.findTransformECC(a, b, warp, cv2.MOTION_HOMOGRAPHY, criteria, None, 1)
        except cv2.error:
            return None
    return (warp / warp[2, 2]).astype(float).tolist()


# OpenCV's usual pyramidal Lucas-Kanade: 21x21 windows, 4 levels (a 50 ms step at
# 700 px/s is 35 px, 2 px at the coarsest level), 30 iterations or 0.01 px.
KLT_WINDOW, KLT_LEVELS = (21, 21), 3
KLT_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


def klt(first, second, points):
    """Each point of `first` followed into `second`; None where the flow failed."""
    if not points:
        return []
    start = np.asarray(points, dtype=np.float32).reshape(-1, 1, 2)
    found, status, _ = cv2.calcOpticalFlowPyrLK(
        first, second, start, None, winSize=KLT_WINDOW, maxLevel=KLT_LEVELS, criteria=KLT_CRITERIA
    )
    return [p[0].astype(float).tolist() if ok else None for p, ok in zip(found, status.ravel())]


def describe(img, points):
    """ORB descriptors of given keypoints at one scale, each oriented as ORB orients its
    own (the intensity centroid of its disc of radius 15), since ORB's `compute` takes the
    angle it is given."""
    radius = 15
    dy, dx = np.mgrid[-radius : radius + 1, -radius : radius + 1]
    disc = dx * dx + dy * dy <= radius * radius
    padded = np.pad(img.astype(np.float64), radius)
    kps = []
    for i, (x, y, score) in enumerate(points):
        cx, cy = int(round(x)) + radius, int(round(y)) + radius
        patch = padded[cy - radius : cy + radius + 1, cx - radius : cx + radius + 1] * disc
        angle = np.degrees(np.arctan2((patch * dy).sum(), (patch * dx).sum())) % 360.0
        kps.append(cv2.KeyPoint(float(x), float(y), 31.0, float(angle), float(score), 0, i))
    if "describe" not in detectors:
        detectors["describe"] = cv2.ORB_create(nlevels=1)
    kps, desc = detectors["describe"].compute(img, kps)
    return kps, desc


def read_frame(w, h):
    pixels = stdin.read(w * h)
    if len(pixels) != w * h:
        raise ValueError("short frame: %d of %d bytes" % (len(pixels), w * h))
    return np.frombuffer(pixels, dtype=np.uint8).reshape(h, w)


stdin, stdout = sys.stdin.buffer, sys.stdout
while True:
    line = stdin.readline()
    if not line:
        break
    try:
        req = json.loads(line)
        w, h = int(req["width"]), int(req["height"])
        if req["method"] == "ecc":
            first, second = read_frame(w, h), read_frame(w, h)
            reply = {"homography": ecc(first, second, int(req["levels"]), float(req["blur_sigma"]))}
        elif req["method"] == "klt":
            first, second = read_frame(w, h), read_frame(w, h)
            reply = {"points": klt(first, second, req["points"])}
        else:
            img = read_frame(w, h)
            if req["method"] == "describe":
                kps, desc = describe(img, req["keypoints"])
            else:
                kps, desc = detector(req["method"], int(req["max_keypoints"])).detectAndCompute(img, None)
            if desc is None:
                orb = req["method"] in ("orb", "describe")
                desc = np.zeros((0, 32 if orb else 128), np.uint8 if orb else np.float32)
            if desc.dtype != np.uint8:
                desc = desc.astype("<f4")
            reply = {
                "keypoints": [[k.pt[0], k.pt[1], k.response] for k in kps],
                "descriptor_bytes": int(desc.shape[1] * desc.itemsize) if len(kps) else 0,
                "descriptors": desc.tobytes().hex(),
            }
    except Exception as e:  # the caller turns this into a typed error
        reply = {"error": str(e)}
    stdout.write(json.dumps(reply) + "\n")
    stdout.flush()
