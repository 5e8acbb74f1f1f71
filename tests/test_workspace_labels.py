"""The away-from-data check says where its distances are measured: the lasers' origins, or the measured link's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from calib.analysis.workspace_check import workspace_check
from calib.cli import app
from calib.model.bundled import example_robot_data_dir, mybot_urdf
from calib.model.rig import load_rig

UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
ROBOTS = Path(__file__).parent.parent / "robots"


def _check(rig):
    dk = rig.parameters.paper_errors() if rig.preset == "paper" else np.full(len(rig.parameters), 1e-3)
    return workspace_check(rig, dk, 1e-8 * np.eye(len(dk)), poses=20)


def test_laser_spots_are_checked_at_the_lasers():
    check = _check(load_rig(mybot_urdf()))
    assert check.frames == "the lasers' origins (l1, l2, l3)"
    assert "moves the lasers' origins (l1, l2, l3) by" in check.sentence()
    assert check.as_dict()["measured_at"] == check.frames and "tool frames" not in check.sentence()


def test_a_marker_is_checked_at_its_link_origin_not_at_the_marker(tmp_path):
    """A marker 10 cm off tool0: the check is at tool0's origin, and says so (report.md, results.json)."""
    setup = tmp_path / "ur10.toml"
    setup.write_text((ROBOTS / "ur10_points/ur10_points.toml").read_text().replace(
        "offsets = { m1 = [0.0, 0.0, 0.0] }", "offsets = { m1 = [0.0, 0.0, 0.1] }"))
    check = _check(load_rig(UR10, setup))
    assert check.frames == "the origin of the measured link 'tool0'"
    assert "moves the origin of the measured link 'tool0' by" in check.sentence()
    runner = CliRunner()
    data, out = tmp_path / "data.csv", tmp_path / "out"
    for args in (["simulate", "--poses", "30", "--out", str(data)], ["run", "--measurements", str(data), "--out", str(out)]):
        result = runner.invoke(app, [*args, "--urdf", str(UR10), "--setup", str(setup)])
        assert result.exit_code == 0, result.output
    away = json.loads((out / "results.json").read_text())["sets"]["points"]["away_from_data"]
    assert away["measured_at"] == "the origin of the measured link 'tool0'"
    report = " ".join((out / "report.md").read_text().split())
    assert "moves the origin of the measured link 'tool0' by" in report and "moves the tool frames" not in report
