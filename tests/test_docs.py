"""The documentation's examples run."""

from __future__ import annotations

import doctest
import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"


def test_api_page_doctest():
    """docs/api.md's example runs and prints what it says."""
    failures, tried = doctest.testfile(str(DOCS / "api.md"), module_relative=False, optionflags=doctest.ELLIPSIS)
    assert tried > 5 and failures == 0


@pytest.mark.parametrize("page", ["model.md", "estimators.md", "measurements.md", "real-data.md"])
def test_python_blocks_run(page, tmp_path, monkeypatch):
    """Every ```python block of the page runs without error."""
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", (DOCS / page).read_text(), flags=re.S)
    assert blocks, page
    for code in blocks:
        exec(compile(code, f"{page}", "exec"), {})


def test_identifiability_page_runs(tmp_path, monkeypatch):
    """docs/identifiability.md's analysis and pose-selection blocks run in sequence (one namespace)."""
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```python\n(.*?)```", (DOCS / "identifiability.md").read_text(), flags=re.S)
    namespace: dict = {}
    for code in blocks[:2]:
        exec(compile(code, "identifiability.md", "exec"), namespace)
    assert (tmp_path / "base.toml").exists() and (tmp_path / "poses.csv").exists()


def test_setup_page_starts_with_calib_init(tmp_path, monkeypatch):
    """docs/setup.md opens with calib init; its first bash block (init, simulate, run) runs and exits 0."""
    import shlex

    from typer.testing import CliRunner

    from calib.cli import app
    from calib.model.bundled import example_robot_data_dir

    monkeypatch.chdir(tmp_path)
    text = (DOCS / "setup.md").read_text()
    first = re.search(r"^## (.*)$", text, flags=re.M).group(1)
    assert "calib init" in first
    block = re.findall(r"```bash\n(.*?)```", text, flags=re.S)[0]
    env = {"KINOVA": str(example_robot_data_dir() / "kinova_description/robots/kinova.urdf")}
    commands = [line for line in block.splitlines() if line.startswith("calib ")]
    assert [c.split()[1] for c in commands] == ["init", "simulate", "run"]
    for line in commands:
        args = [env.get(a.strip('"$'), a) if a.startswith('"$') else a for a in shlex.split(line, posix=False)]
        result = CliRunner().invoke(app, [a.strip('"') for a in args[1:]])
        assert result.exit_code == 0, (line, result.output)
    assert (tmp_path / "kinova_results" / "kinova_calibrated.urdf").exists()


def test_visualization_kinds_example_runs(tmp_path, monkeypatch):
    """docs/visualization.md's Python example for the measurement kinds runs and writes its page (the page's
    other example starts a live server, tested in tests/test_viz.py)."""
    monkeypatch.chdir(tmp_path)
    blocks = [b for b in re.findall(r"```python\n(.*?)```", (DOCS / "visualization.md").read_text(), flags=re.S)
              if "build_kind_scene" in b]
    assert len(blocks) == 1
    exec(compile(blocks[0], "visualization.md", "exec"), {})
    assert (tmp_path / "sockets.html").stat().st_size > 100_000
