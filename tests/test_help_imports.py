"""`calib --help` imports neither numpy nor Pinocchio nor the measurement kinds: the command modules import what
they need when their command runs (docs/performance.md, "Start-up": `calib --help` at 0.4x `import pinocchio`);
`calib analyze` on laser spots imports no other kind, no 3-D view, no estimator and no rich."""

from __future__ import annotations

import json
import subprocess
import sys

PROGRAM = """
import json, sys
from typer.testing import CliRunner
from calib.cli import app
result = CliRunner().invoke(app, ["--help"])
print(json.dumps({"exit_code": result.exit_code,
                  "loaded": sorted(m for m in ("numpy", "pinocchio", "calib.measurements.kinds") if m in sys.modules)}))
"""


def test_help_imports_no_numpy_pinocchio_or_kinds():
    proc = subprocess.run([sys.executable, "-c", PROGRAM], capture_output=True, text=True, timeout=120)
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["exit_code"] == 0
    assert report["loaded"] == [], report["loaded"]


ANALYZE = """
import json, sys
from typer.testing import CliRunner
from calib.cli import app
result = CliRunner().invoke(app, ["analyze", "--poses", "20"])
print(json.dumps({"exit_code": result.exit_code, "output": result.output,
                  "loaded": sorted(m for m in ("scipy", "tomlkit", "matplotlib", "rich", "calib.measurements.kinds.marks",
                                               "calib.measurements.kinds.spot_view", "calib.measurements.kinds.spot_pool",
                                               "calib.measurements.kinds.sockets", "calib.measurements.kinds.points",
                                               "calib.measurements.kinds.poses", "calib.measurements.kinds.plane",
                                               "calib.measurements.kinds.flush", "calib.estimators.lm",
                                               "calib.estimators.lse", "calib.estimators.ekf", "calib.estimators.online",
                                               "calib.report")
                                  if m in sys.modules)}))
"""


def test_analyze_imports_no_scipy_tomlkit_matplotlib_rich_or_other_kinds():
    """`calib analyze` (MyBot's default setup) needs none of them: tomlkit only writes a setup (``--base-setup``,
    imported there), scipy no estimator of the command runs, rich no plain text (``calib.cli.common.say``); the
    kinds' registry imports laser spots alone, whose 3-D view and candidate pool are imported when drawn or drawn
    (docs/performance.md, "Start-up")."""
    proc = subprocess.run([sys.executable, "-c", ANALYZE], capture_output=True, text=True, timeout=300)
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["exit_code"] == 0, report["output"]
    assert report["loaded"] == [], report["loaded"]
