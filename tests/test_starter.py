"""calib init (calib.measurements.starter) and the behaviours a new arm meets first: noise, meshes, columns, messages."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.errors import FrameNotFound
from calib.measurements.dataset import parse_measurements
from calib.measurements.kinds.laser_screen import laser_screen
from calib.measurements.simulation import sample_poses
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig
from calib.measurements.starter import StarterOptions, approach_axis, detect_axis, starter_setup
from calib.model.urdf import load_robot

ERD = example_robot_data_dir()
KINOVA = ERD / "kinova_description/robots/kinova.urdf"
PANDA = ERD / "panda_description/urdf/panda.urdf"
DATA = Path(__file__).resolve().parent / "data"


def invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


# ------------------------------------------------------------------ calib init
def test_approach_axis_is_detected():
    """The approach axis: the Panda flange's z; Kinova's end-effector frame turns it onto x (pitch 90 deg)."""
    assert approach_axis(load_robot(PANDA), "panda_link8") == "z"
    assert approach_axis(load_robot(KINOVA), "j2s6s200_end_effector") == "x"


TALOS_ARM = ERD / "talos_data/robots/talos_left_arm.urdf"
TIAGO = ERD / "tiago_description/robots/tiago.urdf"
ARMS_AXES = {  # URDF, mount: the approach axis (the arms of tests/test_any_arm.py and test_ur10_run.py keep theirs)
    (TALOS_ARM, "arm_left_7_link"): ("-z", "links beyond"),  # wrist ends in a pitch joint; the gripper hangs along -z
    (TIAGO, "arm_7_link"): ("z", "links beyond"),
    (PANDA, "panda_link8"): ("z", "links beyond"),
    (ERD / "z1_description/urdf/z1.urdf", "gripperStator"): ("x", "links beyond"),
    (KINOVA, "j2s6s200_end_effector"): ("x", "last joint"),
    (ERD / "ur_description/urdf/ur10_robot.urdf", "tool0"): ("z", "last joint"),
    (ERD / "xarm_description/urdf/xarm7.urdf", "link_eef"): ("z", "last joint"),
    (ERD / "so_arm_description/urdf/so101.urdf", "gripper_frame_link"): ("z", "last joint"),
}


@pytest.mark.parametrize("urdf, mount", list(ARMS_AXES))
def test_approach_axis_uses_the_links_beyond_the_mount(urdf, mount):
    """What the URDF says beyond the mount (tool frames, gripper links) gives the axis; the last joint's axis
    only when nothing hangs below the mount."""
    axis, rule = ARMS_AXES[urdf, mount]
    found, how = detect_axis(load_robot(urdf), mount)
    assert (found, rule in how) == (axis, True), how


def test_talos_arm_starter_measures_more_along_its_gripper(tmp_path):
    """On TALOS's left arm the detected axis (-z) is the given -z, and it measures more poses than the y axis the
    last joint's axis pointed to."""
    robot = load_robot(TALOS_ARM)
    detected = starter_setup(robot, "arm_left_7_link")
    assert detected.axis == "-z" and detected.axis_detected and "beyond the mount" in detected.axis_how
    along_y = starter_setup(robot, "arm_left_7_link", StarterOptions(axis="y"))
    assert detected.measurable_fraction > 1.5 * along_y.measurable_fraction
    r = invoke("init", "--urdf", TALOS_ARM, "--mount", "arm_left_7_link", "--out", tmp_path / "talos.toml")
    assert "beams along its -z axis (detected from the links beyond the mount)" in r.output


def test_starter_setup_is_measurable_and_exact():
    """The starter rig is measurable, its module rpy is an exact pi/2, and a given --axis wins."""
    starter = starter_setup(load_robot(KINOVA), "j2s6s200_end_effector")
    assert starter.axis == "x" and starter.setup.module.rpy[1] == np.pi / 2
    assert starter.measurable_fraction > 0.02 and starter.coverage > 0.5
    assert starter.setup.preset == "auto" and "# [m]" in starter.text
    given = starter_setup(load_robot(PANDA), "panda_link8", StarterOptions(axis="-z"))
    assert given.axis == "-z" and not given.axis_detected


