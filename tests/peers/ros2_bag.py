#!/usr/bin/env python3
"""An independent writer of ROS 2 event-camera bags, for tests/ros2.rs: rosbag2 bags
(sqlite3 or mcap storage) written by PyPI `rosbags` from the event_camera_msgs
definition, with payloads encoded here from event_camera_codecs' layouts, not by
EventPoint's code.

    python3 tests/peers/ros2_bag.py OUT_DIR sqlite3|mcap

Writes OUT_DIR/bag (the bag directory) and OUT_DIR/<camera>.csv (the events each topic
holds, t_us,x,y,p) and OUT_DIR/triggers.csv.
"""

import struct
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

EVENT_PACKET = "event_camera_msgs/msg/EventPacket"
EVENT_PACKET_MSG = """
std_msgs/Header header
uint32 height
uint32 width
uint64 seq
uint64 time_base
string encoding
uint8 is_bigendian
uint8[] events
"""
WIDTH, HEIGHT = 346, 260


def events(rng, n, t0_us, span_us):
    t = np.sort(rng.integers(t0_us, t0_us + span_us, n))
    return t, rng.integers(0, WIDTH, n), rng.integers(0, HEIGHT, n), rng.integers(0, 2, n)


def libcaer(t_us, x, y, p, base_us):
    """8 bytes an event: u32 (x << 17 | y << 2 | p << 1 | valid), i32 µs after the
    packet's base, wrapped to 31 bits (the sensor's counter)."""
    out = bytearray()
    for ti, xi, yi, pi in zip(t_us, x, y, p):
        out += struct.pack("<Ii", int(xi) << 17 | int(yi) << 2 | int(pi) << 1 | 1, int(ti - base_us) % (1 << 31))
    return bytes(out)


def libcaer_cmp(t_us, x, y, p, base_us):
    """16-bit words: TIME_HIGH (0), TIME_LOW (1), ADDR_X (2), ADDR_Y (3) per event; runs of
    events at one time and column as VECT_BASE_Y (4) + VECT_8 (5)."""
    words, high, low = [], None, None
    k = 0
    while k < len(t_us):
        dt = int(t_us[k] - base_us)
        if dt >> 12 != high:
            high = dt >> 12
            words.append(0 << 12 | high)
        if dt & 0xFFF != low:
            low = dt & 0xFFF
            words.append(1 << 12 | low)
        words.append(2 << 12 | int(x[k]))
        # Events k.. at the same time and column with one polarity within 8 rows: a vector.
        run = [k]
        while (
            k + len(run) < len(t_us)
            and t_us[k + len(run)] == t_us[k]
            and x[k + len(run)] == x[k]
            and p[k + len(run)] == p[k]
            and 0 < y[k + len(run)] - y[k] < 8
            and y[k + len(run)] > y[run[-1]]
        ):
            run.append(k + len(run))
        if len(run) > 1:
            words.append(4 << 12 | int(p[k]) << 11 | int(y[k]))
            valid = sum(1 << int(y[j] - y[k]) for j in run)
            words.append(5 << 12 | valid)
        else:
            words.append(3 << 12 | int(p[k]) << 11 | int(y[k]))
        k += len(run)
    return struct.pack(f"<{len(words)}H", *words)


def mono(t_us, x, y, p, base_ns):
    out = bytearray()
    for ti, xi, yi, pi in zip(t_us, x, y, p):
        out += struct.pack("<Q", int(pi) << 63 | int(yi) << 48 | int(xi) << 32 | (int(ti) * 1000 - base_ns))
    return bytes(out)


