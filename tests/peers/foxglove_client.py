#!/usr/bin/env python3
"""A Foxglove WebSocket client (PyPI websockets and protobuf), for tests/foxglove.rs:
what the Foxglove app receives from the daemon's live view. It speaks the
`foxglove.sdk.v1` subprotocol, subscribes to the camera's Tencode frame, annotations and
features channels, decodes the protobuf messages with the schemas the server advertises,
and pairs them by log time.

    python3 tests/peers/foxglove_client.py --url ws://127.0.0.1:PORT --camera cam --frames 5

Prints one JSON object with, per complete frame, the image size, the annotations' keypoint
points and the features message's keypoints.
"""

import argparse
import asyncio
import base64
import json
import struct
import time

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory


def message_class(channel):
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


async def run(args):
    deadline = time.monotonic() + args.timeout_s
    while True:
        try:
            ws = await websockets.connect(args.url, subprotocols=["foxglove.sdk.v1"], max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)
    wanted = {f"/eventpoint/{args.camera}/{t}": t for t in ("frame", "annotations", "features")}
    channels, by_sub, frames = {}, {}, {}
    async with ws:
        while len(channels) < len(wanted):
            message = await asyncio.wait_for(ws.recv(), timeout=args.timeout_s)
            if isinstance(message, str):
                m = json.loads(message)
                if m["op"] == "advertise":
                    for ch in m["channels"]:
                        if ch["topic"] in wanted:
                            channels[wanted[ch["topic"]]] = ch
        subscriptions = []
        for sub_id, (name, ch) in enumerate(channels.items(), start=1):
            by_sub[sub_id] = (name, ch, message_class(ch) if ch["encoding"] == "protobuf" else None)
            subscriptions.append({"id": sub_id, "channelId": ch["id"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
        complete = []
        while len(complete) < args.frames and time.monotonic() < deadline:
            message = await asyncio.wait_for(ws.recv(), timeout=args.timeout_s)
            if isinstance(message, str) or message[0] != 1:
                continue
            sub_id, log_time = struct.unpack_from("<IQ", message, 1)
            name, ch, cls = by_sub[sub_id]
            payload = message[13:]
            frame = frames.setdefault(log_time, {})
            if name == "frame":
                image = cls.FromString(payload)
                frame["image"] = [image.width, image.height, image.encoding, len(image.data)]
            elif name == "annotations":
                overlay = cls.FromString(payload)
                frame["points"] = [[p.x, p.y] for p in overlay.points[0].points] if overlay.points else []
            else:
                frame["keypoints"] = [[k["x"], k["y"]] for k in json.loads(payload)["keypoints"]]
            if len(frame) == 3:
                complete.append({"log_time": log_time, **frames.pop(log_time)})
    schemas = {name: [ch["encoding"], ch["schemaName"]] for name, ch in channels.items()}
    print(json.dumps({"frames": complete, "schemas": schemas}))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--url", required=True)
    parser.add_argument("--camera", default="cam0")
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--timeout-s", type=float, default=60.0)
    asyncio.run(run(parser.parse_args()))


if __name__ == "__main__":
    main()
