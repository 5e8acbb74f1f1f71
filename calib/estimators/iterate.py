"""The iteration loop shared by Gauss-Newton (eq. 14) and the batch EKF (eqs. 16-17).

Both relinearise at the current estimate, take a step, and stop by the paper's
rule (``||step||`` and ``||e||`` below ``tol``) or, for noisy data whose ``e``
cannot reach zero, by a rule of their own; a non-finite or exploding cost
stops them as diverged, keeping the best earlier iterate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import result as R
from .problem import Problem


STOP_MESSAGES = {
    R.TOLERANCE: "||step|| and ||e|| below tol (the paper's rule).",
    R.STEP: "||step|| below tol; the residual cannot reach zero (noisy data).",
    R.COST: "the cost stopped changing (noisy data).",
    R.MAX_ITERATIONS: "no convergence in {max_iterations} iterations.",
    R.DIVERGED: "{name} diverged (the cost exploded or became non-finite); the best earlier iterate is kept.{advice}",
}
"""One sentence per stop reason of the loop, for :attr:`CalibrationResult.message`."""


def stop_message(reason: str, name: str, max_iterations: int, advice: str = "") -> str:
    """The sentence for a stop ``reason`` of the estimator ``name`` (``advice`` follows a divergence)."""
    return STOP_MESSAGES[reason].format(name=name, max_iterations=max_iterations, advice=advice)


@dataclass(frozen=True)
class Outcome:
    """Where an iteration ended.

    Attributes:
        estimate: The final iterate, or the best one when it diverged [m, rad].
        reason: A stop reason of :mod:`calib.estimators.result`.
        iterations: Linearisations done.
        costs: ``||e||²`` at each iterate, the final one included [m²].
        jacobian: The last Jacobian, when the last step was below ``tol`` (it then
            differs from the one at ``estimate`` by O(tol), far below what the
            covariance needs); None otherwise.
    """

    estimate: np.ndarray
    reason: str
    iterations: int
    costs: list[float]
    jacobian: np.ndarray | None = None

    @property
    def diverged(self) -> bool:
        return self.reason == R.DIVERGED


def iterate(problem: Problem, dk0: np.ndarray, step: Callable[[np.ndarray, np.ndarray], np.ndarray], *, tol: float,
            cost_tol: float, max_iterations: int, divergence_factor: float, step_alone: bool) -> Outcome:
    """Run ``dk += step(J, e)`` until a stopping rule holds.

    Args:
        problem: Residuals and Jacobian.
        dk0: (p,) starting point [m, rad].
        step: The update from the Jacobian (m, p) and the residual (m,).
        tol: The paper's threshold on ``||step||`` and ``||e||``.
        cost_tol: Relative change of the cost that counts as stalled.
        max_iterations: Iteration limit.
        divergence_factor: Cost above this multiple of the initial cost means divergence.
        step_alone: True: ``||step|| < tol`` alone stops it (``STEP``) and a stalled
            cost stops it (``COST``); False: a stalled cost stops it only together
            with ``||step|| < tol``.
    """
    dk = np.array(dk0, dtype=float)
    best, best_cost, costs = dk.copy(), np.inf, []
    reason, iterations = R.MAX_ITERATIONS, 0
    for iterations in range(1, max_iterations + 1):
        e, J = problem.evaluate(dk)
        cost = float(e @ e)
        costs.append(cost)
        if not np.isfinite(cost) or cost > divergence_factor * max(costs[0], 1e-30):
            reason = R.DIVERGED
            break
        if cost < best_cost:
            best, best_cost = dk.copy(), cost
        delta = step(J, e)
        dk = dk + delta
        small = np.linalg.norm(delta) < tol
        stalled = len(costs) > 1 and abs(costs[-2] - cost) <= cost_tol * cost
        if small and np.linalg.norm(e) < tol:
            reason = R.TOLERANCE
        elif step_alone and small:
            reason = R.STEP
        elif stalled and (step_alone or small):
            reason = R.COST
        else:
            continue
        break
    if reason == R.DIVERGED:
        return Outcome(best, reason, iterations, costs)
    cost = float(np.sum(problem.residual(dk) ** 2))
    if not np.isfinite(cost):
        return Outcome(best, R.DIVERGED, iterations, costs)
    return Outcome(dk, reason, iterations, costs + [cost], J if reason in (R.TOLERANCE, R.STEP) else None)
