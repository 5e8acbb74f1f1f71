"""Least-squares estimation by Gauss-Newton, eq. (14).

Each iteration solves ``J · step = e`` by a column-scaled QR least-squares
solve (LAPACK ``gelsy``); ``JᵀJ`` is never inverted. Starting from the nominal
robot (``dk = 0``), it stops by the paper's rule (both ``||step||`` and ``||e||``
below ``tol``), or, for noisy data whose ``e`` cannot reach 0, on ``||step||``
alone or on the relative change of the cost.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import result as R
from .iterate import iterate, stop_message
from .problem import Problem


@dataclass(frozen=True)
class GaussNewtonOptions:
    """Options of :func:`gauss_newton`.

    Attributes:
        tol: Threshold of the paper's rule on ``||step||`` [m, rad] and ``||e||`` [m].
        cost_tol: Stop when the cost changes by less than this fraction.
        max_iterations: The paper's limit.
        divergence_factor: Stop as diverged when the cost exceeds this multiple of the initial cost.
    """

    tol: float = 1e-7
    cost_tol: float = 1e-14
    max_iterations: int = 10_000
    divergence_factor: float = 1e6


def solve_step(J: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Least-squares ``step`` (p,) of ``J step = e`` by Householder QR, columns scaled to unit norm.

    LAPACK ``dgeqrf`` / ``dormqr`` / ``dtrtrs`` directly: half the time of
    ``scipy.linalg.lstsq`` on these tall, thin systems. When R is numerically
    singular (a rank-deficient selection) it falls back to the rank-revealing
    ``gelsy`` (QR with column pivoting), which returns the minimum-norm step.
    """
    import scipy.linalg  # here, not at the top: a run that never calls it skips 0.2 s of import
    from scipy.linalg import lapack

    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    A = np.divide(J, scale, out=np.empty(J.shape, order="F"))  # LAPACK's column order, in one pass
    m, p = A.shape
    if m >= p:
        qr, tau, _, info = lapack.dgeqrf(A, overwrite_a=True)
        diag = np.abs(np.diag(qr[:p, :p]))
        if info == 0 and diag.min() > 1e-10 * diag.max():
            qte, _, info = lapack.dormqr("L", "T", qr, tau, e[:, None], lwork=max(1, 64 * p), overwrite_c=False)
            step, info_t = lapack.dtrtrs(qr[:p, :p], qte[:p])
            if info == 0 and info_t == 0:
                return step.ravel() / scale
    step, *_ = scipy.linalg.lstsq(J / scale, e, lapack_driver="gelsy", check_finite=False)
    return step / scale


def gauss_newton(problem: Problem, options: GaussNewtonOptions = GaussNewtonOptions(), *, sigma: float | None = None,
                 dk0: np.ndarray | None = None) -> R.CalibrationResult:
    """Estimate ``dk`` by Gauss-Newton (the paper's LSE).

    Args:
        problem: Data and rig.
        options: Stopping rule.
        sigma: Known noise standard deviation [m]; None = estimate it from the residuals.
        dk0: Starting point; default the nominal robot.
    """
    start = time.perf_counter()
    dk0 = problem.x0 if dk0 is None else dk0
    out = iterate(problem, dk0, solve_step, tol=options.tol, cost_tol=options.cost_tol,
                  max_iterations=options.max_iterations, divergence_factor=options.divergence_factor, step_alone=True)
    message = stop_message(out.reason, "Gauss-Newton", options.max_iterations,
                           " Use the damped method 'lm', a prior, or more poses.")
    return R.finish(problem, "lse", out.estimate, sigma=sigma, iterations=out.iterations,
                    wall_time=time.perf_counter() - start, converged=out.reason in (R.TOLERANCE, R.STEP, R.COST),
                    stop_reason=out.reason, message=message, cost_history=out.costs, best_is_last=not out.diverged, jacobian=out.jacobian)