def main():
    out, storage = Path(sys.argv[1]), sys.argv[2]
    rng = np.random.default_rng(7)
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    typestore.register(get_types_from_msg(EVENT_PACKET_MSG, EVENT_PACKET))
    Packet = typestore.types[EVENT_PACKET]
    Header = typestore.types["std_msgs/msg/Header"]
    Time = typestore.types["builtin_interfaces/msg/Time"]
    String = typestore.types["std_msgs/msg/String"]
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
    epoch_us = 1_702_309_120_000_000  # host time of the recording, µs since the epoch
    cameras = {}
    with Writer(out / "bag", version=8, storage_plugin=plugin) as bag:
        topics = {
            name: bag.add_connection(f"/{name}/events", EVENT_PACKET, typestore=typestore)
            for name in ("davis", "davis_cmp", "prophesee", "sync")
        }
        notes = bag.add_connection("/notes", "std_msgs/msg/String", typestore=typestore)

        def write(name, k, encoding, time_base, payload, stamp_us):
            stamp = Header(stamp=Time(sec=stamp_us // 1_000_000, nanosec=stamp_us % 1_000_000 * 1000), frame_id=name)
            msg = Packet(
                header=stamp, height=HEIGHT, width=WIDTH, seq=k, time_base=time_base, encoding=encoding,
                is_bigendian=0, events=np.frombuffer(payload, dtype=np.uint8),
            )
            bag.write(topics[name], stamp_us * 1000, typestore.serialize_cdr(msg, EVENT_PACKET))

        for k in range(3):
            # libcaer: the sensor counter's 31 bits roll over inside the second packet;
            # as libcaer_driver does, each packet's time base has the rollovers so far.
            t0 = epoch_us + (1 << 31) - 20_000 + k * 15_000
            ev = events(rng, 400, t0, 10_000)
            cameras.setdefault("davis", []).append(ev)
            base_us = epoch_us + (int(ev[0][0] - epoch_us) >> 31 << 31)
            write("davis", k, "libcaer", base_us * 1000, libcaer(*ev, base_us), int(t0))
            # libcaer_cmp: times in µs after a µs time base; with vectors.
            t0 = epoch_us + 30_000 * k
            t, x, y, p = events(rng, 300, t0, 20_000)
            # Stack some events in columns so the encoder makes vectors.
            t[::3], x[::3] = t[::3], x[::3]
            t[1::3], x[1::3], y[1::3], p[1::3] = t[::3][: len(t[1::3])], x[::3][: len(t[1::3])], np.minimum(y[::3][: len(t[1::3])] + 3, HEIGHT - 1), p[::3][: len(t[1::3])]
            order = np.lexsort((y, x, t))
            t, x, y, p = t[order], x[order], y[order], p[order]
            keep = np.ones(len(t), bool)
            keep[1:] = ~((t[1:] == t[:-1]) & (x[1:] == x[:-1]) & (y[1:] == y[:-1]))
            ev = (t[keep], x[keep], y[keep], p[keep])
            cameras.setdefault("davis_cmp", []).append(ev)
            write("davis_cmp", k, "libcaer_cmp", t0, libcaer_cmp(*ev, t0), int(t0))
            # mono: ns offsets after a ns time base.
            t0 = epoch_us + 40_000 * k
            ev = events(rng, 250, t0, 30_000)
            cameras.setdefault("prophesee", []).append(ev)
            write("prophesee", k, "mono", t0 * 1000, mono(*ev, t0 * 1000), int(t0))
            bag.write(notes, int(t0) * 1000, typestore.serialize_cdr(String(data=f"note {k}"), "std_msgs/msg/String"))
        # trigger: edges of input 2, ns offsets after a ns time base.
        base_ns = epoch_us * 1000
        edges = [(base_ns + 1_000_000 * k + 500, k % 2) for k in range(6)]
        payload = b"".join(struct.pack("<Q", rising << 63 | 2 << 48 | (t - base_ns)) for t, rising in edges)
        write("sync", 0, "trigger", base_ns, payload, epoch_us)
    for name, packets in cameras.items():
        with open(out / f"{name}.csv", "w") as f:
            f.write(f"# sensor {WIDTH}x{HEIGHT}\nt_us,x,y,p\n")
            for t, x, y, p in packets:
                for row in zip(t, x, y, p):
                    f.write(",".join(str(int(v)) for v in row) + "\n")
    with open(out / "triggers.csv", "w") as f:
        f.write("t_us,id,rising\n")
        for t, rising in edges:
            f.write(f"{t // 1000},2,{rising}\n")


if __name__ == "__main__":
    main()
