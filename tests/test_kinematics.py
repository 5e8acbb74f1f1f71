"""The Jacobian of eq. (13) against central finite differences, for MyBot and other chains."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir, mybot_urdf
from calib.model.chain import cross, skew
from calib.model.rig import load_rig
from calib.model.urdf import load_robot


def fd_jacobian(rig, q, dk, h=1e-6):
    """Central differences of the spots with respect to dk: (n, 2L, p)."""
    J = np.zeros((len(q), 2 * len(rig.frame_names), len(dk)))
    for k in range(len(dk)):
        e = np.zeros(len(dk))
        e[k] = h
        J[:, :, k] = ((laser_screen(rig).spots(q, dk + e, check=False) - laser_screen(rig).spots(q, dk - e, check=False)) / (2 * h)).reshape(len(q), -1)
    return J


def check_jacobian(rig, seed):
    rng = np.random.default_rng(seed)
    lo, hi = rig.sampling_ranges.T
    for _ in range(3):
        q = rng.uniform(lo, hi, (4, len(lo)))
        q = q[laser_screen(rig).measurable(q)][:2] if laser_screen(rig).measurable(q).any() else q[:2]
        dk = rng.normal(0, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(1))
        spots, J = laser_screen(rig).spots_and_jacobian(q, dk)
        np.testing.assert_allclose(spots, laser_screen(rig).spots(q, dk, check=False), atol=1e-15)
        J_fd = fd_jacobian(rig, q, dk)
        rel = np.abs(J - J_fd).max() / np.abs(J_fd).max()
        assert rel < 1e-6, rel


def test_jacobian_mybot_paper_model(mybot):
    """Jac2·Jac1 of the 34 paper parameters matches finite differences to 1e-6 (relative)."""
    check_jacobian(mybot, 1)


def test_jacobian_mybot_full_model(mybot):
    """The same code differentiates all six parameters of every origin (48 for MyBot)."""
    full = mybot.with_parameters(mybot.parameter_set("full"))
    assert len(full.parameters) == 48
    check_jacobian(full, 2)


def test_jacobian_panda_attached_module():
    """A Panda from example-robot-data with a setup-attached module: same accuracy."""
    urdf = example_robot_data_dir() / "panda_description/urdf/panda.urdf"
    rig = load_rig(urdf, "robots/panda/panda.toml")
    assert rig.joint_names[0] == "panda_joint1" and len(rig.parameters) == 32
    check_jacobian(rig, 3)
    check_jacobian(rig.with_parameters(rig.parameter_set("full")), 4)


@pytest.mark.parametrize("axis", ["0 0 1", "0 1 0", "0.6 0 -0.8"])
def test_jacobian_prismatic_and_continuous(tmp_path, axis):
    """Chains with continuous, prismatic and unaligned-axis joints are differentiated exactly too."""
    rig = arm_rig(tmp_path, axis)
    assert rig.joint_names == ("spin", "slide", "tilt")
    check_jacobian(rig, 5)


def arm_rig(tmp_path, axis):
    """A three-joint arm (continuous, prismatic along ``axis``, revolute) with a two-laser module."""
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(f"""<robot name="arm">
  <link name="base"/><link name="a"/><link name="b"/><link name="c"/><link name="tool"/>
  <joint name="spin" type="continuous"><parent link="base"/><child link="a"/>
    <origin xyz="-1 0 0" rpy="0 1.5707963 0"/><axis xyz="0 0 1"/></joint>
  <joint name="slide" type="prismatic"><parent link="a"/><child link="b"/>
    <origin xyz="0 0 0.1" rpy="0.2 0 0"/><axis xyz="{axis}"/><limit lower="-0.1" upper="0.2" effort="1" velocity="1"/></joint>
  <joint name="tilt" type="revolute"><parent link="b"/><child link="c"/>
    <origin xyz="0.05 0 0.2" rpy="0 0 0.3"/><axis xyz="0 1 0"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="flange" type="fixed"><parent link="c"/><child link="tool"/><origin xyz="0 0 0.1" rpy="0 0 0"/></joint>
</robot>""")
    setup = tmp_path / "arm.toml"
    setup.write_text("""[module]
