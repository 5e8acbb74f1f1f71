"""Simulated socket placements on MUKCa's Panda, for the socket tests."""

from __future__ import annotations

import numpy as np

from calib.measurements.kinds import sockets


def simulated_sockets(rig, rng: np.random.Generator, poses_per_socket: int = 12):
    """``(dk, centres, data)``: random errors 2 mm / 0.2 deg on every origin, three placements of two sockets
    5 cm apart (x) at [m] ``(0.45, -0.25 + 0.25 k, 0.05)``, noise-free."""
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.002, np.deg2rad(0.2))
    centres = {}
    for k in range(3):
        c = np.array([0.45, -0.25 + 0.25 * k, 0.05])
        centres[(f"p{k}", "0")], centres[(f"p{k}", "1")] = c, c + np.array([0.05, 0.0, 0.0])
    return dk, centres, sockets.simulate(rig, dk, centres, poses_per_socket, rng)
