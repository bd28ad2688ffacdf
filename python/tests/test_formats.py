"""The formats without a real recording in ../shared/data/real, read through
``eventpoint.read`` from files that other tools write: the CLI's own writers (npy, CSV,
RPG text, EVT3), PyPI ``rosbags`` (rosbag2 bags, both storages) and h5py (DSEC
``events.h5``, as DSEC's tools write it)."""

import pathlib
import subprocess
import sys

import numpy as np
import pytest

import eventpoint as ep

PEERS = pathlib.Path(__file__).resolve().parents[2] / "tests" / "peers"


def test_files_the_cli_writes_read_back_event_for_event(tmp_path, real_data, cli):
    source = real_data / "rpg_ecd/shapes_translation/events.txt"
    original = ep.read(source)
    for name in ("events.npy", "events.csv", "events.raw"):
        out = tmp_path / name
        subprocess.run([cli, "convert", source, out, "--sensor", "240x180"], check=True, capture_output=True)
        assert np.array_equal(ep.read(out), original), name


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_rosbag2_bags_written_by_rosbags_read_back(tmp_path, storage):
    pytest.importorskip("rosbags", reason="the bag writer needs rosbags (scripts/setup installs it)")
    subprocess.run([sys.executable, PEERS / "ros2_bag.py", tmp_path, storage], check=True)
    for camera in ("davis", "davis_cmp", "prophesee"):
        expected = np.loadtxt(tmp_path / f"{camera}.csv", delimiter=",", skiprows=2, dtype=np.int64, ndmin=2)
        events = ep.read(tmp_path / "bag", topic=f"/{camera}/events")
        assert len(events) >= 600, camera
        for column, field in enumerate("txyp"):
            assert np.array_equal(events[field], expected[:, column]), (camera, field)
    assert ep.EventReader(tmp_path / "bag", topic="/davis/events").sensor == (346, 260)


def test_dsec_events_h5_written_by_h5py_reads_back(tmp_path):
    if "dsec" not in ep._eventpoint._features:
        pytest.skip("a build without the dsec feature (pip install ./python -C build-args='--features dsec')")
    h5py = pytest.importorskip("h5py")
    hdf5plugin = pytest.importorskip("hdf5plugin")
    rng = np.random.default_rng(7)
    n, t_offset = 20_000, 51_000_123
    t = np.sort(rng.integers(0, 300_000, n)).astype(np.uint32)
    x, y = rng.integers(0, 640, n).astype(np.uint16), rng.integers(0, 480, n).astype(np.uint16)
    p = rng.integers(0, 2, n).astype(np.uint8)
    path = tmp_path / "events.h5"
    blosc = hdf5plugin.Blosc(cname="zstd", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE)
    with h5py.File(path, "w") as f:
        group = f.create_group("events")
        for name, data in (("x", x), ("y", y), ("t", t), ("p", p)):
            group.create_dataset(name, data=data, chunks=(1024,), **blosc)
        f.create_dataset("t_offset", data=np.int64(t_offset))
        f.create_dataset("ms_to_idx", data=np.searchsorted(t, np.arange(302) * 1000).astype(np.uint64))
    events = ep.read(path, sensor=(640, 480))
    assert np.array_equal(events["t"], t.astype(np.int64) + t_offset)
    assert np.array_equal(events["x"], x) and np.array_equal(events["y"], y) and np.array_equal(events["p"], p)
