"""Ctrl-C stops a parallel run at once: a real SIGINT to a real `calib run --jobs 2`, to the parent alone and to
its whole process group, ends every process within 2 s, with exit code 130 and no output."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from image_helpers import SMALL_SETUP

STOP_WITHIN = 2.0
"""Seconds from the signal to the end of every process of the run [s]."""


def _children(pid: int) -> set[int]:
    """The pids whose parent is ``pid`` (Linux /proc)."""
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.add(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _start(args: list[str], cwd: Path, workers: int) -> tuple[subprocess.Popen, set[int]]:
    """`calib ARGS` in a new process group, once it has ``workers`` worker processes busy; (process, workers)."""
    process = subprocess.Popen([sys.executable, "-m", "calib", *args], cwd=cwd, start_new_session=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        kids = {k for k in _children(process.pid) if b"resource_tracker" not in _cmdline(k)}
        if len(kids) >= workers:
            time.sleep(1.0)  # the workers are at their first task
            return process, kids
        if process.poll() is not None:
            pytest.fail(f"the run ended before its workers started: {process.communicate()}")
        time.sleep(0.05)
    process.kill()
    pytest.fail("the workers did not start within 120 s")


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _interrupt(process: subprocess.Popen, workers: set[int], group: bool) -> float:
    """Send SIGINT (to the parent, or to its process group); the seconds until it and its workers are gone."""
    start = time.monotonic()
    if group:
        os.killpg(process.pid, signal.SIGINT)
    else:
        process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        for pid in workers:
            os.kill(pid, signal.SIGKILL) if _alive(pid) else None
        pytest.fail("the run did not stop within 30 s of SIGINT")
    while any(_alive(pid) for pid in workers) and time.monotonic() - start < 30:
        time.sleep(0.01)
    return time.monotonic() - start


@pytest.mark.parametrize("group", [False, True], ids=["parent", "process-group"])
def test_ctrl_c_stops_a_parallel_study(tmp_path: Path, group: bool):
    """SIGINT to `calib run --trials 30 --jobs 2` stops the parent and both workers within 2 s, exit 130,
    nothing written."""
    process, workers = _start(["run", "--trials", "30", "--jobs", "2", "--poses", "150", "--out", "out"],
                              tmp_path, 2)
    took = _interrupt(process, workers, group)
    print(f"SIGINT to the {'group' if group else 'parent'}: stopped in {took:.2f} s, exit {process.returncode}")
    _, err = process.communicate()
    assert process.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err, err
    assert not [pid for pid in workers if _alive(pid)], "orphaned workers"
    assert took < STOP_WITHIN, f"stopped after {took:.2f} s"
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no output folder, no temporary file


@pytest.fixture(scope="module")
def many_images(tmp_path_factory) -> Path:
    """A folder of 400 images (8 rendered poses, each copied under 50 names) and its poses.csv."""
    root = tmp_path_factory.mktemp("images")
    done = subprocess.run([sys.executable, "-m", "calib", "simulate", "--setup", str(SMALL_SETUP), "--poses", "8",
                           "--seed", "5", "--out", "data.csv", "--images", "img"], cwd=root, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    header, *rows = [l for l in (root / "img" / "poses.csv").read_text().splitlines() if not l.startswith("#")]
    folder = root / "many"
    folder.mkdir()
    lines = [header]
    for copy in range(50):
        for row in rows:
            name, joints = row.split(",", 1)
            new = f"{copy:02d}_{name}"
            shutil.copy(root / "img" / name, folder / new)
            lines.append(f"{new},{joints}")
    (folder / "poses.csv").write_text("\n".join(lines) + "\n")
    return folder


@pytest.mark.parametrize("group", [False, True], ids=["parent", "process-group"])
def test_ctrl_c_stops_parallel_image_extraction(tmp_path: Path, many_images: Path, group: bool):
    """SIGINT to `calib spots --jobs 2` (400 images) stops it and both workers within 2 s, exit 130, nothing written."""
    process, workers = _start(["spots", "--setup", str(SMALL_SETUP), "--images", str(many_images), "--out", "s.csv",
                               "--report", "r.csv", "--jobs", "2"], tmp_path, 2)
    took = _interrupt(process, workers, group)
    _, err = process.communicate()
    print(f"images, SIGINT to the {'group' if group else 'parent'}: stopped in {took:.2f} s, exit {process.returncode}")
    assert process.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err, err
    assert not [pid for pid in workers if _alive(pid)], "orphaned workers"
    assert took < STOP_WITHIN, f"stopped after {took:.2f} s"
    assert sorted(p.name for p in tmp_path.iterdir()) == []
