"""The running daemon's messages over zenoh, as Python objects.

The daemon (``eventpoint run`` with ``[zenoh] enabled = true``) publishes JSON messages
on ``eventpoint/<camera>/{features,matches,homography,stats,health}``
(docs/consumer.md). ``subscribe`` yields them as ``Message`` objects, with the
keypoints, tracks and homographies as numpy arrays. It needs the ``eclipse-zenoh``
package (``pip install "./python[zenoh]"``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any, Iterator, Optional, Sequence

import numpy as np

from ._eventpoint import EventPointError

#: The message layout this package reads (``header.version``).
MESSAGES_VERSION = 3
#: Every topic the daemon publishes per camera.
TOPICS = ("features", "matches", "homography", "stats", "health")


@dataclass(frozen=True)
class Message:
    """One message of the daemon: its ``topic`` (``"features"``, ...), the frame's
    ``seq`` (heartbeats count their own), and ``body``, the JSON message as a dict
    (``header`` included; fields in docs/consumer.md and docs/schemas)."""

    topic: str
    seq: int
    body: dict

    @property
    def t_us(self) -> Optional[int]:
        """The frame's time (its window's end), sensor µs; ``None`` for heartbeats."""
        return self.body.get("t_us")

    @property
    def keypoints(self) -> np.ndarray:
        """``features``: the keypoints, (N, 2) float32 (x, y), strongest first."""
        points = self._of("features", "keypoints")
        return np.array([[k["x"], k["y"]] for k in points], dtype=np.float32).reshape(-1, 2)

    @property
    def track_ids(self) -> np.ndarray:
        """``features``: each keypoint's track id, (N,) uint64."""
        return np.array([k["track_id"] for k in self._of("features", "keypoints")], dtype=np.uint64)

    @property
    def tracks(self) -> np.ndarray:
        """``features``: every live track's point, (K, 2) float32 (x, y), oldest first;
        their ids and ages are in ``body["tracks"]``."""
        points = self._of("features", "tracks")
        return np.array([[p["x"], p["y"]] for p in points], dtype=np.float32).reshape(-1, 2)

    def homography(self, to: str = "previous") -> Optional[np.ndarray]:
        """``homography``: the (3, 3) map from the previous frame's (``to="previous"``)
        or the keyframe's (``to="keyframe"``) pixels to this frame's; ``None`` where
        none was estimated."""
        estimate = self._of("homography", f"to_{to}")
        if estimate is None or estimate.get("h") is None:
            return None
        return np.asarray(estimate["h"], dtype=np.float64).reshape(3, 3)

    def _of(self, topic: str, field: str) -> Any:
        if self.topic != topic:
            raise AttributeError(f"a {self.topic} message has no {field}; {topic} messages do")
        return self.body[field]


def _open_session(connect: Sequence[str], listen: Sequence[str], mode: str, multicast: bool):
    try:
        import zenoh
    except ImportError as e:
        raise EventPointError("eventpoint.subscribe needs eclipse-zenoh: pip install eclipse-zenoh==1.10.2") from e
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("scouting/multicast/enabled", json.dumps(multicast))
    return zenoh.open(config)


def subscribe(
    camera: str = "cam0",
    topics: Sequence[str] = ("features", "matches", "homography"),
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    mode: str = "peer",
    multicast: bool = True,
    timeout_s: Optional[float] = None,
) -> Iterator[Message]:
    """Yields the daemon's messages of ``camera`` on ``topics`` as they come.

    ``connect`` / ``listen``: zenoh endpoints (``"tcp/127.0.0.1:7447"``); ``mode``:
    ``"peer"`` or ``"client"`` (through a router); ``multicast``: find peers on the LAN.
    Stops after ``timeout_s`` without a message (``None``: never). Raises
    ``EventPointError`` on a message of another layout version than this package's.
    """
    unknown = [t for t in topics if t not in TOPICS]
    if unknown:
        raise ValueError(f"topics {unknown}: the daemon publishes {', '.join(TOPICS)}")
    session = _open_session(connect, listen, mode, multicast)
    try:
        subscriber = session.declare_subscriber(f"eventpoint/{camera}/*")
        last_message = time.monotonic()
        while True:
            sample = subscriber.try_recv()
            if sample is None:
                if timeout_s is not None and time.monotonic() - last_message > timeout_s:
                    return
                time.sleep(0.002)
                continue
            last_message = time.monotonic()
            topic = str(sample.key_expr).rsplit("/", 1)[-1]
            if topic not in topics:
                continue
            body = json.loads(sample.payload.to_bytes())
            version = body["header"]["version"]
            if version != MESSAGES_VERSION:
                raise EventPointError(
                    f"eventpoint/{camera}/{topic}: message layout {version}, this package reads {MESSAGES_VERSION}"
                )
            yield Message(topic=topic, seq=body["header"]["seq"], body=body)
    finally:
        session.close()
