#!/usr/bin/env python3
"""A ROS 2 event camera node as rmw_zenoh would carry it, for tests/ros2.rs, written
with PyPI eclipse-zenoh and rosbags only (no ROS 2 install): liveliness tokens for its
node and publisher, EventPacket messages in CDR (rosbags, from the event_camera_msgs
definition) on rmw_zenoh's data key, each with rmw_zenoh's attachment (sequence number,
source timestamp, GID).

    python3 tests/peers/ros2_camera.py --listen tcp/127.0.0.1:PORT --events cam.csv \
        --topic /dvs/events --skip 5

Reads t_us,x,y,p rows, sends them as `libcaer` packets of --packet-us each, at real
time, after --wait-s; leaves packet number --skip out (a gap the daemon must count).
Prints one JSON line: packets and events sent.
"""

import argparse
import json
import struct
import sys
import time
from pathlib import Path

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ros2_bag import EVENT_PACKET, EVENT_PACKET_MSG, libcaer  # noqa: E402

KEY_TYPE = "event_camera_msgs::msg::dds_::EventPacket_"


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--listen", required=True)
    parser.add_argument("--events", type=Path, required=True)
    parser.add_argument("--topic", default="/dvs/events")
    parser.add_argument("--domain", type=int, default=0)
    parser.add_argument("--packet-us", type=int, default=5000)
    parser.add_argument("--skip", type=int, default=-1, help="sequence number not to send")
    parser.add_argument("--wait-s", type=float, default=2.0)
    args = parser.parse_args()

    rows = np.loadtxt(args.events, delimiter=",", comments="#", skiprows=2, dtype=np.int64, ndmin=2)
    sensor = next(l for l in args.events.read_text().splitlines() if l.startswith("# sensor")).split()[-1]
    width, height = (int(v) for v in sensor.split("x"))

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    typestore.register(get_types_from_msg(EVENT_PACKET_MSG, EVENT_PACKET))
    Packet = typestore.types[EVENT_PACKET]
    Header = typestore.types["std_msgs/msg/Header"]
    Time = typestore.types["builtin_interfaces/msg/Time"]
    type_hash = typestore.hash_rihs01(EVENT_PACKET)

    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("listen/endpoints", json.dumps([args.listen]))
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)
    zid = str(session.zid())
    topic = args.topic.strip("/")
    mangled = "%" + topic.replace("/", "%")
    qos = "::,10:,:,:,,"
    node = session.liveliness().declare_token(f"@ros2_lv/{args.domain}/{zid}/0/0/NN/%/%/dvs_camera")
    publisher_token = session.liveliness().declare_token(
        f"@ros2_lv/{args.domain}/{zid}/0/10/MP/%/%/dvs_camera/{mangled}/{KEY_TYPE}/{type_hash}/{qos}"
    )
    publisher = session.declare_publisher(f"{args.domain}/{topic}/{KEY_TYPE}/{type_hash}")
    gid = bytes(range(100, 116))
    time.sleep(args.wait_s)

    t = rows[:, 0]
    starts = np.arange(t[0], t[-1] + 1, args.packet_us)
    sent_packets = sent_events = 0
    wall0, t0 = time.monotonic(), int(t[0])
    for seq, start in enumerate(starts, start=1):
        chunk = rows[(t >= start) & (t < start + args.packet_us)]
        due = (start + args.packet_us - t0) * 1e-6
        time.sleep(max(0.0, due - (time.monotonic() - wall0)))
        if seq == args.skip or len(chunk) == 0:
            continue
        base_us = int(chunk[0, 0])
        msg = Packet(
            header=Header(stamp=Time(sec=base_us // 1_000_000, nanosec=base_us % 1_000_000 * 1000), frame_id="dvs"),
            height=height, width=width, seq=seq, time_base=base_us * 1000, encoding="libcaer", is_bigendian=0,
            events=np.frombuffer(libcaer(chunk[:, 0], chunk[:, 1], chunk[:, 2], chunk[:, 3], base_us), dtype=np.uint8),
        )
        attachment = struct.pack("<qq", seq, time.time_ns()) + bytes([16]) + gid
        publisher.put(bytes(typestore.serialize_cdr(msg, EVENT_PACKET)), attachment=attachment)
        sent_packets += 1
        sent_events += len(chunk)
    time.sleep(0.5)
    print(json.dumps({"packets": sent_packets, "events": sent_events, "type_hash": type_hash}))
    publisher_token.undeclare()
    node.undeclare()
    session.close()


if __name__ == "__main__":
    main()
