"""What `calib run` writes for an arm whose URDF origins have a nonzero rpy (UR10 of example-robot-data), and
what `calib show` rebuilds from it."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.measurements.dataset import read_measurements
from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig
from calib.viz.results import load_calibration

UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"


def invoke(*args):
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result


@pytest.fixture(scope="module")
def ur10_run(tmp_path_factory):
    """calib init, simulate (40 poses, the paper's errors) and run on a copy of the UR10 URDF."""
    folder = tmp_path_factory.mktemp("ur10")
    urdf = folder / "ur10_robot.urdf"
    shutil.copyfile(UR10, urdf)
    invoke("init", "--urdf", urdf, "--mount", "tool0", "--out", folder / "ur10_robot.toml")
    invoke("simulate", "--urdf", urdf, "--poses", 40, "--out", folder / "ur10.csv")
    invoke("run", "--urdf", urdf, "--measurements", folder / "ur10.csv", "--out", folder / "out")
    return folder


def test_the_ur10_has_origins_with_rpy(ur10_run):
    """The case is the one that matters: some chain origins are rotated, and the run estimates in "local"."""
    rig = load_rig(ur10_run / "ur10_robot.urdf")
    assert any(np.abs(j.origin[:3, :3] - np.eye(3)).max() > 0.1 for j in rig.chain)
    doc = json.loads((ur10_run / "out" / "results.json").read_text())
    assert doc["parameter_selection"]["error_model"] == "local"


def test_the_calibrated_urdf_is_the_input_with_new_origins(ur10_run):
    """The URDF `calib run` wrote differs from its input only in origin lines, and in their xyz/rpy values."""
    before = (ur10_run / "ur10_robot.urdf").read_text().splitlines()
    after = (ur10_run / "out" / "ur10_robot_calibrated.urdf").read_text().splitlines()
    assert len(before) == len(after)
    changed = [(a, b) for a, b in zip(before, after) if a != b]
    assert 3 <= len(changed) <= 7  # the chain's joints with a nonzero estimated error
    values = re.compile(r'((?:xyz|rpy)=)"[^"]*"')
    assert all("<origin" in a and values.sub(r"\1", a) == values.sub(r"\1", b) for a, b in changed)


def test_show_results_and_calibrated_urdf_give_one_model(ur10_run):
    """--results rebuilds the run's model (its error model and selection): its spots are those of the calibrated
    URDF to 1e-9 m at every measured pose."""
    rig = load_rig(ur10_run / "ur10_robot.urdf")
    data = read_measurements(ur10_run / "ur10.csv", rig)
    from_results, dk, _ = load_calibration(rig, results=ur10_run / "out" / "results.json")
    _, _, from_urdf = load_calibration(rig, calibrated_urdf=ur10_run / "out" / "ur10_robot_calibrated.urdf")
    assert from_results.parameters.error_model == "local"
    a = laser_screen(from_results).spots(data.q, dk, check=False)
    b = laser_screen(from_urdf).spots(data.q, check=False)
    assert np.abs(a - b).max() < 1e-9


def test_show_results_prints_the_runs_accuracy(ur10_run):
    """`calib show --results` and `--calibrated-urdf` print the same RMS spot error of the calibrated model."""
    common = ["show", "--urdf", ur10_run / "ur10_robot.urdf", "--measurements", ur10_run / "ur10.csv", "--force"]
    out = ur10_run / "out"
    lines = []
    for extra in (["--results", out / "results.json"], ["--calibrated-urdf", out / "ur10_robot_calibrated.urdf"]):
        text = invoke(*common, *extra, "--html", ur10_run / "shown.html").output
        lines.append(next(line for line in text.splitlines() if line.startswith("calibrated model: RMS")))
    assert lines[0].split(";")[0] == lines[1].split(";")[0]


def test_the_scene_file_is_small(ur10_run):
    """scene.html of the UR10 run is at most 5 MB: each mesh once, gzipped (every mesh as text made it 13 MB)."""
    assert (ur10_run / "out" / "scene.html").stat().st_size <= 5e6


@pytest.mark.browser
def test_the_scene_draws_the_robot_in_chromium(ur10_run):
    """The page, opened from disk in headless Chromium, inflates its meshes and draws the UR10's seven links."""
    from browser import Browser, find_chromium

    assert find_chromium() is not None  # conftest.py skips (or, with CALIB_REQUIRE_BROWSER=1, fails) without it
    robot_meshes = ("(() => { let n = 0; viewer.scene_tree.find(['meshcat', 'robot']).object.traverse(o => { "
                    "if (o.isMesh && o.geometry.attributes.position.count > 0) n++; }); return n; })()")
    with Browser(900, 600) as browser:
        browser.open((ur10_run / "out" / "scene.html").as_uri())
        assert browser.wait_for(f"typeof viewer !== 'undefined' && {robot_meshes} >= 7", timeout=120)
