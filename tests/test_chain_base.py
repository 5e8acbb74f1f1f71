"""A chain from any link (``[chain] base``): TALOS from its left sole, six leg joints crossed child to parent.

On PAL Robotics' TALOS URDF as FIGAROH ships it (tests/data/figaroh_talos, licence header kept). The errors stay
on the URDF joint origins: a joint crossed child to parent contributes ``(A · X(q))⁻¹`` with ``A`` its origin
with errors, so the calibrated URDF keeps its structure.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from fd import assert_jacobian_matches_fd

from calib.errors import FrameNotFound
from calib.measurements.kinds import points
from calib.model.chain import actual_placement
from calib.model.rig import load_rig
from calib.model.setup_file import parse_setup_text
from calib.model.transforms import xyz_rpy_matrix

DATA = Path(__file__).parent / "data" / "figaroh_talos"
URDF = DATA / "talos_full_v2.urdf"
SETUP = """
[measurement]
kind = "points"
markers = { m = "gripper_left_base_link" }
[chain]
base = "left_sole_link"
[parameters]
error_model = "{model}"
"""


@pytest.fixture(scope="module", params=["euler", "local"])
def rig(request):
    logging.getLogger("calib").setLevel(logging.ERROR)  # the URDF's meshes are not shipped
    return load_rig(URDF, parse_setup_text(SETUP.replace("{model}", request.param)))


def _motion(joint, q: float) -> np.ndarray:
    M = np.eye(4)
    if joint.type == "revolute":
        M[:3, :3] = pin.exp3(joint.axis * q)
    else:
        M[:3, 3] = joint.axis * q
    return M


def _product(rig, q: np.ndarray, dk: np.ndarray) -> np.ndarray:
    """(4, 4) base_M_tool by plain products of the URDF origins with their errors, crossed as the path says."""
    offsets, M, column = rig.parameters.offsets(dk), np.eye(4), dict(zip(rig.joint_names, q))
    by_name = rig.robot.joints
    for origin, offset in zip(rig.origins, offsets):
        A = actual_placement(origin, offset, rig.parameters.error_model)
        X = _motion(by_name[origin.joint], column[origin.joint]) if origin.motion != "fixed" else np.eye(4)
        M = M @ (np.linalg.inv(A @ X) if origin.reversed else A @ X)
    return M


def test_path_crosses_the_leg_child_to_parent(rig):
    """The path: the sole's fixed joint and leg_left_6..1 reversed, then torso and left arm forward."""
    crossed = [(o.joint, o.reversed) for o in rig.origins if o.motion != "fixed"]
    assert crossed[:6] == [(f"leg_left_{k}_joint", True) for k in (6, 5, 4, 3, 2, 1)]
    assert all(not up for _, up in crossed[6:]) and len(crossed) == 15
    assert rig.base == "left_sole_link" and rig.origins[0].joint == "leg_left_sole_fix_joint"


def test_nominal_placements_match_pinocchio_on_the_urdf(rig):
    """With no errors, base_M_gripper equals Pinocchio's oMf(sole)⁻¹ · oMf(gripper) on the URDF, to 1e-14."""
    model = pin.buildModelFromUrdf(str(URDF))
    data = model.createData()
    q = np.random.default_rng(0).uniform(-0.6, 0.6, (4, len(rig.joints)))
    ours = rig.model.tool_placements(q, np.zeros(len(rig.parameters)))[:, 0]
    for i in range(len(q)):
        Q = pin.neutral(model)
        for name, value in zip(rig.joint_names, q[i]):
            Q[model.joints[model.getJointId(name)].idx_q] = value
        pin.framesForwardKinematics(model, data, Q)
        theirs = data.oMf[model.getFrameId("left_sole_link")].inverse() * data.oMf[model.getFrameId("gripper_left_base_link")]
        assert np.abs(ours[i] - theirs.homogeneous).max() < 1e-14


def test_errors_stay_on_the_urdf_origins(rig):
    """With errors of 1 cm, 1°, the placement equals the product of the URDF origins with those errors applied."""
    rng = np.random.default_rng(1)
    q = rng.uniform(-0.6, 0.6, (3, len(rig.joints)))
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(1))
    ours = rig.model.tool_placements(q, dk)[:, 0]
    for i in range(len(q)):
        assert np.abs(ours[i] - _product(rig, q[i], dk)).max() < 1e-13


def test_batched_jacobian_matches_the_per_pose_reference(rig):
    """The all-poses joint Jacobian equals one pin.computeJointJacobians per pose on the reversed chain."""
    rng = np.random.default_rng(2)
    q = rng.uniform(-0.6, 0.6, (5, len(rig.joints)))
    dk = rng.normal(0, 0.005, len(rig.parameters))
    M, J = rig.model.last_placements_and_joint_jacobian(q, dk)
    M_ref, J_ref = rig.model.reference_placements_and_joint_jacobian(q, dk)
    assert np.abs(M - M_ref).max() < 1e-13 and np.abs(J - J_ref).max() < 1e-12


def test_points_jacobian_matches_finite_differences(rig):
    """A marker's residual on the reversed chain: analytic J over [dk; tracker; offset] equals central differences."""
    rng = np.random.default_rng(3)
    q = rng.uniform(-0.6, 0.6, (8, len(rig.joints)))
    dk = rng.normal(0, 0.005, len(rig.parameters))
    data = points.simulate(rig, q, dk, xyz_rpy_matrix([1.0, 0.2, 0.5], [0.1, 0.2, 0.3]),
                           np.array([[0.0, 0.0, -0.12]]), rng)
    obs = points.observe(rig, data)
    x = np.concatenate([dk, obs.nuisance.initial + rng.normal(0, 1e-2, len(obs.nuisance))])
    assert_jacobian_matches_fd(obs, x, len(dk))


def test_unknown_base_names_the_key():
    """A base that is no link of the URDF is refused naming chain.base, with the nearest link suggested."""
    with pytest.raises(FrameNotFound, match="chain.base"):
        load_rig(URDF, parse_setup_text(SETUP.replace("{model}", "euler").replace("left_sole_link", "left_sole")))


def test_calibrated_urdf_reproduces_the_reversed_chain(rig, tmp_path):
    """The calibrated URDF (errors edited into the joint origins), loaded with the same base, gives the
    placements of the estimate to 1e-9 m."""
    from calib.model.urdf_writer import calibrated_urdf

    rng = np.random.default_rng(4)
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.005, np.deg2rad(0.5))
    text = calibrated_urdf(rig, dk)
    (tmp_path / "talos.urdf").write_text(text)
    again = load_rig(tmp_path / "talos.urdf", rig.setup)
    q = rng.uniform(-0.6, 0.6, (4, len(rig.joints)))
    expected = rig.model.tool_placements(q, dk)
    assert np.abs(again.model.tool_placements(q, np.zeros(len(again.parameters))) - expected).max() < 1e-9
