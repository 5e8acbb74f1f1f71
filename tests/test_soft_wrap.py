"""On a narrow terminal, the CLI's errors and warnings fold their long lines but never break a file path.

Run as a real process with ``COLUMNS=40``: rich then wraps at 40 columns, and a message printed without soft wrap
would have a path longer than that broken across lines (rich folds a word wider than the terminal).
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig

PR2 = example_robot_data_dir() / "pr2_description/urdf/pr2.urdf"
SETUP = '''[measurement]
kind = "points"
markers = { m1 = "l_gripper_tool_frame" }
sigma = 0.0001

[chain]
base = "torso_lift_link"
'''


def calib(*args, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "40"}
    return subprocess.run([sys.executable, "-m", "calib", *map(str, args)], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=300)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A setup and a measurement file in a folder whose path is far wider than 40 columns."""
    folder = tmp_path_factory.mktemp("narrow") / "a_rather_long_folder_for_the_measurements_of_the_left_arm"
    folder.mkdir()
    (folder / "pr2_left_arm.toml").write_text(SETUP)
    data = folder / "pr2_left_arm_tracker_points.csv"
    result = calib("simulate", "--urdf", PR2, "--setup", folder / "pr2_left_arm.toml", "--poses", 30, "--out", data,
                   cwd=folder)
    assert result.returncode == 0, result.stderr
    assert len(str(data)) > 80
    return folder, data


def test_an_input_error_keeps_the_path_whole(files):
    folder, data = files
    bad = folder / "pr2_left_arm_with_a_misspelt_column.csv"
    bad.write_text(data.read_text().replace("m1_x", "m1_xx"))
    result = calib("run", "--urdf", PR2, "--setup", folder / "pr2_left_arm.toml", "--measurements", bad, "--out",
                   folder / "out", cwd=folder)
    assert result.returncode == 2, result.stderr
    assert f"error: {bad}:" in result.stderr, result.stderr  # the path on one line, unbroken
    assert "Traceback" not in result.stderr


def test_a_warning_keeps_the_path_whole(files):
    """A joint value 0.5 mrad past its URDF limit (within the 1 mrad tolerance) is kept with one warning naming the
    file: its path stays whole too."""
    folder, data = files
    rig = load_rig(PR2, folder / "pr2_left_arm.toml")
    lines = data.read_text().splitlines()
    header = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    cells = lines[header + 1].split(",")
    j = next(i for i, joint in enumerate(rig.joints) if not joint.continuous)
    cells[j] = repr(rig.joints[j].upper + 0.0005)
    lines[header + 1] = ",".join(cells)
    past = folder / "pr2_left_arm_one_joint_value_past_its_limit.csv"
    past.write_text("\n".join(lines) + "\n")
    result = calib("run", "--urdf", PR2, "--setup", folder / "pr2_left_arm.toml", "--measurements", past, "--out",
                   folder / "out_past", cwd=folder)
    assert result.returncode == 0, result.stderr
    assert f"warning: {past}: 1 joint value past the URDF limits" in result.stderr, result.stderr