def test_cli_init_reports_and_refuses_to_overwrite(tmp_path):
    """calib init writes the setup, reports the measurable fraction and identifiable count; again needs --force."""
    out = tmp_path / "kinova.toml"
    r = invoke("init", "--urdf", KINOVA, "--mount", "j2s6s200_end_effector", "--out", out)
    assert r.exit_code == 0, r.output
    assert "measurable:" in r.output and "identifiable: 30 of 54 parameters" in r.output
    assert load_rig(KINOVA, out).preset == "auto"
    assert invoke("init", "--urdf", KINOVA, "--mount", "j2s6s200_end_effector", "--out", out).exit_code == 2
    r = invoke("init", "--urdf", KINOVA, "--mount", "no_such_link", "--out", tmp_path / "x.toml")
    assert r.exit_code == 2 and "no_such_link" in r.output and not (tmp_path / "x.toml").exists()
    assert invoke("init", "--urdf", KINOVA, "--mount", "j2s6s200_end_effector", "--axis", "w",
                  "--out", tmp_path / "y.toml").exit_code == 2


# ------------------------------------------------------------------ simulate
@pytest.fixture(scope="module")
def gimbal_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("gimbal")
    for name in ("gimbal.urdf", "gimbal.toml"):
        shutil.copy(DATA / name, folder / name)
    return folder / "gimbal.urdf", folder / "gimbal.toml"


def test_simulate_uses_the_setup_noise_and_the_flag_overrides(gimbal_files, tmp_path):
    """simulate adds the setup's [noise] (uniform 2 mm); --noise 0 overrides it."""
    urdf, setup = gimbal_files
    text = setup.read_text() + '\n[noise]\nmodel = "gauss"\nsigma = 0.003\n'
    (tmp_path / "g.toml").write_text(text)
    from calib.analysis.auto_selection import load_calibration_rig

    rig, _ = load_calibration_rig(urdf, tmp_path / "g.toml")
    for noise, expected, sigma in ((None, "gauss:0.003", 0.003), ("0", "none", 0.0)):
        out = tmp_path / f"{expected.replace(':', '_')}.csv"
        args = ["simulate", "--urdf", urdf, "--setup", tmp_path / "g.toml", "--poses", 40, "--out", out]
        r = invoke(*args, *(["--noise", noise] if noise else []))
        assert r.exit_code == 0, r.output
        truth = json.loads(out.with_suffix(".truth.json").read_text())
        assert truth["noise"] == expected
        data = parse_measurements(out.read_text(), rig)
        dk = rig.parameters.vector({p["name"]: p["true"] for p in truth["parameters"]})
        residual = data.spots - laser_screen(rig).spots(data.q, dk)
        assert abs(residual.std() - sigma) < 0.2 * sigma + 1e-12, residual.std()


def test_simulate_exits_2_when_too_few_poses_are_measurable(gimbal_files, tmp_path):
    """A screen area the beams almost never hit: simulate exits 2 and writes nothing."""
    urdf, setup = gimbal_files
    text = setup.read_text().replace("size = [8.0, 8.0]", "size = [0.3, 0.3]")
    (tmp_path / "tiny.toml").write_text(text)
    r = invoke("simulate", "--urdf", urdf, "--setup", tmp_path / "tiny.toml", "--poses", 20, "--out",
               tmp_path / "m.csv")
    assert r.exit_code == 2 and "put every beam on the screen" in r.output, r.output
    assert not (tmp_path / "m.csv").exists()


# ------------------------------------------------------------------ run
def test_run_without_test_set_and_outputs_named_after_the_file(gimbal_files, tmp_path):
    """--test-fraction 0 prints no nan row; outputs are named after the URDF file's stem, not <robot name>."""
    urdf, setup = gimbal_files
    renamed = tmp_path / "my_arm.urdf"
    shutil.copy(urdf, renamed)
    csv = tmp_path / "m.csv"
    assert invoke("simulate", "--urdf", renamed, "--setup", setup, "--poses", 40, "--out", csv).exit_code == 0
    r = invoke("run", "--urdf", renamed, "--setup", setup, "--measurements", csv, "--test-fraction", 0,
               "--out", tmp_path / "out")
    assert r.exit_code == 0, r.output
    import re

    assert not re.search(r"\bnan\b", r.output) and not re.search(r"^\W*testing\b", r.output, flags=re.M)
    assert (tmp_path / "out" / "my_arm_calibrated.urdf").exists()
    assert (tmp_path / "out" / "my_arm_calibrated.toml").exists()


