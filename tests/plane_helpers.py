"""The Z1 (example-robot-data) touching one table at z = 30 mm, or that table and a wall at x = 0.30 m: the simulated
touches several tests share."""

from __future__ import annotations

import numpy as np

from calib.measurements.kinds import plane

TABLE = {"table": (np.array([0.0, 0.0, 1.0]), 0.030)}
"""The true table: normal +z, 30 mm above the Z1's base [m]."""
TABLE_AND_WALL = {**TABLE, "wall": (np.array([1.0, 0.0, 0.0]), 0.30)}
"""The table and a wall 0.30 m in front of the Z1's base, normal +x [m]."""
KNOWN_TABLE_AND_WALL = 'planes = { table = { normal = [0, 0, 1], d = 0.030 }, wall = { normal = [1, 0, 0], d = 0.30 } }\n'
"""The ``[measurement]`` line that makes both known."""


def z1_table_touches(rig, n: int = 60, noise: float = 1e-4, seed: int = 0, planes: dict = TABLE):
    """``(dk, data)``: the rig's errors uniform in ±2 mm / ±0.2 deg, and ``n`` touches of ``planes`` (in turn)
    within the joint ranges, with the point 5 cm along the gripper and ``noise`` [m] (for :data:`TABLE`, the draws
    of scripts/z1_table_study.py for seed 0)."""
    rng = np.random.default_rng(seed)
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.002, np.deg2rad(0.2))
    lo, hi = rig.sampling_ranges.T
    labels = np.array(list(planes))[np.arange(300) % len(planes)]
    data = plane.simulate(rig, rng.uniform(lo, hi, (300, len(lo))), dk, np.array([0.05, 0.0, 0.0]), planes,
                          labels, rng, noise)
    inside = np.flatnonzero(np.all((data.q >= lo) & (data.q <= hi), axis=1))
    return dk, data.subset(inside[:n])
