#!/usr/bin/env python3
"""Reading speed into numpy, side by side in one run: ``eventpoint.read`` against the
Rust reader loading the file into its own columns (``formats::read_file``, what a Rust
program reading a whole file does: the baseline), the Rust reader streaming without
keeping the events (``count_events``), evlib (``load_events(...).collect()``, its Polars
frame) and, for AEDAT4, dv-processing (``MonoCameraRecording`` batches as numpy).

    pip install ./python evlib==0.13.2     # dv-processing: scripts/setup installs it
    python3 python/benchmarks/read_speed.py --data ../shared/data/real --long-mev 20

Prints a Markdown table of million events per second (best of ``--repeats``, the readers
taking turns) and each reader's ratio to the baseline, and the CPU. Needs a release build of the package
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


def calls_for(read, min_total_s: float = 0.2) -> int:
    """How many calls of ``read`` take about ``min_total_s`` (a timing's unit)."""
    calls = 1
    while True:
        started = time.perf_counter()
        for _ in range(calls):
            read()
        if time.perf_counter() - started >= min_total_s or calls >= 1 << 12:
            return calls
        calls *= 2


def best_seconds(readers: dict, repeats: int) -> dict:
    """The fastest timing per call of each reader over ``repeats`` rounds in which they
    take turns, so that a change of the machine's load meets them all."""
    calls = {name: calls_for(read) for name, read in readers.items()}
    best = {name: float("inf") for name in readers}
    for _ in range(repeats):
        for name, read in readers.items():
            started = time.perf_counter()
            for _ in range(calls[name]):
                read()
            best[name] = min(best[name], (time.perf_counter() - started) / calls[name])
    return best


def readers(path: pathlib.Path):
    """(name, function) of every reader that reads ``path``."""
    yield "Rust reader into its columns (baseline)", lambda: ep._eventpoint._read_into_columns(path)
    yield "eventpoint.read → numpy", lambda: ep.read(path)
    yield "Rust reader streaming, events not kept (count_events)", lambda: ep.count_events(path)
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
    duration_ms = max(100, int(mev * 1e6 / 6e6 * 1000))  # polygons at 700 px/s: about 6 Mev/s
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
        print("| file | events | reader | Mev/s | vs baseline |")
        print("|---|---|---|---|---|")
        for path in files:
            n = ep.count_events(path)
            seconds = best_seconds(dict(readers(path)), args.repeats)
            baseline = next(iter(seconds.values()))
            for name, s in seconds.items():
                print(f"| {path.name} | {n:,} | {name} | {n / s / 1e6:.0f} | {baseline / s:.2f} |", flush=True)


if __name__ == "__main__":
    main()
