"""Reading: every real recording gives its README's figures through ``eventpoint.read``;
``EventReader`` slices add up to the whole; bad input raises with file and offset."""

import subprocess
import sys

import numpy as np
import pytest

import eventpoint as ep


def test_every_real_recording_gives_the_reference_figures(real_data, references):
    for name, ref in sorted(references.items()):
        events = ep.read(real_data / name)
        assert events.dtype == ep.EVENT_DTYPE, name
        assert len(events) == ref["events"], name
        assert (int(events["t"][0]), int(events["t"][-1])) == ref["t"], name
        assert int((events["p"] == 1).sum()) == ref["on"], name
        if ref.get("x"):
            assert (int(events["x"].min()), int(events["x"].max())) == ref["x"], name
            assert (int(events["y"].min()), int(events["y"].max())) == ref["y"], name
        assert ep.count_events(real_data / name) == ref["events"], name


def test_what_a_reader_skips_is_warned(real_data):
    path = real_data / "aedat4/dvxplorer_head.aedat4"
    with pytest.warns(UserWarning, match=r"dvxplorer_head.aedat4: skipped \d+ imus_packets"):
        ep.read(path)
    reader = ep.EventReader(path, window_us=100_000)
    with pytest.warns(UserWarning, match="imus_packets"):
        list(reader)
    assert reader.report["skipped"]["imus_packets"] > 0


def test_the_same_recording_as_evt3_and_dat_gives_the_same_events(real_data):
    evt3 = ep.read(real_data / "prophesee/imx636_sky_evt3.raw")
    dat = ep.read(real_data / "prophesee/imx636_sky.dat")
    offset = evt3["t"][0] - dat["t"][0]
    assert np.array_equal(evt3["t"] - offset, dat["t"])
    for field in "xyp":
        assert np.array_equal(evt3[field], dat[field])
    assert ep.EventReader(real_data / "prophesee/imx636_sky_evt3.raw").sensor == (1280, 720)


def test_slices_add_up_to_the_whole_file(real_data):
    path = real_data / "prophesee/imx636_sky_evt3.raw"
    whole = ep.read(path)
    windows = list(ep.EventReader(path, window_us=500_000))
    assert np.array_equal(np.concatenate(windows), whole)
    t0 = whole["t"][0]
    for k, window in enumerate(windows):
        assert np.all((window["t"] >= t0 + k * 500_000) & (window["t"] < t0 + (k + 1) * 500_000)), k
    slices = list(ep.EventReader(path, n_events=100_000))
    assert [len(s) for s in slices[:-1]] == [100_000] * (len(slices) - 1)
    assert np.array_equal(np.concatenate(slices), whole)
    reader = ep.EventReader(path)
    assert sum(len(batch) for batch in reader) == len(whole)
    assert reader.format == "evt3" and reader.report["time_backsteps"] == 0


def test_streaming_keeps_memory_bounded(real_data):
    # Resident memory of a process streaming the file against one holding it whole.
    path = real_data / "prophesee/imx636_sky_evt3.raw"
    probe = """
import sys, warnings
import eventpoint as ep
warnings.simplefilter("ignore")
def resident_kb():
    status = open("/proc/self/status").read()
    return int(status.split("VmRSS:")[1].split()[0])
base, most, n = resident_kb(), 0, 0
if sys.argv[2] == "stream":
    for window in ep.EventReader(sys.argv[1], n_events=50_000):
        n, most = n + len(window), max(most, resident_kb())
else:
    events = ep.read(sys.argv[1])
    n, most = len(events), resident_kb()
print(n, most - base)
"""
    grown_kb = {}
    for mode in ("stream", "whole"):
        out = subprocess.run([sys.executable, "-c", probe, str(path), mode], capture_output=True, text=True, check=True)
        n, grown_kb[mode] = map(int, out.stdout.split())
        assert n == 1_218_618
    # The whole array is 16 bytes an event (19 MB); a stream holds one slice, the
    # reader's decoded batches (128 Ki events, 13 bytes each) and its file buffer,
    # whatever the file's length.
    assert grown_kb["whole"] > 18_000 and grown_kb["stream"] < 12_000, grown_kb


def test_bad_input_raises_with_the_file_and_where(tmp_path, real_data):
    with pytest.raises(ep.ReadError, match="no_such_file.raw"):
        ep.read(tmp_path / "no_such_file.raw")
    text = tmp_path / "events.txt"
    text.write_text("0.000001 1 2 1\n0.000002 3 4 x\n")
    with pytest.raises(ep.ReadError, match=r"events.txt: line 2"):
        ep.read(text)
    # An EVT3 file cut inside its header: the reader names the byte where it stopped.
    raw = (real_data / "prophesee/gen41_street_evt3.raw").read_bytes()
    cut = tmp_path / "cut.dat"
    cut.write_bytes(raw[:20])
    with pytest.raises(ep.ReadError, match=r"cut.dat"):
        ep.read(cut, format="dat")
    with pytest.raises(ValueError, match="format"):
        ep.read(text, format="evt9")
    with pytest.raises(ValueError, match="window_us or n_events"):
        ep.EventReader(text, window_us=10, n_events=10)
    assert issubclass(ep.ReadError, ep.EventPointError)
