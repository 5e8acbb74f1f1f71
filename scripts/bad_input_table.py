"""Print the table of bad inputs and the messages users see (docs/robustness.md).

Runs every case of ``tests/test_bad_input.py`` in a fresh temporary folder,
with relative file names, through the real loaders, and prints a Markdown
table: section, bad input, exit code of the CLI, and the message. URDF and
setup cases also go through ``calib simulate`` to check that the CLI prints
the same message with exit code 2.

Usage:
    PYTHONPATH=. python scripts/bad_input_table.py > /tmp/table.md
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from typer.testing import CliRunner  # noqa: E402

from calib.cli import app  # noqa: E402
from calib.errors import CalibError, InputError  # noqa: E402
from tests.test_bad_input import CASES, SETUP, URDF, run, urdf_edit  # noqa: E402


def message(case) -> tuple[str, str]:
    """(exit code, message) of one case, run in a fresh folder with relative paths."""
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        os.chdir(tmp)
        try:
            case.write(Path("."))
            try:
                run(case, Path("."))
            except InputError as e:
                text, code = e.format(), "2"
            except CalibError as e:  # pragma: no cover - would be a bug in the table
                text, code = str(e), "1"
            else:  # pragma: no cover
                text, code = "(no error)", "0"
            if case.load == "rig":
                result = CliRunner().invoke(app, ["simulate", "--urdf", URDF, "--setup", SETUP, "--poses", "5",
                                                  "--out", "out.csv"])
                cli = " ".join(result.output.split())
                if result.exit_code != 2 or cli != f"error: {' '.join(text.split())}":
                    raise SystemExit(f"CLI differs for {case.what!r}: exit {result.exit_code}, {cli!r}")
        finally:
            os.chdir(cwd)
    return code, text


def mesh_warning() -> str:
    """The warning for a missing mesh file (not an error: the robot loads)."""
    from calib.model.urdf import load_robot

    records: list[logging.LogRecord] = []
    handler = logging.Handler()
    handler.emit = records.append
    logging.getLogger("calib").addHandler(handler)
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        os.chdir(tmp)
        try:
            Path(URDF).write_text(urdf_edit('<cylinder radius="0.035" length="0.09"/>',
                                            '<mesh filename="package://mybot/meshes/j1.stl"/>'))
            load_robot(URDF)
        finally:
            os.chdir(cwd)
            logging.getLogger("calib").removeHandler(handler)
    return "warning: " + records[0].getMessage()


def cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def main() -> None:
    warning = mesh_warning()  # first: the CLI's logging.basicConfig binds a stream CliRunner closes
    print("| Section | Bad input | Exit | What the user sees (`error: ` + message) |")
    print("|---|---|---|---|")
    for case in CASES:
        code, text = message(case)
        print(f"| {case.section} | {cell(case.what)} | {code} | {cell(text)} |")
    print(f"| URDF | a mesh file that does not exist | 0 (loads) | {cell(warning)} |")


if __name__ == "__main__":
    main()
