"""``[parameters] keep_nominal``: candidates of a preset kept at the URDF's values."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.errors import SetupError
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig

UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
SETUP = '[measurement]\nkind = "points"\nmarkers = { m1 = "tool0" }\nsigma = 0.0001\n[parameters]\npreset = "full"\n'


def test_the_named_candidates_leave_the_selection(tmp_path):
    """``<joint>.xyz`` drops an origin's three translations and a name drops one; the rest keep their order."""
    full = tmp_path / "full.toml"
    full.write_text(SETUP)
    kept = tmp_path / "kept.toml"
    kept.write_text(SETUP + 'keep_nominal = ["world_joint.xyz", "shoulder_pan_joint.z"]\n')
    every = load_rig(UR10, full).parameters.names
    names = load_rig(UR10, kept).parameters.names
    gone = {"world_joint.x", "world_joint.y", "world_joint.z", "shoulder_pan_joint.z"}
    assert gone <= set(every) and names == tuple(n for n in every if n not in gone)
    assert load_rig(UR10, kept).parameter_set("full").names == names  # the preset's selection honours it too


def _refused(setup) -> tuple[SetupError, object]:
    """The error loading ``setup`` raises, and `calib analyze`'s result on it."""
    with pytest.raises(SetupError) as error:
        load_rig(UR10, setup)
    return error.value, CliRunner().invoke(app, ["analyze", "--urdf", str(UR10), "--setup", str(setup), "--poses", "20"])


def test_an_unknown_name_is_refused_with_the_closest(tmp_path):
    setup = tmp_path / "bad.toml"
    setup.write_text(SETUP + 'keep_nominal = ["wrld_joint.xyz"]\n')
    error, result = _refused(setup)
    assert error.key == "parameters.keep_nominal" and "world_joint.xyz" in str(error)
    assert result.exit_code == 2 and "Traceback" not in result.output and "parameters.keep_nominal" in result.output


def test_custom_selections_leave_names_out_instead(tmp_path):
    setup = tmp_path / "custom.toml"
    setup.write_text(SETUP.replace('preset = "full"', 'preset = "custom"\nestimate = ["elbow_joint.z"]')
                     + 'keep_nominal = ["world_joint.xyz"]\n')
    with pytest.raises(SetupError) as error:
        load_rig(UR10, setup)
    assert error.value.key == "parameters.keep_nominal" and "parameters.estimate" in str(error.value)


def test_a_prior_on_a_kept_candidate_is_refused(tmp_path):
    """``[prior.sigma]`` of a parameter that keep_nominal keeps contradicts it: exit 2 naming the override's key,
    while an override of an estimated parameter of the same setup stays valid."""
    kept = SETUP + 'keep_nominal = ["world_joint.xyz"]\n'
    setup = tmp_path / "both.toml"
    setup.write_text(kept + '[prior.sigma]\n"world_joint.y" = 0.001\n')
    error, result = _refused(setup)
    assert error.key == "prior.sigma.world_joint.y" and "keep_nominal" in str(error)
    assert result.exit_code == 2 and "Traceback" not in result.output and "prior.sigma.world_joint.y" in result.output
    fine = tmp_path / "fine.toml"
    fine.write_text(kept + '[prior.sigma]\n"elbow_joint.z" = 0.001\n')
    rig = load_rig(UR10, fine)
    assert "elbow_joint.z" in rig.parameters.names and "world_joint.y" not in rig.parameters.names
