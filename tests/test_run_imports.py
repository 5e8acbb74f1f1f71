"""A `calib run` of a kind with nuisance parameters, outputs included, imports neither scipy, trimesh, matplotlib
nor IPython.

They were 0.2-0.3 s and 0.7-0.9 s of the 2.7 s that the TIAGo run took (docs/performance.md, "`calib run` on
FIGAROH's TIAGo and TALOS"): the kinds' path uses numpy's QR and Cholesky, and Pinocchio's optional Viser viewer,
which imports trimesh, is skipped; matplotlib draws only with ``--plots`` (about 1 s of import and drawing); meshcat
is imported without the IPython its notebook helpers import (about 0.3 s, :mod:`calib.viz.meshcat_package`). One
whole process on FIGAROH's TIAGo recording (37 postures), in a fresh interpreter.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

DATA = Path(__file__).parent / "data" / "figaroh_tiago"
PROGRAM = """
import json, sys
from typer.testing import CliRunner
from calib.cli import app
result = CliRunner().invoke(app, sys.argv[1:])
print(json.dumps({"exit_code": result.exit_code, "output": result.output,
                  "loaded": sorted(m for m in ("scipy", "trimesh", "matplotlib", "IPython") if m in sys.modules)}))
"""


def test_points_run_imports_no_scipy_trimesh_matplotlib_or_ipython(tmp_path):
    """The TIAGo points run, outputs included, loads none of the four."""
    out = tmp_path / "out"
    args = ["run", "--urdf", str(DATA / "tiago_48_schunk.urdf"), "--setup", str(DATA / "tiago.toml"),
            "--measurements", str(DATA / "tiago_train_bl.csv"), "--out", str(out)]
    proc = subprocess.run([sys.executable, "-c", PROGRAM, *args], capture_output=True, text=True, timeout=300)
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["exit_code"] == 0, report["output"]
    assert {p.name for p in out.iterdir()} >= {"scene.html", "report.md", "results.json"}
    assert report["loaded"] == [], report["loaded"]
