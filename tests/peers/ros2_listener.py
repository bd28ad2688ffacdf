#!/usr/bin/env python3
"""A ROS 2 subscriber by rmw_zenoh's rules, for tests/ros2.rs, with PyPI eclipse-zenoh and
rosbags only: what `ros2 topic list` and `ros2 topic echo` over rmw_zenoh would see of
the EventPoint daemon. It types the messages from the repository's .msg files
(ros/eventpoint_msgs), checks each data key's type hash against rosbags' RIHS01 hash of
those definitions, decodes every CDR payload, checks the attachments' sequence numbers,
and lists the daemon's liveliness tokens.

    python3 tests/peers/ros2_listener.py --listen tcp/127.0.0.1:PORT --camera cam --frames 10 --health 1

Prints one JSON object: per topic the messages received, each features message's seq,
keypoint count and first keypoint, each health message's state and reasons, and the
node and publishers the tokens name.
"""

import argparse
import json
import struct
import sys
import time
from pathlib import Path

import zenoh
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

MSG_DIR = Path(__file__).resolve().parents[2] / "ros" / "eventpoint_msgs" / "msg"


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--listen", required=True)
    parser.add_argument("--camera", default="cam0")
    parser.add_argument("--domain", type=int, default=0)
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--health", type=int, default=0, help="health messages to wait for")
    parser.add_argument("--timeout-s", type=float, default=60.0)
    args = parser.parse_args()

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    types = {}
    for msg in sorted(MSG_DIR.glob("*.msg")):
        types.update(get_types_from_msg(msg.read_text(), f"eventpoint_msgs/msg/{msg.stem}"))
    typestore.register(types)

    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("listen/endpoints", json.dumps([args.listen]))
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)
    subscriber = session.declare_subscriber(f"{args.domain}/eventpoint/{args.camera}/**")
    tokens = session.liveliness().declare_subscriber(f"@ros2_lv/{args.domain}/**", history=True)

    received, features, health, seen_tokens, last_attachment_seq, problems = {}, [], [], set(), {}, []
    deadline = time.monotonic() + args.timeout_s
    while (len(features) < args.frames or len(health) < args.health) and time.monotonic() < deadline:
        token = tokens.try_recv()
        if token is not None:
            seen_tokens.add(str(token.key_expr))
            continue
        sample = subscriber.try_recv()
        if sample is None:
            time.sleep(0.005)
            continue
        parts = str(sample.key_expr).split("/")
        # <domain>/eventpoint/<camera>/<topic>/<type>/<hash>
        topic, key_type, key_hash = "/" + "/".join(parts[1:-2]), parts[-2], parts[-1]
        package, kind, rest = key_type.split("::", 2)
        type_name = f"{package}/{kind}/{rest.removeprefix('dds_::').removesuffix('_')}"
        expected_hash = typestore.hash_rihs01(type_name)
        if key_hash != expected_hash:
            problems.append(f"{topic}: type hash {key_hash}, the definitions give {expected_hash}")
        message = typestore.deserialize_cdr(bytes(sample.payload.to_bytes()), type_name)
        attachment = bytes(sample.attachment.to_bytes()) if sample.attachment is not None else b""
        if len(attachment) != 33 or attachment[16] != 16:
            problems.append(f"{topic}: attachment of {len(attachment)} bytes")
        else:
            seq = struct.unpack("<q", attachment[:8])[0]
            if topic in last_attachment_seq and seq != last_attachment_seq[topic] + 1:
                problems.append(f"{topic}: attachment seq {seq} after {last_attachment_seq[topic]}")
            last_attachment_seq[topic] = seq
        received[topic] = received.get(topic, 0) + 1
        if type_name == "eventpoint_msgs/msg/Features":
            first = message.keypoints[0] if len(message.keypoints) else None
            features.append({
                "seq": int(message.seq),
                "t_us": int(message.t_us),
                "stamp": [int(message.header.stamp.sec), int(message.header.stamp.nanosec)],
                "frame_id": message.header.frame_id,
                "keypoints": len(message.keypoints),
                "first": None if first is None else [float(first.x), float(first.y), int(first.track_id)],
            })
        elif type_name == "eventpoint_msgs/msg/Health":
            health.append({
                "seq": int(message.seq),
                "frame_id": message.header.frame_id,
                "state": message.state,
                "reasons": list(message.reasons),
            })
    print(json.dumps({
        "received": received,
        "features": features,
        "health": health,
        "tokens": sorted(seen_tokens),
        "problems": problems,
    }))
    session.close()


if __name__ == "__main__":
    main()
