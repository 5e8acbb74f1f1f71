"""The calibrated robot written back as URDF loads to the same spots."""

from __future__ import annotations

import difflib
import re
import shutil
import subprocess
import sys

import numpy as np
from lxml import etree
import pinocchio as pin
import pytest

from calib.model.bundled import example_robot_data_dir
from calib.files import OutputExists
from calib.model.rig import load_rig
from calib.measurements.simulation import sample_poses
from calib.measurements.starter import StarterOptions, starter_setup
from calib.model.urdf import load_robot
from calib.model.urdf_writer import (calibrated_setup, calibrated_urdf, module_is_in_setup, with_fixed_links,
                                     write_calibrated_urdf)
from calib.measurements.kinds.laser_screen import laser_screen


def _pin_spots(urdf_path, q, lasers, screen_M_root=np.eye(4)):
    """Spots from Pinocchio's own URDF parser, independent of calib's loader."""
    model = pin.buildModelFromUrdf(str(urdf_path))
    data = model.createData()
    out = np.zeros((len(q), len(lasers), 2))
    for i, qi in enumerate(q):
        pin.framesForwardKinematics(model, data, qi)
        for j, name in enumerate(lasers):
            M = screen_M_root @ data.oMf[model.getFrameId(name)].homogeneous
            p, z = M[:3, 3], M[:3, 2]
            out[i, j] = (p + (-p[0] / z[0]) * z)[1:]
    return out


def test_round_trip_mybot(mybot, tmp_path, rng):
    """Perturbed MyBot written as URDF: calib's loader and Pinocchio's parser both give the spots to 1e-12 m."""
    dk = mybot.parameters.paper_errors() + rng.normal(0, 0.002, 34)
    path = write_calibrated_urdf(tmp_path / "mybot.urdf", mybot, dk)
    shutil.copy(mybot.setup.path, tmp_path / "mybot.toml")
    q = sample_poses(mybot, 20, rng, dk_true=dk)
    expected = laser_screen(mybot).spots(q, dk)
    np.testing.assert_allclose(laser_screen(load_rig(path)).spots(q), expected, atol=1e-12, rtol=0)
    np.testing.assert_allclose(_pin_spots(path, q, mybot.frame_names), expected, atol=1e-12, rtol=0)


def test_round_trip_keeps_everything_else(mybot):
    """Joints off the calibration, visuals and limits survive; the nominal URDF object is not modified."""
    before = etree.tostring(mybot.robot.xml)
    origins = {name: j.origin.copy() for name, j in mybot.robot.joints.items()}
    text = calibrated_urdf(mybot, mybot.parameters.paper_errors())
    assert etree.tostring(mybot.robot.xml) == before
    assert all(np.array_equal(origins[name], j.origin) for name, j in mybot.robot.joints.items())
    assert text.count("<visual>") == before.decode().count("<visual>") > 0
    assert 'lower="-3.14159' in text and "l1_joint" in text


def test_round_trip_panda_module_in_setup(tmp_path, rng):
    """With a setup-attached module, the URDF gets the arm and the calibrated setup the module."""
    urdf = example_robot_data_dir() / "panda_description/urdf/panda.urdf"
    rig = load_rig(urdf, "robots/panda/panda.toml")
    assert module_is_in_setup(rig)
    dk = rig.parameters.paper_errors()
    (tmp_path / "panda.urdf").write_text(calibrated_urdf(rig, dk))
    (tmp_path / "panda.toml").write_text(calibrated_setup(rig, dk))
    q = sample_poses(rig, 10, rng, dk_true=dk)
    np.testing.assert_allclose(laser_screen(load_rig(tmp_path / "panda.urdf")).spots(q), laser_screen(rig).spots(q, dk), atol=1e-12, rtol=0)


def test_write_refuses_existing_and_inputs(mybot, tmp_path):
    """The writer never overwrites an input, and an existing output only with force."""
    dk = np.zeros(34)
    with pytest.raises(Exception, match="input"):
        write_calibrated_urdf(mybot.robot.path, mybot, dk, inputs=[mybot.robot.path])
    path = write_calibrated_urdf(tmp_path / "out.urdf", mybot, dk)
    with pytest.raises(OutputExists):
        write_calibrated_urdf(path, mybot, dk)
    write_calibrated_urdf(path, mybot, dk, force=True)


# ------------------------------------------------------------------ the user's file, byte for byte
TALOS = example_robot_data_dir() / "talos_data/robots/talos_full_v2.urdf"
TIAGO = example_robot_data_dir() / "tiago_description/robots/tiago.urdf"
ATTRIBUTE_VALUES = re.compile(r'(\b(?:xyz|rpy)=)"[^"]*"')


def _full_rig(urdf, mount, error_model):
    """A rig with every origin parameter of the chain to ``mount`` selected, in ``error_model``."""
    rig = starter_setup(load_robot(urdf), mount, StarterOptions(axis="-z")).rig
    return rig.with_parameters(rig.parameter_set("full", error_model=error_model))


def _changed_lines(before: str, after: str) -> tuple[list[str], list[str]]:
    """The removed and added lines of a line diff."""
    diff = list(difflib.unified_diff(before.splitlines(), after.splitlines(), lineterm="", n=0))
    removed = [line[1:] for line in diff if line.startswith("-") and not line.startswith("---")]
    added = [line[1:] for line in diff if line.startswith("+") and not line.startswith("+++")]
    return removed, added


