"""The calibrated robot written back as URDF loads to the same spots."""

from __future__ import annotations

import shutil

import numpy as np
from lxml import etree
import pinocchio as pin
import pytest

from calib.model.bundled import example_robot_data_dir
from calib.files import OutputExists
from calib.model.rig import load_rig
from calib.measurements.simulation import sample_poses
from calib.model.urdf_writer import calibrated_setup, calibrated_urdf, module_is_in_setup, write_calibrated_urdf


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
    expected = mybot.spots(q, dk)
    np.testing.assert_allclose(load_rig(path).spots(q), expected, atol=1e-12, rtol=0)
    np.testing.assert_allclose(_pin_spots(path, q, mybot.laser_names), expected, atol=1e-12, rtol=0)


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
    np.testing.assert_allclose(load_rig(tmp_path / "panda.urdf").spots(q), rig.spots(q, dk), atol=1e-12, rtol=0)


def test_write_refuses_existing_and_inputs(mybot, tmp_path):
    """The writer never overwrites an input, and an existing output only with force."""
    dk = np.zeros(34)
    with pytest.raises(Exception, match="input"):
        write_calibrated_urdf(mybot.robot.path, mybot, dk, inputs=[mybot.robot.path])
    path = write_calibrated_urdf(tmp_path / "out.urdf", mybot, dk)
    with pytest.raises(OutputExists):
        write_calibrated_urdf(path, mybot, dk)
    write_calibrated_urdf(path, mybot, dk, force=True)
