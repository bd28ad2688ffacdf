#!/usr/bin/env python3
"""Reading speed into numpy, side by side in one run: ``eventpoint.read`` against the
Rust reader alone (``eventpoint.count_events``: the same decoder, no array), evlib
(``load_events(...).collect()``, its Polars frame) and, for AEDAT4, dv-processing
(``MonoCameraRecording`` batches as numpy).

    pip install ./python evlib==0.13.2     # dv-processing: scripts/setup installs it
    python3 python/benchmarks/read_speed.py --data ../shared/data/real --long-mev 20

Prints a Markdown table of million events per second (best of ``--repeats``) and each
reader's ratio to the Rust reader, and the CPU. Needs a release build of the package
(``pip install ./python``; the test command's build is a debug one) and a quiet machine.
"""

import argparse
import importlib.util
import pathlib
import platform
import subprocess
import tempfile
import time
import warnings

import eventpoint as ep

warnings.simplefilter("ignore", UserWarning)  # what the readers skip is not the point here


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def best_seconds(read, repeats: int, min_total_s: float = 0.3) -> float:
    """The fastest of ``repeats`` timings, each as many calls as take ``min_total_s``."""
    calls = 1
    while True:
        started = time.perf_counter()
        for _ in range(calls):
            read()
        elapsed = time.perf_counter() - started
        if elapsed >= min_total_s or calls >= 1 << 12:
            break
        calls *= 2
    times = [elapsed / calls]
    for _ in range(repeats - 1):
        started = time.perf_counter()
        for _ in range(calls):
            read()
        times.append((time.perf_counter() - started) / calls)
    return min(times)


def readers(path: pathlib.Path):
    """(name, function) of every reader that reads ``path``."""
    yield "Rust reader (count_events)", lambda: ep.count_events(path)
    yield "eventpoint.read → numpy", lambda: ep.read(path)
    if importlib.util.find_spec("evlib") and path.suffix != ".aedat4":
        import evlib

        yield "evlib load_events(sort=False).collect()", lambda: evlib.load_events(str(path), sort=False).collect()
        yield "evlib load_events().collect() (sorted)", lambda: evlib.load_events(str(path)).collect()
    if path.suffix == ".aedat4" and importlib.util.find_spec("dv_processing"):
        import dv_processing as dv

        def dv_read():
            recording = dv.io.MonoCameraRecording(str(path))
            batches = []
            while True:
                batch = recording.getNextEventBatch()
                if batch is None:
                    break
                batches.append(batch.numpy())
            return batches

        yield "dv-processing MonoCameraRecording → numpy", dv_read


def long_evt3(cli: str, folder: pathlib.Path, mev: float) -> pathlib.Path:
    """A 1280×720 EVT3 recording of about ``mev`` million events from the simulator."""
    out = folder / "long_1280x720.raw"
    duration_ms = max(100, int(mev * 1e6 / 18e6 * 1000))  # ~18 Mev/s at 700 px/s (docs/evaluation.md)
    subprocess.run(
        [cli, "simulate", "--out", str(out), "--sensor", "1280x720", "--texture", "polygons",
         "--duration-ms", str(duration_ms), "--speed-px-s", "700", "--noise-hz", "1"],
        check=True, capture_output=True,
    )
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=pathlib.Path, default=pathlib.Path("../shared/data/real"))
    parser.add_argument("--long-mev", type=float, default=20.0, help="events of the generated EVT3 file, millions (0: none)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--cli", default="target/release/eventpoint", help="the eventpoint binary that simulates the long file")
    args = parser.parse_args()
    if ep._eventpoint._debug_build:
        raise SystemExit("this is a debug build of the package (the test command's): pip install ./python first")

    files = [args.data / "prophesee/gen41_street_evt3.raw", args.data / "aedat4/dvxplorer_head.aedat4"]
    with tempfile.TemporaryDirectory() as tmp:
        if args.long_mev > 0:
            files.append(long_evt3(args.cli, pathlib.Path(tmp), args.long_mev))
        print(f"CPU: {cpu_name()}; Python {platform.python_version()}; best of {args.repeats}\n")
        print("| file | events | reader | Mev/s | vs Rust reader |")
        print("|---|---|---|---|---|")
        for path in files:
            n = ep.count_events(path)
            baseline = None
            for name, read in readers(path):
                mev_s = n / best_seconds(read, args.repeats) / 1e6
                baseline = baseline or mev_s
                print(f"| {path.name} | {n:,} | {name} | {mev_s:.0f} | {mev_s / baseline:.2f} |", flush=True)


if __name__ == "__main__":
    main()
