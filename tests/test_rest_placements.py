"""The chain's rest placements equal ``pin.forwardKinematics``'s ``data.oMi`` bit for bit (the paper's study
depends on it: its EKF's stopping rule amplifies any rounding difference)."""

import logging

import numpy as np
import pinocchio as pin
import pytest

from calib.model.bundled import example_robot_data_dir, mukca_panda_dir, mybot_urdf, robots_dir
from calib.model.rest_placements import RestPlacements
from calib.model.rig import load_rig

DATA = __import__("pathlib").Path(__file__).parent / "data"

ROBOTS = {
    "mybot": lambda: load_rig(mybot_urdf()),
    "panda": lambda: load_rig(mukca_panda_dir() / "mukca_panda.urdf", mukca_panda_dir() / "mukca_panda.toml"),
    "ur10": lambda: load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                             robots_dir() / "ur10_points" / "ur10_points.toml"),
    "talos": lambda: load_rig(DATA / "figaroh_talos/talos_full_v2.urdf", DATA / "figaroh_talos/talos_left.toml"),
}


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_rest_placements_are_pinocchio_forward_kinematics_bit_for_bit(name):
    logging.disable(logging.WARNING)  # the URDFs reference meshes that are not shipped
    try:
        rig = ROBOTS[name]()
    finally:
        logging.disable(logging.NOTSET)
    rig = rig.with_parameters(rig.parameter_set("full"))
    chain = rig.model
    batch = chain._batch
    kinds = {chain.model.joints[j].shortname() for j in range(1, batch.parent + 1)}
    if name == "talos":  # a chain from the sole: origins crossed child to parent (unaligned virtual joints)
        assert {"JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"} <= kinds
    rest = RestPlacements(chain.model, batch.parent, batch.virtual_joint)
    data = chain.model.createData()
    rng = np.random.default_rng(3)
    for scale in (0.0, 1e-3, 0.1, 1.0):
        dk = rng.normal(0.0, scale, len(rig.parameters)) * (rng.random(len(rig.parameters)) < 0.7)
        pin.forwardKinematics(chain.model, data, chain.configurations(np.zeros(len(chain.actuated)), dk)[0])
        reference = np.array([data.oMi[j].homogeneous for j in range(batch.parent + 1)])
        got = rest(dk)
        assert got.shape == reference.shape
        assert np.array_equal(got, reference), f"{name} at scale {scale}: max |diff| {np.abs(got - reference).max()}"


def test_rest_placements_refuse_a_joint_they_do_not_know():
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(ValueError, match="not a 1-DOF joint"):
        RestPlacements(model, 1, np.array([], dtype=int))
