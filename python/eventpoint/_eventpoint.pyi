"""Types of the Rust extension module (docstrings: ``help(eventpoint.read)`` etc.)."""

import os
from typing import Any, Iterator, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

PathLike = Union[str, os.PathLike]
Sensor = Union[Tuple[int, int], str]
FloatArray = npt.NDArray[np.float32]

#: Events: ``t`` int64 µs, ``x``, ``y`` uint16, ``p`` int8 (1 ON, 0 OFF); 16 bytes.
EVENT_DTYPE: np.dtype
#: A track's point in a frame (``TrackedFrame.tracks``).
TRACK_DTYPE: np.dtype
#: A match between two frames' keypoints (``TrackedFrame.matches_to_previous``).
MATCH_DTYPE: np.dtype

class EventPointError(Exception): ...
class ReadError(EventPointError): ...
class ModelError(EventPointError): ...
class NoHomographyError(EventPointError): ...

def read(
    path: PathLike,
    format: Optional[str] = None,
    sensor: Optional[Sensor] = None,
    topic: Optional[str] = None,
    out_of_sensor: str = "error",
) -> np.ndarray: ...
def count_events(
    path: PathLike,
    format: Optional[str] = None,
    sensor: Optional[Sensor] = None,
    topic: Optional[str] = None,
    out_of_sensor: str = "error",
) -> int: ...

class EventReader(Iterator[np.ndarray]):
    def __init__(
        self,
        path: PathLike,
        window_us: Optional[int] = None,
        n_events: Optional[int] = None,
        format: Optional[str] = None,
        sensor: Optional[Sensor] = None,
        topic: Optional[str] = None,
        out_of_sensor: str = "error",
    ) -> None: ...
    @property
    def sensor(self) -> Optional[Tuple[int, int]]: ...
    @property
    def format(self) -> str: ...
    @property
    def report(self) -> dict: ...
    def __iter__(self) -> "EventReader": ...
    def __next__(self) -> np.ndarray: ...

def tencode(events: np.ndarray, sensor: Sensor, t_end_us: int, window_us: int, gray: bool = False) -> FloatArray: ...
def encode(
    events: np.ndarray,
    sensor: Sensor,
    t_end_us: int,
    window_us: int,
    representation: str = "tencode",
    tau_us: float = 10_000.0,
) -> FloatArray: ...
def triplet(
    events: np.ndarray, sensor: Sensor, t_us: int, lengths_us: Tuple[int, int, int] = (50_000, 25_000, 10_000)
) -> FloatArray: ...

class Detector:
    def __init__(
        self,
        model: Optional[PathLike] = None,
        max_keypoints: Optional[int] = 1000,
        threshold: Optional[float] = None,
        nms_radius: int = 4,
        border: int = 4,
        threads: int = 0,
    ) -> None: ...
    def detect(self, frame: FloatArray) -> Tuple[FloatArray, FloatArray, FloatArray]: ...
    def detect_events(
        self, events: np.ndarray, sensor: Sensor, t_end_us: int, window_us: Optional[int] = None
    ) -> Tuple[FloatArray, FloatArray, FloatArray]: ...
    @property
    def model(self) -> str: ...
    @property
    def descriptor_dim(self) -> Optional[int]: ...
    @property
    def window_us(self) -> Optional[int]: ...

def match(
    desc_a: FloatArray, desc_b: FloatArray, ratio: Optional[float] = None, min_similarity: Optional[float] = None
) -> npt.NDArray[np.int64]: ...
def refine(
    frame_a: FloatArray,
    frame_b: FloatArray,
    points_a: npt.NDArray[np.float64],
    points_b: npt.NDArray[np.float64],
    patch_radius: int = 16,
    search_radius: int = 3,
) -> Tuple[FloatArray, FloatArray]: ...
def find_homography(
    points_a: npt.NDArray[np.float64],
    points_b: npt.NDArray[np.float64],
    threshold_px: float = 3.0,
    confidence: float = 0.999,
    max_iterations: int = 2000,
    min_inliers: int = 8,
    min_inlier_share: float = 0.2,
    seed: int = 0,
) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]: ...

class TrackedFrame:
    @property
    def seq(self) -> int: ...
    @property
    def window(self) -> Tuple[int, int]: ...
    @property
    def features_t_us(self) -> int: ...
    @property
    def window_stretched(self) -> bool: ...
    @property
    def events(self) -> int: ...
    @property
    def keypoints(self) -> FloatArray: ...
    @property
    def scores(self) -> FloatArray: ...
    @property
    def track_ids(self) -> npt.NDArray[np.uint64]: ...
    @property
    def born_seq(self) -> npt.NDArray[np.uint64]: ...
    @property
    def born_t_us(self) -> npt.NDArray[np.int64]: ...
    @property
    def age_frames(self) -> npt.NDArray[np.uint64]: ...
    @property
    def descriptors(self) -> Optional[FloatArray]: ...
    @property
    def tracks(self) -> np.ndarray: ...
    @property
    def previous_seq(self) -> Optional[int]: ...
    @property
    def keyframe_seq(self) -> Optional[int]: ...
    @property
    def homography_to_previous(self) -> Optional[npt.NDArray[np.float64]]: ...
    @property
    def homography_to_keyframe(self) -> Optional[npt.NDArray[np.float64]]: ...
    @property
    def matches_to_previous(self) -> np.ndarray: ...
    @property
    def matches_to_keyframe(self) -> np.ndarray: ...
    def to_dict(self) -> dict[str, Any]: ...

class Tracker:
    def __init__(
        self,
        sensor: Sensor,
        config: Optional[PathLike] = None,
        model: Optional[PathLike] = None,
        points: Optional[FloatArray] = None,
        points_start_us: int = 0,
        descriptors: bool = False,
    ) -> None: ...
    def push(self, events: np.ndarray) -> list[TrackedFrame]: ...
    def finish(self) -> list[TrackedFrame]: ...
    @property
    def stats(self) -> dict[str, Any]: ...
    @property
    def sensor(self) -> Tuple[int, int]: ...
