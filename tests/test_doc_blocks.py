"""Every bash and python block of docs/ runs, page by page, in order, in a fresh folder, as a reader would run them.

The folder holds links to the repository's ``robots/``, ``scripts/`` and ``tests/`` (what a clone gives the
reader) and nothing else, so a block that needs a file an earlier block of its page did not make, or that
collides with an earlier block's output, fails. Each python block runs in a namespace of its own: it must
define what it uses. A block can be marked, on the line before its fence, with an HTML comment that the
rendered page hides:

* ``<!-- test_docs: skip: REASON -->``: not run (a live server, a browser, hardware);
* ``<!-- test_docs: slow: REASON -->``: run only with ``CALIB_DOCS_SLOW=1`` (minutes of work).

Blocks of other languages (toml, text, csv) are not code; a fence without a language is refused, so that every
block says what it is.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
LINKED = ("robots", "scripts", "tests")
"""Repository folders the fresh folder links to (inputs the docs name by relative path)."""
RUN = ("bash", "sh", "python")
FENCE = re.compile(r"(?:^<!-- test_docs: (skip|slow): ([^>]*?) -->\n)?^```([\w-]*)[^\n]*\n(.*?)^```", re.M | re.S)


@dataclass(frozen=True)
class Block:
    """One fenced block: its language, code, line in the page, and its mark (``skip``, ``slow`` or empty)."""

    lang: str
    code: str
    line: int
    mark: str = ""
    reason: str = ""


def blocks(text: str) -> list[Block]:
    """The fenced blocks of a Markdown page, in order."""
    return [Block(m.group(3), m.group(4), text.count("\n", 0, m.start(3)) + 1, m.group(1) or "", m.group(2) or "")
            for m in FENCE.finditer(text)]


def _fresh(folder: Path) -> Path:
    folder.mkdir()
    for name in LINKED:
        (folder / name).symlink_to(ROOT / name, target_is_directory=True)
    return folder


def _bash(block: Block, page: str, folder: Path) -> None:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "COLUMNS": "160"}
    done = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", block.code], cwd=folder, env=env,
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, (f"{page}:{block.line}: exit {done.returncode}\n{block.code}\n"
                                  f"--- stdout\n{done.stdout[-3000:]}\n--- stderr\n{done.stderr[-3000:]}")


def _python(block: Block, page: str, folder: Path, monkeypatch) -> None:
    monkeypatch.chdir(folder)
    path = list(sys.path)
    try:
        exec(compile(block.code, f"{page}:{block.line}", "exec"), {"__name__": "__doc_block__"})
    finally:
        sys.path[:] = path


def runnable(page: Path) -> list[Block]:
    """The blocks of ``page`` this test runs (not doctests: tests/test_docs.py runs those)."""
    slow = os.environ.get("CALIB_DOCS_SLOW") == "1"
    return [b for b in blocks(page.read_text(encoding="utf-8")) if b.lang in RUN and b.mark != "skip"
            and (b.mark != "slow" or slow) and not b.code.lstrip().startswith(">>>")]


def test_every_fence_names_its_language():
    """Every fenced block of docs/ says what it is (bash, python, toml, text ...), and every mark gives a reason."""
    for page in sorted(DOCS.glob("*.md")):
        for b in blocks(page.read_text(encoding="utf-8")):
            assert b.lang, f"{page.name}:{b.line}: a fence without a language"
            assert not b.mark or b.reason.strip(), f"{page.name}:{b.line}: a mark without a reason"
            if b.lang in RUN:  # examples write where the reader works, not in /tmp or beside the package
                assert "/tmp" not in b.code and "tempfile" not in b.code, f"{page.name}:{b.line} writes outside"


@pytest.mark.parametrize("page", sorted(p.name for p in DOCS.glob("*.md")))
def test_page_blocks_run_in_order(page, tmp_path, monkeypatch):
    """Every bash and python block of the page runs, in order, in one fresh folder; nothing is written outside it."""
    folder = _fresh(tmp_path / "reader")
    before = {p: p.stat().st_mtime_ns for p in DOCS.parent.rglob("*") if p.is_file() and ".venv" not in p.parts
              and ".git" not in p.parts and "__pycache__" not in p.parts}
    for block in runnable(DOCS / page):
        if block.lang == "python":
            _python(block, page, folder, monkeypatch)
        else:
            _bash(block, page, folder)
    after = {p: p.stat().st_mtime_ns for p in before if p.exists()}
    assert after == before, f"{page} changed files of the repository"
