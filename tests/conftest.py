"""Shared fixtures: the MyBot rig and the paper's reference spots."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np
import pytest

from calib.model.bundled import mybot_urdf
from calib.model.rig import load_rig

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"
"""Test data shipped with the repository (each file says where it comes from)."""


BROWSER_HINT = ("to run them: install Debian's 'chromium' (apt-get install chromium) "
                "and set CALIB_REQUIRE_BROWSER=1")
"""How to run the tests marked ``browser`` that this machine skipped."""

_skipped_browser: list[str] = []


def pytest_configure(config):
    config.addinivalue_line("markers", "browser: renders the viewer in headless Chromium (skip with -m 'not browser')")


@pytest.fixture(autouse=True)
def _browser_present(request):
    """A ``browser`` test runs only with Chromium: skipped without it, failed without it if
    CALIB_REQUIRE_BROWSER=1 (as .ci/run sets)."""
    if request.node.get_closest_marker("browser") is None:
        return
    from browser import find_chromium

    if find_chromium() is not None:
        return
    if os.environ.get("CALIB_REQUIRE_BROWSER") == "1":
        pytest.fail("no chromium and CALIB_REQUIRE_BROWSER=1: install Debian's 'chromium' (apt-get install chromium)")
    _skipped_browser.append(request.node.nodeid)
    pytest.skip(f"no chromium; {BROWSER_HINT}")


def pytest_terminal_summary(terminalreporter):
    if _skipped_browser:
        terminalreporter.write_line(f"{len(_skipped_browser)} browser test(s) skipped (no chromium); {BROWSER_HINT}")


@pytest.fixture(scope="session")
def mybot():
    """The embedded MyBot rig with the paper's 34 parameters."""
    return load_rig(mybot_urdf())


@pytest.fixture(scope="session")
def paper_vectors():
    """Rows of tests/data/mybot_vectors.csv: (errors, q (7,), spots (3, 2))."""
    with open(DATA / "mybot_vectors.csv", newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    header, body = rows[0], rows[1:]
    assert header[:8] == ["errors", "j1", "j2", "j3", "j4", "j5", "j6", "j7"]
    return [(r[0], np.array(r[1:8], dtype=float), np.array(r[8:14], dtype=float).reshape(3, 2)) for r in body]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
