"""The laser spots' instrument (calib.measurements.kinds.laser_screen) against the rig's plain kinematics, on a
screen that is not the root frame: the rig's model places the lasers in the root frame, the instrument in the
screen frame {0}, and every user of the beams (spots, Jacobian, the pose pool's margins) must be in the latter."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.measurements.kinds.spot_pool import _robustly_measurable
from calib.errors import SetupError
from calib.measurements.kinds.laser_screen import laser_screen
from calib.measurements.screen import intersect
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir
from calib.model.rig import load_rig
from calib.model.setup_file import load_setup
from calib.model.transforms import inverse, xyz_rpy_matrix


@pytest.fixture(scope="module")
def panda():
    """The Panda with its attached module, its screen turned by 0.3 rad about z and 0.2 rad about y."""
    setup = load_setup("robots/panda/panda.toml")
    screen = dataclasses.replace(setup.screen, rpy=np.array([0.0, 0.2, 0.3]))
    return load_rig(example_robot_data_dir() / "panda_description/urdf/panda.urdf",
                    dataclasses.replace(setup, screen=screen))


def test_spots_are_the_root_frame_lasers_seen_from_the_screen(panda):
    """Spots of the instrument = the rig's root-frame laser frames moved into the screen frame, then eq. (9)."""
    rng = np.random.default_rng(3)
    lo, hi = panda.sampling_ranges.T
    q = rng.uniform(lo, hi, (20, len(lo)))
    dk = rng.normal(0, 1, len(panda.parameters)) * panda.parameters.scale(0.005, np.deg2rad(0.5))
    instrument = laser_screen(panda)
    screen_M_root = inverse(xyz_rpy_matrix(panda.setup.screen.xyz, panda.setup.screen.rpy))
    M = screen_M_root @ panda.model.tool_placements(q, dk)  # (n, L, 4, 4)
    expected = intersect(M[..., :3, 3], M[..., :3, 2])[1]
    assert np.abs(screen_M_root - np.eye(4)).max() > 0.1  # a screen away from the root, turned
    np.testing.assert_allclose(instrument.spots(q, dk, check=False), expected, rtol=0, atol=1e-12)
    spots, J = instrument.spots_and_jacobian(q, dk)
    np.testing.assert_allclose(spots, expected, rtol=0, atol=1e-12)
    assert J.shape == (20, 2 * instrument.n_lasers, len(panda.parameters))


def test_pose_pool_margins_use_the_screen_frame(panda):
    """With no margin, the pose pool's measurability is the instrument's (the beams in the screen frame)."""
    rng = np.random.default_rng(4)
    lo, hi = panda.sampling_ranges.T
    q = rng.uniform(lo, hi, (400, len(lo)))
    instrument = laser_screen(panda)
    ok = instrument.measurable(q)
    assert 0 < ok.sum() < len(q)
    np.testing.assert_array_equal(_robustly_measurable(panda, q, instrument.screen, np.zeros(len(panda.parameters)),
                                                       0.0), ok)


def test_a_rig_without_a_screen_has_no_laser_screen():
    """The instrument belongs to the spots kind: a sockets rig has none, and says so with the key."""
    rig = load_rig(mukca_panda_dir() / "mukca_panda.urdf")
    with pytest.raises(SetupError) as e:
        laser_screen(rig)
    assert e.value.key == "screen" and "sockets" in str(e.value)
