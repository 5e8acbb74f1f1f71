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


def shared_dir() -> Path:
    """The project's shared folder (../shared beside the repository)."""
    candidates = [os.environ.get("CALIB_SHARED_DIR"), ROOT.parent / "shared", Path("/work/shared")]
    for c in candidates:
        if c and (Path(c) / "mybot_vectors.csv").is_file():
            return Path(c)
    raise FileNotFoundError("../shared/mybot_vectors.csv not found; set CALIB_SHARED_DIR to the shared folder")


@pytest.fixture(scope="session")
def mybot():
    """The embedded MyBot rig with the paper's 34 parameters."""
    return load_rig(mybot_urdf())


@pytest.fixture(scope="session")
def paper_vectors():
    """Rows of ../shared/mybot_vectors.csv: (errors, q (7,), spots (3, 2))."""
    with open(shared_dir() / "mybot_vectors.csv", newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    header, body = rows[0], rows[1:]
    assert header[:8] == ["errors", "j1", "j2", "j3", "j4", "j5", "j6", "j7"]
    return [(r[0], np.array(r[1:8], dtype=float), np.array(r[8:14], dtype=float).reshape(3, 2)) for r in body]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