def _pin_root_M(model, frame: str, rig, q_chain: np.ndarray) -> np.ndarray:
    """(4, 4) root_M_frame of Pinocchio's model of a URDF, at the chain's joint values (others at neutral)."""
    data = model.createData()
    q = pin.neutral(model)
    for name, value in zip(rig.joint_names, q_chain):
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 2:  # a continuous joint: (cos, sin)
            q[joint.idx_q: joint.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            q[joint.idx_q] = value
    pin.framesForwardKinematics(model, data, q)
    return data.oMf[model.getFrameId(frame)].homogeneous


@pytest.mark.parametrize("urdf, mount", [(TALOS, "arm_left_7_link"), (TIAGO, "arm_7_link")])
@pytest.mark.parametrize("error_model", ["euler", "local"])
def test_calibrated_urdf_is_the_users_file_with_new_origins(urdf, mount, error_model, rng):
    """On PAL's TALOS and TIAGo (licence header, comments, gazebo, transmissions, mimic, namespaces): the
    line diff holds only the changed origin lines of the chain, which differ in their xyz/rpy values alone;
    Pinocchio loads the result and its FK equals the rig's prediction to 1e-12 m."""
    rig = _full_rig(urdf, mount, error_model)
    source = rig.robot.source.decode("utf-8")
    dk = rng.uniform(-0.01, 0.01, len(rig.parameters))
    text = calibrated_urdf(rig, dk)
    removed, added = _changed_lines(source, text)
    in_urdf = [o.joint for o in rig.origins if o.joint in rig.robot.joints]
    assert len(removed) == len(added) == len(in_urdf) > 5
    for old, new in zip(removed, added):
        assert "<origin" in old and ATTRIBUTE_VALUES.sub(r"\1", old) == ATTRIBUTE_VALUES.sub(r"\1", new)
    assert text.startswith(source[:source.index("<robot")])  # declaration and licence header
    for tag in ("<gazebo", "<transmission", "<mimic", "<!--", "<safety_controller"):
        assert text.count(tag) == source.count(tag)
    model = pin.buildModelFromXML(text)
    q = sample_poses(rig, 5, rng, dk_true=dk)
    mount_M_laser = rig.actual_placements(dk)[-1] @ rig.tool_frames[0][1]  # the module, placed by the setup
    for qi in q:
        root_M_laser = rig.model.tool_placements(qi[None], dk)[0, 0]  # the rig's model is in the root frame
        np.testing.assert_allclose(_pin_root_M(model, mount, rig, qi), root_M_laser @ np.linalg.inv(mount_M_laser),
                                   atol=1e-12, rtol=0)


def test_calibrated_urdf_keeps_unchanged_attributes(rng):
    """Only nonzero errors are written: an origin with translation errors alone keeps its rpy text, and a zero
    dk gives the file back byte for byte."""
    rig = _full_rig(TALOS, "arm_left_7_link", "local")
    assert calibrated_urdf(rig, np.zeros(len(rig.parameters))) == rig.robot.source.decode("utf-8")
    dk = np.zeros(len(rig.parameters))
    dk[rig.parameters.names.index("arm_left_4_joint.x")] = 0.001
    removed, added = _changed_lines(rig.robot.source.decode("utf-8"), calibrated_urdf(rig, dk))
    assert len(removed) == len(added) == 1
    assert re.search(r'rpy="[^"]*"', removed[0]).group() == re.search(r'rpy="[^"]*"', added[0]).group()
    assert re.search(r'xyz="[^"]*"', removed[0]).group() != re.search(r'xyz="[^"]*"', added[0]).group()


def test_added_links_are_commented_and_load(tmp_path):
    """Fixed links a kind adds go before </robot>, after a comment naming calib, the date and the results file;
    nothing else changes; Pinocchio and yourdfpy load the file; an existing name is refused."""
    import yourdfpy  # the check that the written file loads in another reader

    source = TALOS.read_text(encoding="utf-8")
    M = np.eye(4)
    M[:3, 3] = [0.01, -0.02, 0.03]
    text = with_fixed_links(source, [("m1", "arm_left_7_link", M)], results="out/results.json")
    removed, added = _changed_lines(source, text)
    assert removed == []
    assert re.fullmatch(r"\s*<!-- Added by calib on \d{4}-\d\d-\d\d: .*out/results\.json.* -->", added[0])
    assert any('<link name="m1"/>' in line for line in added) and len(added) == 7
    model = pin.buildModelFromXML(text)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    parent_M = data.oMf[model.getFrameId("arm_left_7_link")].homogeneous
    np.testing.assert_allclose(np.linalg.inv(parent_M) @ data.oMf[model.getFrameId("m1")].homogeneous, M, atol=1e-15)
    (tmp_path / "t.urdf").write_text(text)
    assert "m1" in yourdfpy.URDF.load(str(tmp_path / "t.urdf"), load_meshes=False, build_scene_graph=False).link_map
    with pytest.raises(ValueError, match="m1"):
        with_fixed_links(text, [("m1", "arm_left_7_link", M)])


def test_calibrated_urdf_imports_no_yourdfpy():
    """Writing a calibrated URDF does not import yourdfpy (about 1 s): it is off the path of calib run."""
    code = ("import sys, numpy as np; from calib.model.bundled import mybot_urdf; from calib.model.rig import load_rig; "
            "from calib.model.urdf_writer import calibrated_urdf; rig = load_rig(mybot_urdf()); "
            "calibrated_urdf(rig, rig.parameters.paper_errors()); print('yourdfpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
