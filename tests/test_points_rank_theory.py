"""The rank of a tracked point against the theory: Everett, Driels and Mooring (1987) count 4R + 2P + 3 independent
kinematic parameters of a serial chain measured by the position of one point (base and point included), 27 for
the UR10's six revolute joints. Pinocchio's Jacobian of the point over every joint origin's six errors and the
point's offset has that rank at a generic geometry; the nominal UR10 loses one to its three parallel axes, and two
more when the point sits on the last joint's axis (``robots/ur10_points``: the marker at ``tool0``'s origin). With
the tracker's pose and the marker's offset fitted (9 nuisance parameters) that leaves the 15 directions that
``select_base`` reports for ``robots/ur10_points``."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from calib.analysis.gauge import select_base
from calib.measurements.simulated import simulate_data
from calib.model.bundled import example_robot_data_dir, robots_dir
from calib.model.chain import point_velocities
from calib.model.rig import load_rig

EVERETT_POINT = 4 * 6 + 2 * 0 + 3
"""4R + 2P + 3 for the UR10 (R = 6 revolute joints, P = 0 prismatic)."""


@pytest.fixture(scope="module")
def ur10():
    return load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                    robots_dir() / "ur10_points" / "ur10_points.toml")


def _rank(rig, dk: np.ndarray, offset: np.ndarray) -> int:
    """Rank of d(point)/d[dk; offset] over 200 random poses (columns scaled by 10 mm / 1 deg)."""
    lo, hi = rig.sampling_ranges.T
    q = np.random.default_rng(2).uniform(lo, hi, (200, len(lo)))
    oMl, J = rig.model.tool_placements_and_joint_jacobian(q, dk)
    point = oMl[:, 0, :3, :3] @ offset + oMl[:, 0, :3, 3]
    G = point_velocities(point[:, None], J)[:, 0] * rig.parameters.scale(0.01, np.deg2rad(1.0))  # (n, 3, p)
    A = np.concatenate([G, 0.01 * oMl[:, 0, :3, :3]], axis=2).reshape(-1, G.shape[2] + 3)
    s = np.linalg.svd(A, compute_uv=False)
    return int(np.sum(s > 1e-9 * s[0]))


def test_point_rank_is_everetts_count_at_a_generic_geometry(ur10):
    dk = np.random.default_rng(1).normal(size=len(ur10.parameters)) * ur10.parameters.scale(0.02, np.deg2rad(2.0))
    assert _rank(ur10, dk, np.array([0.03, -0.02, 0.08])) == EVERETT_POINT


def test_nominal_ur10_loses_one_to_its_parallel_axes_and_two_to_a_point_on_its_last_axis(ur10):
    zero = np.zeros(len(ur10.parameters))
    off_axis = np.array([0.03, -0.02, 0.08])
    assert _rank(ur10, zero, off_axis) == EVERETT_POINT - 1
    assert _rank(ur10, zero, np.zeros(3)) == EVERETT_POINT - 3
    tilted = zero.copy()  # wrist_1's axis 1 deg out of parallel with the elbow's and the shoulder lift's
    tilted[ur10.parameters.names.index("wrist_1_joint.alpha")] = np.deg2rad(1.0)
    assert _rank(ur10, tilted, off_axis) == EVERETT_POINT


def test_select_base_counts_the_rest_after_the_nuisance(ur10):
    logging.disable(logging.WARNING)
    try:
        data = simulate_data(ur10, 100, np.random.default_rng(0), errors="none", noise=False).one.data
    finally:
        logging.disable(logging.NOTSET)
    selection = select_base(ur10, data)
    assert selection.rank == EVERETT_POINT - 3 - 9  # tracker pose (6) and marker offset (3)
