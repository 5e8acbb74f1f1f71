"""The calibration model of MyBot: frames of eqs. (1)-(5), spots of eq. (9)."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import NotMeasurable
from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.bundled import mukca_panda_dir
from calib.model.rig import load_rig
from calib.model.transforms import origin_matrix, rot

DEG = np.pi / 180


def test_reproduces_shared_vectors(mybot, paper_vectors):
    """Spots match tests/data/mybot_vectors.csv (the paper's equations, computed independently) to 1e-12 m, nominal and with the paper's errors."""
    assert len(paper_vectors) >= 4
    for errors, q, expected in paper_vectors:
        dk = mybot.parameters.paper_errors() if errors == "paper" else None
        spots = laser_screen(mybot).spots(q[None], dk, check=False)[0]
        np.testing.assert_allclose(spots, expected, atol=1e-12, rtol=0)


def test_zero_pose_by_hand(mybot):
    """At q = 0 the arm hangs along -Z0 from its base at x = -1 and the beams fan out by tan(30 deg)."""
    # By hand: z1 = Rx(-90 deg) e_z = +Y0 carries d2 = 0.1; z3, z5 and x7 point along -Z0 and carry
    # d4 + d6 + a_LM = 0.45; the module's z axis is +X0, 1 m from the screen.
    p, z = laser_screen(mybot).beams(np.zeros((1, 7)))
    np.testing.assert_allclose(p[0], [[-1.0, 0.1, -0.45]] * 3, atol=1e-12)
    t = np.tan(30 * DEG)
    expected = [[0.1 - t, -0.45], [0.1, -0.45 - t], [0.1 + t, -0.45]]
    np.testing.assert_allclose(laser_screen(mybot).spots(np.zeros((1, 7)))[0], expected, atol=1e-12)


def test_fk_matches_literal_product(mybot, rng):
    """Laser frames equal the literal product of eqs. (1)-(5) with Table I, at random poses and errors."""
    table = [(-1, 0, -90, 0, -90), (0, .1, -90, 0, 90), (0, 0, -90, 0, -90), (0, .2, 90, 0, 0), (0, 0, -90, 0, 0),
             (0, .2, 90, 0, 90), (0, 0, 90, 0, 0)]
    dk = rng.normal(0, 0.01, 34)
    off = mybot.parameters.offsets(dk)
    q = rng.uniform(-1, 1, 7)
    T = np.eye(4)
    for i, (a, d, al, be, th) in enumerate(table):
        T = T @ origin_matrix(np.array([a, 0, d, al * DEG, be * DEG, th * DEG]) + off[i])
        R = np.eye(4)
        R[:3, :3] = rot("z", q[i])
        T = T @ R
    T = T @ origin_matrix(np.array([0.05, 0, 0, 0, 0, np.pi]) + off[7])
    L = np.eye(4)
    L[:3, :3] = rot("x", -30 * DEG)
    T = T @ L
    p, z = laser_screen(mybot).beams(q[None], dk)
    np.testing.assert_allclose(p[0, 0], T[:3, 3], atol=1e-13)
    np.testing.assert_allclose(z[0, 0], T[:3, 2], atol=1e-13)


def test_paper_parameter_order(mybot):
    """The 34 parameters follow the paper's dk1..dk34 order with readable names."""
    names = mybot.parameters.names
    assert len(names) == 34
    assert names[:5] == ("j1.x", "j1.z", "j1.alpha", "j1.beta", "j1.theta")
    assert names[5:9] == ("j2.x", "j2.z", "j2.alpha", "j2.theta")
    assert names[-5:] == ("lm.x", "lm.z", "lm.alpha", "lm.beta", "lm.theta")
    assert [p.paper_index for p in mybot.parameters] == list(range(1, 35))
    assert mybot.parameters[29].symbol == "δaLM"


def test_the_measured_links_origin_is_labelled_by_its_joint_not_as_the_laser_module():
    """'LM' labels the laser module alone: a sockets chain ends at the ball's own fixed joint, named as such."""
    folder = mukca_panda_dir()
    rig = load_rig(folder / "mukca_panda.urdf", folder / "mukca_panda.toml")
    assert [p.symbol for p in rig.parameters if p.name.startswith("ball_joint.")][-3:] == \
        ["δαball_joint", "δβball_joint", "δθball_joint"]
    assert not any(p.symbol.endswith("LM") for p in rig.parameters)


def test_nominal_model_not_mutated(mybot, rng):
    """Building perturbed models leaves the nominal spots unchanged."""
    q = rng.uniform(-0.3, 0.3, (4, 7))
    before = laser_screen(mybot).spots(q, check=False)
    mybot.perturbed_model(mybot.parameters.paper_errors())
    mybot.pinocchio_model(rng.normal(0, 0.01, 34))
    np.testing.assert_array_equal(laser_screen(mybot).spots(q, check=False), before)


def test_perturbed_model_matches_virtual_joints(mybot, rng):
    """The folded perturbed model and the virtual-joint model give the same spots."""
    q = rng.uniform(-0.3, 0.3, (5, 7))
    dk = rng.normal(0, 0.01, 34)
    M = mybot.perturbed_model(dk, laser_screen(mybot).screen_M_root).tool_placements(q, np.zeros(0))
    p, z = M[..., :3, 3], M[..., :3, 2]
    p2, z2 = laser_screen(mybot).beams(q, dk)
    np.testing.assert_allclose(p, p2, atol=1e-14)
    np.testing.assert_allclose(z, z2, atol=1e-14)


def test_unmeasurable_pose_named(mybot):
    """A pose whose beams miss the screen raises NotMeasurable naming the pose and beam."""
    q = np.zeros((2, 7))
    q[1, 0] = -np.pi  # j1 turned half way: the module faces away from the screen
    assert laser_screen(mybot).measurable(q).tolist() == [True, False]
    with pytest.raises(NotMeasurable) as e:
        laser_screen(mybot).spots(q)
    assert e.value.pose == 1 and e.value.beam in mybot.frame_names


def test_shape_errors(mybot):
    """Wrong shapes of q and dk are refused with their expected shape."""
    with pytest.raises(ValueError, match=r"\(n, 7\)"):
        laser_screen(mybot).spots(np.zeros((1, 6)))
    with pytest.raises(ValueError, match=r"\(34,\)"):
        laser_screen(mybot).spots(np.zeros((1, 7)), np.zeros(33))
