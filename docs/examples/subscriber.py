#!/usr/bin/env python3
"""A downstream consumer of the EventPoint daemon, in Python (PyPI: eclipse-zenoh,
jsonschema).

Subscribes to eventpoint/<camera>/{features,matches,homography,stats}, checks every
sample against the shipped JSON Schemas (docs/schemas) and its zenoh encoding, and
checks what the schemas cannot: sequence numbers only grow, a frame's three messages
agree, and every match points at keypoints that exist in both frames. Prints one JSON
summary line; exits 1 on the first message that breaks the contract.

    python3 docs/examples/subscriber.py --connect tcp/127.0.0.1:7447 --frames 20
"""

import argparse
import json
import pathlib
import sys
import time

import jsonschema
import zenoh

KEYS = ("features", "matches", "homography", "stats")
NAMES = {"features": "Features", "matches": "Matches", "homography": "Homography", "stats": "Stats"}


def fail(what):
    print(f"contract broken: {what}", file=sys.stderr)
    sys.exit(1)


def main():
    here = pathlib.Path(__file__).resolve().parent
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", action="append", default=[], help="zenoh endpoint to connect to (a daemon or router)")
    parser.add_argument("--listen", action="append", default=[], help="zenoh endpoint to listen on (daemons connect)")
    parser.add_argument("--camera", default="cam0")
    parser.add_argument("--schemas", type=pathlib.Path, default=here.parent / "schemas")
    parser.add_argument("--frames", type=int, default=10, help="stop after this many complete frames")
    parser.add_argument("--timeout-s", type=float, default=60.0, help="give up after this long")
    args = parser.parse_args()

    validators = {}
    for key in KEYS:
        schema = json.loads((args.schemas / f"{key}.json").read_text())
        validators[key] = jsonschema.validators.validator_for(schema)(schema)

    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("connect/endpoints", json.dumps(args.connect))
    config.insert_json5("listen/endpoints", json.dumps(args.listen))
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)
    subscriber = session.declare_subscriber(f"eventpoint/{args.camera}/*")

    counts = {key: 0 for key in KEYS}
    last_seq = {}
    frames = {}  # seq -> {key: message}
    keypoints_of = {}  # seq -> keypoint count
    complete = 0
    deadline = time.monotonic() + args.timeout_s
    while complete < args.frames:
        if time.monotonic() > deadline:
            fail(f"only {complete} complete frames within {args.timeout_s} s (seen {counts})")
        sample = subscriber.try_recv()
        if sample is None:
            time.sleep(0.005)
            continue
        key = str(sample.key_expr).rsplit("/", 1)[-1]
        if key not in KEYS:
            continue
        message = json.loads(sample.payload.to_bytes())
        version = message["header"]["version"]
        expected = f"application/json;eventpoint.{NAMES[key]}/{version}"
        if str(sample.encoding) != expected:
            fail(f"{key}: encoding {sample.encoding}, expected {expected}")
        errors = sorted(validators[key].iter_errors(message), key=lambda e: e.path)
        if errors:
            fail(f"{key}: {errors[0].message} at {list(errors[0].path)}")
        seq = message["header"]["seq"]
        if key in last_seq and seq <= last_seq[key]:
            fail(f"{key}: seq {seq} after {last_seq[key]}")
        last_seq[key] = seq
        counts[key] += 1
        if key == "stats":
            continue
        frame = frames.setdefault(seq, {})
        frame[key] = message
        if len(frame) < 3:
            continue
        features, matches, homography = frame["features"], frame["matches"], frame["homography"]
        del frames[seq]
        keypoints_of[seq] = len(features["keypoints"])
        if len({features["t_us"], matches["t_us"], homography["t_us"]}) != 1:
            fail(f"frame {seq}: its messages disagree on t_us")
        for pair in ("to_previous", "to_keyframe"):
            matched, estimate = matches[pair], homography[pair]
            if (matched is None) != (estimate is None):
                fail(f"frame {seq}: {pair} in one message only")
            if matched is None:
                continue
            earlier = matched["earlier"]["seq"]
            if earlier >= seq:
                fail(f"frame {seq}: {pair} from a later frame {earlier}")
            if estimate["matches"] != len(matched["matches"]):
                fail(f"frame {seq}: {pair} homography counts {estimate['matches']} of {len(matched['matches'])} matches")
            for m in matched["matches"]:
                if m["j"] >= keypoints_of[seq] or (earlier in keypoints_of and m["i"] >= keypoints_of[earlier]):
                    fail(f"frame {seq}: {pair} match {m} out of range")
        complete += 1
    print(json.dumps({"complete_frames": complete, "messages": counts, "last_seq": last_seq}))
    session.close()


if __name__ == "__main__":
    main()