mount = "tool"
lasers = ["l1", "l2"]
laser_rpy = [[-0.3, 0, 0], [0.3, 0, 0]]
[screen]
center = [0.0, 0.0]
size = [4.0, 4.0]
[parameters]
preset = "full"
""")
    robot = load_robot(urdf)
    assert robot.joints["spin"].continuous
    return load_rig(urdf, setup)


def batch_chains(tmp_path):
    """Rigs of every joint kind and both error models, each with its full parameter set too."""
    mybot = load_rig(mybot_urdf())
    logging.disable(logging.WARNING)  # the MUKCa URDF names meshes that are not shipped
    try:
        panda = load_rig(mukca_panda_dir() / "mukca_panda.urdf", mukca_panda_dir() / "mukca_panda.toml")
    finally:
        logging.disable(logging.NOTSET)
    ur10 = load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                    "robots/ur10_points/ur10_points.toml")  # a fixed world_joint before the first movable one
    rigs = [mybot, ur10, mybot.with_parameters(mybot.parameter_set("full")),
            mybot.with_parameters(mybot.parameter_set("full", error_model="local")), panda,
            panda.with_parameters(panda.parameter_set("full")), arm_rig(tmp_path, "0.6 0 -0.8"),
            mybot.with_parameters(mybot.parameter_set("custom", ()))]
    return rigs


def test_batch_chain_equals_pinocchio_per_pose(tmp_path):
    """The all-poses-at-once placements and joint Jacobian equal one pin.computeJointJacobians per pose."""
    rng = np.random.default_rng(7)
    for rig in batch_chains(tmp_path):
        lo, hi = rig.sampling_ranges.T
        q = rng.uniform(lo, hi, (25, len(lo)))
        dk = rng.normal(0, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(2))
        m = rig.model
        oMi_ref, J_ref = m.reference_placements_and_joint_jacobian(q, dk)
        oMi, J = m.last_placements_and_joint_jacobian(q, dk)
        assert J.shape == J_ref.shape == (25, 6, len(rig.parameters))
        np.testing.assert_allclose(oMi, oMi_ref, rtol=0, atol=1e-14)
        np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-14)
        np.testing.assert_allclose(m.last_placements(q, dk), oMi_ref, rtol=0, atol=1e-14)
        np.testing.assert_allclose(m.last_placements(q[3], dk), oMi_ref[3:4], rtol=0, atol=1e-14)


def test_jac1_is_pinocchio_frame_jacobian(mybot, rng):
    """Jac1 equals pin.getFrameJacobian(LOCAL_WORLD_ALIGNED) of each laser frame, and Jac2·Jac1 is J."""
    import pinocchio as pin

    from calib.measurements.screen import jac2

    q = rng.uniform(-0.5, 0.5, (3, 7))
    dk = rng.normal(0, 0.01, 34)
    m = laser_screen(mybot).model
    p, z, jac1 = laser_screen(mybot).beams_and_jac1(q, dk)
    for i, qa in enumerate(m.configurations(q, dk)):
        pin.computeJointJacobians(m.model, m.data, qa)
        pin.updateFramePlacements(m.model, m.data)
        for j, fid in enumerate(m.frame_ids):
            ref = pin.getFrameJacobian(m.model, m.data, fid, pin.LOCAL_WORLD_ALIGNED)[:, m._dk_cols]
            np.testing.assert_allclose(jac1[i, j], ref, atol=1e-14)
    _, J = laser_screen(mybot).spots_and_jacobian(q, dk)
    np.testing.assert_allclose(J, (jac2(p, z) @ jac1).reshape(3, 6, 34), atol=1e-13)


def test_point_and_frame_velocities_are_v_minus_cross_bit_for_bit(rng):
    """``point_velocities`` and ``frame_jacobians`` (written component by component, in place) are
    ``v - cross(p, w)`` to the last bit, signs of zeros included (the laser spots' arithmetic stays bit for bit)."""
    from calib.model.chain import frame_jacobians, point_velocities

    J = rng.normal(size=(7, 6, 5))
    J[:, 3:, 0] = 0.0  # a prismatic column: w = 0
    J[2, :, 1] = -0.0
    p = rng.normal(size=(7, 3, 3))
    p[1] = 0.0
    expected = J[:, None, :3] - cross(p[..., None], J[:, None, 3:])
    for got in (point_velocities(p, J), frame_jacobians(p, J)[:, :, :3]):
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(np.signbit(got), np.signbit(expected))
    np.testing.assert_array_equal(frame_jacobians(p, J)[:, :, 3:], np.broadcast_to(J[:, None, 3:], (7, 3, 3, 5)))


def test_cross_is_numpy_cross_along_the_vector_axis(rng):
    """``cross`` of (..., 3, k) stacks, broadcast, equals ``np.cross`` column by column."""
    a, b = rng.normal(size=(5, 2, 3, 1)), rng.normal(size=(5, 1, 3, 4))
    ref = np.cross(np.broadcast_to(a, (5, 2, 3, 4)), np.broadcast_to(b, (5, 2, 3, 4)), axis=-2)
    np.testing.assert_allclose(cross(a, b), ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(cross(a, b), skew(a[..., 0]) @ b, rtol=0, atol=1e-15)


def test_selected_model_equals_the_models_own():
    """A model made from a larger selection's parts (``selecting``: a base set's from its candidates') gives the
    placements and joint Jacobian of a model built for its selection, to 1e-12, at the nominal robot (taken from the
    larger model's kept pass, read-only) and elsewhere, with the larger model's Pinocchio model; its reference path
    (one ``pin.computeJointJacobians`` per pose, the errors left out at zero) agrees too."""
    from calib.model.bundled import robots_dir

    rig = load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                   robots_dir() / "ur10_points" / "ur10_points.toml")
    full = rig.with_parameters(rig.parameter_set("full"))
    last = {p.origin for p in full.parameters}
    keep = tuple(p.name for p in full.parameters if p.origin < max(last) - 1 and p.kind in ("x", "theta"))
    sub = full.parameter_set("custom", keep[::-1], error_model=full.parameters.error_model)  # not in chain order
    own = full.with_parameters(sub).model
    q = np.random.default_rng(0).uniform(*rig.sampling_ranges.T, (20, len(rig.joints)))
    full.model.last_placements_and_joint_jacobian(q, np.zeros(len(full.parameters)))  # kept by the larger model
    view = full.model.selecting(sub)
    assert view.model is full.model.model
    for dk in (np.zeros(len(keep)), np.random.default_rng(1).normal(0, 1e-2, len(keep))):
        mine, theirs = view.tool_placements_and_joint_jacobian(q, dk), own.tool_placements_and_joint_jacobian(q, dk)
        np.testing.assert_allclose(mine[0], theirs[0], rtol=0, atol=1e-12)  # the tools (the last joints may differ)
        np.testing.assert_allclose(mine[1], theirs[1], rtol=0, atol=1e-12)
        reference = view.reference_placements_and_joint_jacobian(q, dk)
        np.testing.assert_allclose(reference[0][:, None] @ view._jMf[None], theirs[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(reference[1], theirs[1], rtol=0, atol=1e-12)
    assert not view.last_placements_and_joint_jacobian(q, np.zeros(len(keep)))[1].flags.writeable  # kept, not copied
    with pytest.raises(ValueError):
        own.selecting(full.parameters)  # a model selects only among its own parameters
