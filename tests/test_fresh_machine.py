"""A fresh machine: the README's Quick start and test command, .ci/run, and the tests marked ``browser`` without
Chromium (skipped with one line saying how to run them, failed when CALIB_REQUIRE_BROWSER=1, as .ci/run sets)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _quick_start() -> list[str]:
    """The bash commands of the README's Quick start section, in order."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return [block.strip() for block in re.findall(r"```bash\n(.*?)```", section, flags=re.S)]


def test_quick_start_commands_use_distinct_venvs():
    run, test = _quick_start()
    venvs = [re.match(r"python3 -m venv (\S+) && \. (\S+)/bin/activate", c).groups() for c in (run, test)]
    assert all(made == activated for made, activated in venvs), venvs
    assert venvs[0][0] != venvs[1][0], venvs
    assert run.endswith("calib run") and test.endswith("python -m pytest")


def test_ci_runs_exactly_the_readme_test_command_with_the_browser_required():
    lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    _, test = _quick_start()
    assert lines[-1] == test
    assert "export CALIB_REQUIRE_BROWSER=1" in lines
    assert any("apt-get install" in line and "chromium" in line for line in lines)

_TEST = '''
import pytest

import browser

browser.find_chromium = lambda: None  # this machine has no Chromium


@pytest.mark.browser
def test_needs_a_browser():
    raise AssertionError("ran without a browser")


def test_plain():
    pass
'''


def _run(tmp_path: Path, require: str | None) -> subprocess.CompletedProcess:
    for name in ("conftest.py", "browser.py"):
        shutil.copy(HERE / name, tmp_path / name)
    (tmp_path / "test_one.py").write_text(_TEST)
    env = {k: v for k, v in os.environ.items() if k != "CALIB_REQUIRE_BROWSER"}
    if require is not None:
        env["CALIB_REQUIRE_BROWSER"] = require
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(tmp_path)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)


def test_without_chromium_browser_tests_are_skipped_with_one_line_on_how_to_run_them(tmp_path):
    done = _run(tmp_path, None)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "1 passed, 1 skipped" in done.stdout
    hints = [line for line in done.stdout.splitlines() if "CALIB_REQUIRE_BROWSER=1" in line]
    assert len(hints) == 1 and "chromium" in hints[0], done.stdout


def test_without_chromium_browser_tests_fail_when_required(tmp_path):
    done = _run(tmp_path, "1")
    assert done.returncode == 1, done.stdout + done.stderr
    assert "1 passed, 1 error" in done.stdout  # the setup fails, the test body never runs
    assert "no chromium and CALIB_REQUIRE_BROWSER=1" in done.stdout
    assert "ran without a browser" not in done.stdout


def test_require_other_than_1_still_skips(tmp_path):
    done = _run(tmp_path, "0")
    assert done.returncode == 0 and "1 skipped" in done.stdout, done.stdout
