"""The package's example scripts run as their docstrings say."""

import pathlib
import subprocess
import sys

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def test_track_and_plot_writes_its_picture(tmp_path, real_data):
    picture = tmp_path / "tracks.png"
    run = subprocess.run(
        [sys.executable, EXAMPLES / "track_and_plot.py", real_data / "aedat4/dvxplorer_head.aedat4",
         "--frames", "4", "--out", picture],
        capture_output=True, text=True, check=True,
    )
    lines = run.stdout.splitlines()
    assert [line.split(":")[0] for line in lines[:4]] == [f"frame {k}" for k in range(4)]
    assert lines[-1] == f"wrote {picture}"
    assert picture.stat().st_size > 10_000 and picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
