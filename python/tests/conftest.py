"""Where the tests find the shared real recordings, their reference figures, and the
``eventpoint`` CLI the package is checked against."""

import os
import pathlib
import re
import shutil

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def real_data() -> pathlib.Path:
    """``$EVENTPOINT_REAL_DATA``, else ``../shared/data/real`` beside the checkout;
    missing data fails: these files are the readers' reference."""
    folder = pathlib.Path(os.environ.get("EVENTPOINT_REAL_DATA", REPO.parent / "shared" / "data" / "real"))
    assert (folder / "README.md").is_file(), f"real recordings not found at {folder} (set EVENTPOINT_REAL_DATA)"
    return folder


def _numbers(text: str) -> list:
    return [int(n.replace(",", "")) for n in re.findall(r"\d[\d,]*", text)]


@pytest.fixture(scope="session")
def references(real_data) -> dict:
    """The README's figures per file: events, first and last t, x and y ranges (where
    given) and ON count, read from its table and its list of RPG slices."""
    text = (real_data / "README.md").read_text()
    figures = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 8 or "/" not in cells[0] or "*" in cells[0]:
            continue
        t = _numbers(cells[4])
        figures[cells[0]] = {
            "events": _numbers(cells[3])[0],
            "t": (t[-2], t[-1]),
            "x": tuple(_numbers(cells[5])),
            "y": tuple(_numbers(cells[6])),
            "on": _numbers(cells[7])[0],
        }
    for name, t0, t1, on in re.findall(r"(\w+)\s+([\d,]+)\.\.([\d,]+)\s+\(ON\s+([\d,]+)\)", text):
        figures[f"rpg_ecd/{name}/events.txt"] = {
            "events": 30_000,
            "t": (_numbers(t0)[0], _numbers(t1)[0]),
            "on": _numbers(on)[0],
        }
    assert len(figures) >= 15, f"the README's table gave only {sorted(figures)}"
    return figures


@pytest.fixture(scope="session")
def cli() -> pathlib.Path:
    """The ``eventpoint`` binary: ``$EVENTPOINT_BIN``, else the build ``cargo test``
    leaves in the target folder (debug, then release), else one on ``PATH``."""
    if os.environ.get("EVENTPOINT_BIN"):
        return pathlib.Path(os.environ["EVENTPOINT_BIN"])
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    for profile in ("debug", "release"):
        if (target / profile / "eventpoint").is_file():
            return target / profile / "eventpoint"
    found = shutil.which("eventpoint")
    assert found, "no eventpoint binary: run `cargo build` (or set EVENTPOINT_BIN)"
    return pathlib.Path(found)
