"""EventPoint: learned interest points for event cameras, from raw events to tracks.

Events are numpy structured arrays of ``EVENT_DTYPE`` (fields ``t`` int64 µs, ``x``,
``y`` uint16, ``p`` int8 with 1 ON, 0 OFF):

- ``read(path)`` reads a whole file (EVT2, EVT3, DAT, AEDAT4, RPG text, CSV, npy,
  N-Caltech101, ROS 2 MCAP, rosbag2); ``EventReader(path, window_us=...)`` streams one
  in slices; ``count_events(path)`` counts without an array.
- ``tencode``, ``encode``, ``triplet``: frames of a window's events as float32 arrays.
- ``Detector().detect(frame)``: keypoints, scores and descriptors from the model (the
  shipped one by default); ``match``, ``refine`` and ``find_homography``: the steps between frames.
- ``Tracker(sensor).push(events)``: the daemon's whole chain, giving ``TrackedFrame``s
  (keypoints with track ids, every track's point, matches, homographies).
- ``subscribe``: the running daemon's messages over zenoh (``pip install eclipse-zenoh``).

Errors are ``EventPointError`` and its subclasses, whose messages name the file and the
byte offset or line of bad input.
"""

import os as _os


def _find_onnxruntime() -> None:
    """Points the detector at the ONNX Runtime library of this interpreter's
    ``onnxruntime`` package, unless ``ORT_DYLIB_PATH`` already names one."""
    if _os.environ.get("ORT_DYLIB_PATH"):
        return
    import importlib.util

    # Found without importing it (which would load the library twice).
    spec = importlib.util.find_spec("onnxruntime")
    if spec is None or spec.origin is None:
        return  # Detector() then says where it looked and how to install it.
    capi = _os.path.join(_os.path.dirname(spec.origin), "capi")
    if not _os.path.isdir(capi):
        return
    libraries = sorted(
        (f for f in _os.listdir(capi) if f.startswith("libonnxruntime.so.")),
        key=lambda f: tuple(int(p) if p.isdigit() else 0 for p in f.split(".so.")[1].split(".")),
    )
    if libraries:
        _os.environ["ORT_DYLIB_PATH"] = _os.path.join(capi, libraries[-1])


_find_onnxruntime()

from ._eventpoint import (  # noqa: E402
    EVENT_DTYPE,
    MATCH_DTYPE,
    TRACK_DTYPE,
    Detector,
    EventPointError,
    EventReader,
    ModelError,
    NoHomographyError,
    ReadError,
    TrackedFrame,
    Tracker,
    count_events,
    encode,
    find_homography,
    match,
    read,
    refine,
    tencode,
    triplet,
)
from .subscribe import subscribe  # noqa: E402

__all__ = [
    "EVENT_DTYPE",
    "MATCH_DTYPE",
    "TRACK_DTYPE",
    "Detector",
    "EventPointError",
    "EventReader",
    "ModelError",
    "NoHomographyError",
    "ReadError",
    "TrackedFrame",
    "Tracker",
    "count_events",
    "encode",
    "find_homography",
    "match",
    "read",
    "refine",
    "subscribe",
    "tencode",
    "triplet",
]
