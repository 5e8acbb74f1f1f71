"""What the repository tracks: no binary file outside the folders meant for them."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BINARY_FOLDERS = ("docs/img/", "tests/data/", "robots/")
"""Where binary files may be tracked: pictures of the docs, test data, robot meshes."""


def _tracked_eol() -> list[tuple[str, str]]:
    """(git's index attribute, path) of every tracked file; skips the test outside a git checkout."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    done = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z", "--eol"], capture_output=True)
    if done.returncode != 0:
        pytest.skip("not a git checkout")
    rows = []
    for entry in done.stdout.decode().split("\0"):
        if entry:
            info, path = entry.split("\t", 1)
            rows.append((info.split()[0], path))
    return rows


def test_no_binary_file_outside_docs_img_tests_data_and_robots():
    """git classes every tracked file as text or binary (i/-text); binaries live only in the folders meant for them."""
    rows = _tracked_eol()
    assert any(path == "README.md" for _, path in rows)
    binary = [path for info, path in rows if info == "i/-text"]
    assert any(path.startswith("docs/img/") for path in binary)  # the classification sees the pictures
    misplaced = [path for path in binary if not path.startswith(BINARY_FOLDERS)]
    assert not misplaced, f"binary files tracked outside {', '.join(BINARY_FOLDERS)}: {misplaced}"
