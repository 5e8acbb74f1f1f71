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
