# OpenCV ORB and SIFT for EventPoint's evaluation baselines, run as a worker by
# `eventpoint::eval::baseline` (embedded in the binary; needs `opencv-python-headless`,
# which scripts/setup installs). Protocol, one request per frame on stdin:
#   a JSON line {"method": "orb"|"sift", "width": W, "height": H, "max_keypoints": K}
#   then W*H bytes of 8-bit gray pixels, row-major;
# one JSON line per reply on stdout:
#   {"keypoints": [[x, y, response], ...], "descriptor_bytes": D, "descriptors": "<hex>"}
# (ORB: 32 bytes each; SIFT: 128 little-endian f32 each), or {"error": "..."}.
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


stdin, stdout = sys.stdin.buffer, sys.stdout
while True:
    line = stdin.readline()
    if not line:
        break
    try:
        req = json.loads(line)
        w, h = int(req["width"]), int(req["height"])
        pixels = stdin.read(w * h)
        if len(pixels) != w * h:
            raise ValueError("short frame: %d of %d bytes" % (len(pixels), w * h))
        img = np.frombuffer(pixels, dtype=np.uint8).reshape(h, w)
        kps, desc = detector(req["method"], int(req["max_keypoints"])).detectAndCompute(img, None)
        if desc is None:
            desc = np.zeros((0, 32 if req["method"] == "orb" else 128), np.uint8 if req["method"] == "orb" else np.float32)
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