def test_unknown_key_message_names_the_section(gimbal_files, tmp_path):
    """The CLI message of an unknown key keeps the section name in brackets."""
    urdf, setup = gimbal_files
    (tmp_path / "bad.toml").write_text(setup.read_text().replace("[screen]", "[screen]\nsizes = [1.0, 1.0]"))
    r = invoke("simulate", "--urdf", urdf, "--setup", tmp_path / "bad.toml", "--poses", 5, "--out", tmp_path / "x.csv")
    assert r.exit_code == 2 and "Known keys in [screen]:" in " ".join(r.output.split())


# ------------------------------------------------------------------ files
def test_off_chain_joint_columns_are_ignored_with_a_note(mybot, caplog, tmp_path):
    """A column for a URDF joint off the chain is read and ignored, with one logged note."""
    urdf = ERD / "z1_description/urdf/z1.urdf"
    starter = starter_setup(load_robot(urdf), "gripperStator", path=tmp_path / "z1.toml")
    rig = starter.rig
    q = sample_poses(rig, 2, np.random.default_rng(0))
    spots = laser_screen(rig).spots(q)
    header = ",".join(rig.joint_names) + ",jointGripper," + ",".join(f"{l}_{a}" for l in rig.frame_names for a in "yz")
    rows = [",".join(str(float(v)) for v in [*qi, -0.5, *si.ravel()]) for qi, si in zip(q, spots)]
    with caplog.at_level(logging.WARNING, logger="calib"):
        data = parse_measurements("\n".join([header, *rows]), rig)
    np.testing.assert_allclose(data.q, q)
    notes = [r.getMessage() for r in caplog.records if "off the calibrated chain" in r.getMessage()]
    assert len(notes) == 1 and "jointGripper" in notes[0]


def test_meshes_resolve_against_example_robot_data(tmp_path, caplog):
    """package:// meshes of example-robot-data resolve from a copied URDF; a missing mesh gives one warning line."""
    shutil.copy(KINOVA, tmp_path / "kinova.urdf")
    with caplog.at_level(logging.WARNING):
        robot = load_robot(tmp_path / "kinova.urdf")
    assert robot.missing_meshes == () and not [r for r in caplog.records if "mesh" in r.getMessage()]
    text = KINOVA.read_text().replace("meshes/base.dae", "meshes/no_such_mesh.dae")
    (tmp_path / "broken.urdf").write_text(text)
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        robot = load_robot(tmp_path / "broken.urdf")
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "no_such_mesh.dae" in lines[0] and "\n" not in lines[0]


def test_wrong_mount_suggests_five_links(tmp_path):
    """A misspelt --mount on TIAGo (78 links, 70 joints) suggests at most 5 links, the right one first, no joint,
    and says how to list every link; the command it gives lists them."""
    import re
    import subprocess

    urdf = example_robot_data_dir() / "tiago_description/robots/tiago.urdf"
    r = CliRunner().invoke(app, ["init", "--urdf", str(urdf), "--mount", "Arm_7_lnk", "--out", str(tmp_path / "t.toml")])
    assert r.exit_code == 2 and not (tmp_path / "t.toml").exists()
    text = " ".join(r.output.split())
    assert "Did you mean 'arm_7_link'?" in text, text
    close = re.search(r"Close links: (.*?)\. ", text).group(1).split(", ")
    assert 1 <= len(close) <= 5 and close[0] == "arm_7_link" and not any(n.endswith("_joint") for n in close)
    with pytest.raises(FrameNotFound) as e:
        starter_setup(load_robot(urdf), "Arm_7_lnk", StarterOptions())
    command = re.search(r"list them with: (grep .*)$", e.value.format()).group(1)
    listed = subprocess.run(command, shell=True, capture_output=True, text=True).stdout.splitlines()
    assert len(listed) == len(load_robot(urdf).links) == int(re.search(r"has (\d+) links", text).group(1))
    assert len(r.output) < 600
