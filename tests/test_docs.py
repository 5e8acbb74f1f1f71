"""The documentation's examples run."""

from __future__ import annotations

import doctest
import re
from pathlib import Path


DOCS = Path(__file__).resolve().parent.parent / "docs"


def test_api_page_doctest():
    """docs/api.md's example runs and prints what it says."""
    failures, tried = doctest.testfile(str(DOCS / "api.md"), module_relative=False, optionflags=doctest.ELLIPSIS)
    assert tried > 5 and failures == 0


def test_setup_page_starts_with_calib_init():
    """docs/setup.md opens with calib init, and its first bash block is init, simulate, run (the block itself runs
    in tests/test_doc_blocks.py)."""
    text = (DOCS / "setup.md").read_text()
    first = re.search(r"^## (.*)$", text, flags=re.M).group(1)
    assert "calib init" in first
    block = re.findall(r"```bash\n(.*?)```", text, flags=re.S)[0]
    commands = [line for line in block.splitlines() if line.startswith("calib ")]
    assert [c.split()[1] for c in commands] == ["init", "simulate", "run"]


def test_setup_page_states_the_panda_condition_number(tmp_path, monkeypatch):
    """The Panda's condition number in docs/setup.md is what `calib analyze` prints for the page's 100 poses."""
    from typer.testing import CliRunner

    from calib.cli import app
    from calib.model.bundled import example_robot_data_dir

    monkeypatch.chdir(tmp_path)
    rig = ["--urdf", str(example_robot_data_dir() / "panda_description/urdf/panda.urdf"),
           "--setup", str(DOCS.parent / "robots/panda/panda.toml")]
    assert CliRunner().invoke(app, ["simulate", *rig, "--poses", "100", "--out", "panda.csv"]).exit_code == 0
    out = CliRunner().invoke(app, ["analyze", *rig, "--measurements", "panda.csv"]).output
    printed = re.search(r"condition number ([\d.]+)", out).group(1)
    stated = re.findall(r"condition number ([\d.]+)", " ".join((DOCS / "setup.md").read_text().split()))
    assert stated == [printed], (stated, printed)


def test_robustness_table_is_what_the_script_prints():
    """docs/robustness.md's table of bad inputs is exactly what scripts/bad_input_table.py prints now (its one
    source); regenerate it with `PYTHONPATH=. python scripts/bad_input_table.py --write`."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bad_input_table", DOCS.parent / "scripts" / "bad_input_table.py")
    bad_input_table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bad_input_table)
    page = bad_input_table.page_table((DOCS / "robustness.md").read_text(encoding="utf-8"))
    assert page == bad_input_table.table(), "run: PYTHONPATH=. python scripts/bad_input_table.py --write"


def test_one_rank_rule_in_the_docs():
    """The pages that state the rank rule state the code's one rule (10 prior scales), and none states another
    (a rank tolerance on unit-norm columns)."""
    from calib.analysis.identifiability import STD_MULTIPLE

    rule = f"exceeds {STD_MULTIPLE:g} prior scales"
    for page in ("identifiability.md", "robustness.md"):
        assert rule in " ".join((DOCS / page).read_text().split()), page
        text = " ".join((DOCS / page).read_text().split())
        assert "rank tolerance" not in text and "unit-norm columns" not in text, page


def test_every_kind_setup_key_is_documented():
    """docs/real-data.md's table of setup keys lists every [measurement] key each kind reads (its _KEYS), with a
    default, and the page states the direction of the tracker, base-side and tool-side transforms."""
    from calib.measurements.kinds import plane, points, poses, sockets

    text = (DOCS / "real-data.md").read_text()
    rows = re.findall(r"^\| `(\w+)` \| `(\w+)` \| [^|]+ \| ([^|]+) \|", text, flags=re.M)
    table = {(kind, key): default.strip() for kind, key, default in rows}
    for module in (sockets, points, poses, plane):
        for key in module._KEYS:
            assert table.get((module.NAME, key)), (module.NAME, key)
    for direction in ("root_M_tracker", "root_M_base", "link_M_tool"):
        assert direction in text
    assert "only up to that rigid motion" in " ".join(text.split())
