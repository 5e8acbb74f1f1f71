"""A registration-only row whose nuisance fits its poses exactly is n/a, with its reason, not a residual of 0."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.model.bundled import example_robot_data_dir

PR2 = example_robot_data_dir() / "pr2_description/urdf/pr2.urdf"
SETUP = '''# PR2 left arm, one tracker marker on the gripper: the tracker's pose (6) and the marker's offset (3) unknown.
[measurement]
kind = "points"
markers = { m1 = "l_gripper_tool_frame" }
sigma = 0.0001

[chain]
base = "torso_lift_link"

[parameters]
preset = "full"
'''


def invoke(*args) -> str:
    result = CliRunner().invoke(app, [str(a) for a in args], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def pr2(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pr2")
    (folder / "pr2.toml").write_text(SETUP)
    invoke("simulate", "--urdf", PR2, "--setup", folder / "pr2.toml", "--poses", 40, "--out", folder / "data.csv")
    return folder


def _run(folder, fraction: float):
    out = folder / f"out{fraction}"
    text = invoke("run", "--urdf", PR2, "--setup", folder / "pr2.toml", "--measurements", folder / "data.csv",
                  "--test-fraction", fraction, "--out", out)
    figures = json.loads((out / "results.json").read_text())["sets"]["points"]["figures"]
    rows = {(f["set"], f["model"]): f for f in figures}
    return text, (out / "report.md").read_text(), rows


def test_two_held_out_poses_have_no_registration_only_figure(pr2):
    """2 held-out poses give 6 rows; the tracker's pose and the marker's offset (9 unknowns, rank 6 there) fit them
    exactly: the row is n/a with its reason in the report, the terminal and results.json (null + reason)."""
    text, report, rows = _run(pr2, 0.05)
    row = rows[("testing", "registration only")]
    assert row["poses"] == 2 and row["rms_mm"] is None and row["max_mm"] is None
    assert row["reason"].startswith("6 residual rows, and the 9 nuisance unknowns fitted to them (rank 6) fit them "
                                    "exactly whatever the robot")
    assert "| testing | registration only | 2 | n/a | n/a |" in report
    assert f"n/a (testing, registration only): {row['reason']}" in " ".join(report.split())
    assert "n/a" in text and "(testing, registration only)" in " ".join(text.split())
    calibrated = rows[("testing", "calibrated")]  # the calibrated row keeps the training nuisance: a real figure
    assert calibrated["rms_mm"] > 0 and "reason" not in calibrated
    assert rows[("calibration", "registration only")]["rms_mm"] > 1.0 and "reason" not in rows[
        ("calibration", "registration only")]


def test_enough_held_out_poses_keep_their_figure(pr2):
    """10 held-out poses (30 rows) leave 21 rows beyond the 9 unknowns: a number, no reason."""
    _, report, rows = _run(pr2, 0.25)
    row = rows[("testing", "registration only")]
    assert row["poses"] == 10 and row["rms_mm"] > 1.0 and "reason" not in row
    assert "n/a" not in report


def test_a_held_out_socket_with_one_pose_is_n_a_for_both_models():
    """One held-out pose in a socket of its own placement: 3 rows, and the socket's centre (3 unknowns), refitted
    for both the nominal and the calibrated robot, fits them exactly: both held-out rows are n/a, with no
    prediction; the calibration rows keep their figures."""
    import logging
    import sys
    from pathlib import Path

    import numpy as np

    sys.path.insert(0, str(Path(__file__).parent))
    from socket_helpers import simulated_sockets

    from calib.model.bundled import mukca_panda_dir
    from calib.model.rig import load_rig
    from calib.runs.kinds import figure_rows, fit

    logging.disable(logging.WARNING)  # the shipped URDF references meshes that are not shipped
    try:
        rig = load_rig(mukca_panda_dir() / "mukca_panda.urdf", mukca_panda_dir() / "mukca_panda.toml")
        _, _, data = simulated_sockets(rig, np.random.default_rng(0), poses_per_socket=6)
        train, test = data.of_placements(["p0", "p1"]), data.of_placements(["p2"]).subset(np.array([0]))
        cal = fit(rig, train)
        rows = {(r.set, r.model): r for r in figure_rows(cal.rig, train, cal.result, test)}
    finally:
        logging.disable(logging.NOTSET)
    for model in ("registration only", "calibrated"):
        row = rows[("testing", model)]
        assert row.poses == 1 and row.reason is not None and row.reason.startswith("3 residual rows, and the 3 ")
        assert all(v is None for v in row.figures.values()) and "rms_mm" in row.figures
    assert rows[("testing", "calibrated")].figures["predicted_rms_mm"] is None
    assert rows[("calibration", "registration only")].figures["rms_mm"] > 0.1
    assert rows[("calibration", "calibrated")].reason is None
