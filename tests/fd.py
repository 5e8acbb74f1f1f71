"""Central finite differences of an observation's residual, for the Jacobian tests of the measurement kinds."""

from __future__ import annotations

import numpy as np


def assert_jacobian_matches_fd(observation, x: np.ndarray, p: int, step: float = 1e-6, rtol: float = 1e-6) -> None:
    """``observation.evaluate(dk, nu)``'s J equals ``-d e / d x`` by central differences at ``x = [dk; nu]``.

    Args:
        observation: Anything with ``evaluate(dk, nu) -> (e, J)``, ``e = measured - predicted``.
        x: (p + k,) the point [m, rad].
        p: Number of robot parameters (the first ``p`` entries of ``x``).
    """
    _, J = observation.evaluate(x[:p], x[p:])
    J_fd = np.empty_like(J)
    for k in range(len(x)):
        h = np.zeros(len(x))
        h[k] = step
        J_fd[:, k] = -(observation.evaluate(*np.split(x + h, [p]))[0]
                       - observation.evaluate(*np.split(x - h, [p]))[0]) / (2 * step)
    assert np.abs(J - J_fd).max() < rtol * np.abs(J_fd).max()
