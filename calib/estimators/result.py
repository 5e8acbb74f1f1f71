"""The one result type every estimator returns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.measurements.kinds.base import Nuisance
from calib.model.parameters import ParameterSet
from .problem import Problem

# Stop reasons, recorded in every result.
TOLERANCE = "tolerance"        # ||step|| and ||e|| both below tol (the paper's rule)
STEP = "step"                  # ||step|| below step_tol: noisy data, e cannot reach 0
COST = "cost"                  # relative change of the cost below cost_tol
MAX_ITERATIONS = "max_iterations"
DIVERGED = "diverged"          # non-finite or exploding cost; the best estimate is kept
NO_PROGRESS = "no_progress"    # no decrease of the cost for many iterations
SOLVER = "solver"              # scipy's own stopping test (message in `message`)
STD_BELOW = "std_below"        # online EKF: every sigma below its threshold


@dataclass(frozen=True)
class CalibrationResult:
    """Estimate, uncertainty and diagnostics of one calibration.

    Attributes:
        method: ``"lse"``, ``"lm"``, ``"ekf"`` or ``"online-ekf"``.
        parameters: The estimated robot parameters: the layout of ``dk``, the first p entries of ``estimate``.
        estimate: (p + k,) estimated errors ``dk`` [m, rad], then the k nuisance
            parameters of the measurement kind (none for laser spots).
        covariance: (p + k, p + k) covariance of the estimate [m², rad², m·rad]:
            ``sigma² (JᵀJ + prior information)⁻¹`` at the estimate.
        sigma: Noise standard deviation per spot coordinate used for
            ``covariance`` [m]: given, or estimated from the residuals.
        sigma_estimated: True when ``sigma`` was estimated from the residuals.
        iterations: Iterations (Jacobian evaluations for ``lm``).
        wall_time: Seconds spent in the estimator.
        converged: True when a convergence test stopped it.
        stop_reason: One of the constants of this module.
        message: One sentence for people.
        residuals: (n, L, 2) measured minus predicted spots at the estimate [m].
        cost_history: (iterations + 1,) ``||e||²`` at each iterate [m²].
        best_estimate_is_last: False when divergence made the result fall back to the best earlier iterate.
        extra: Method-specific diagnostics (the EKF's own P, per-pose histories, ...).
        nuisance: The nuisance parameters: the layout of ``estimate`` after ``dk``.
    """

    method: str
    parameters: ParameterSet
    estimate: np.ndarray
    covariance: np.ndarray
    sigma: float
    sigma_estimated: bool
    iterations: int
    wall_time: float
    converged: bool
    stop_reason: str
    message: str
    residuals: np.ndarray
    cost_history: np.ndarray
    best_estimate_is_last: bool = True
    extra: dict = field(default_factory=dict)
    nuisance: Nuisance = field(default_factory=Nuisance)

    @property
    def dk(self) -> np.ndarray:
        """(p,) the robot's estimated errors [m, rad]."""
        return self.estimate[: len(self.parameters)]

    @property
    def nuisance_estimate(self) -> np.ndarray:
        """(k,) the estimated nuisance parameters [m, rad]."""
        return self.estimate[len(self.parameters):]

    @property
    def std(self) -> np.ndarray:
        """(p,) standard deviation of each parameter [m or rad]."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def distances(self) -> np.ndarray:
        """(n, L) distance between measured and predicted spots at the estimate [m]."""
        return np.linalg.norm(self.residuals, axis=-1)

    def as_dict(self) -> dict[str, float]:
        """``{parameter name: estimate}``."""
        return dict(zip(self.parameters.names, map(float, self.estimate)))


def information(J: np.ndarray) -> np.ndarray:
    """``JᵀJ`` (p, p) of a stacked Jacobian (m, p)."""
    return J.T @ J


RANK_RTOL = 1e-12
"""Eigenvalues of the scaled ``JᵀJ`` below this fraction of the largest count as zero."""
PRIOR_RANK_RTOL = 1e-15
"""The same with a prior's rows in ``JᵀJ``: positive definite by construction, its eigenvalues are exact to about
``p · eps`` of the largest, so only what rounding cannot tell from zero counts as zero. A direction the data do not
see then has the prior's variance, not an infinite one, however small σ is (noise-free data: σ at its floor)."""


def covariance(J: np.ndarray, sigma: float) -> np.ndarray:
    """``sigma² (JᵀJ)⁻¹`` from the eigen-decomposition of the column-scaled ``JᵀJ`` (p x p).

    Directions the data cannot see (eigenvalues below 1e-12 of the largest,
    i.e. singular values below 1e-6 of the largest, well above rounding) get
    infinite variance on the parameters they involve, so that their standard
    deviations say so; with fewer rows than parameters there always are some.
    """
    return information_covariance(J.T @ J, sigma)


def information_covariance(N: np.ndarray, sigma: float, rtol: float = RANK_RTOL) -> np.ndarray:
    """:func:`covariance` from ``N = JᵀJ`` (p, p) (an estimator's normal equations: the tall ``J`` not needed);
    eigenvalues below ``rtol`` of the largest count as zero (:data:`PRIOR_RANK_RTOL` when ``N`` holds a prior)."""
    scale = np.sqrt(np.clip(np.diag(N), 0.0, None))
    scale[scale == 0] = 1.0
    lam, V = np.linalg.eigh(N / np.outer(scale, scale))
    keep = lam > rtol * lam[-1] if lam.size and lam[-1] > 0 else np.zeros_like(lam, dtype=bool)
    W = V[:, keep] / np.sqrt(lam[keep])
    C = (W @ W.T) / np.outer(scale, scale) * sigma**2
    if not np.all(keep):
        unseen = np.max(np.abs(V[:, ~keep]), axis=1) > 1e-8
        C[unseen, unseen] = np.inf
    return C


def finish(problem: Problem, method: str, dk: np.ndarray, *, sigma: float | None, iterations: int, wall_time: float,
           converged: bool, stop_reason: str, message: str, cost_history: list[float],
           best_is_last: bool = True, extra: dict | None = None, jacobian: np.ndarray | None = None,
           information: np.ndarray | None = None) -> CalibrationResult:
    """Build the result: residuals at ``dk``, and the covariance from ``jacobian`` (default: J at ``dk``) or from
    ``information``, ``JᵀJ`` at ``dk`` (p + k, p + k; the prior's rows included)."""
    if information is not None:
        e, J = problem.residual(dk), None
    elif jacobian is None:
        e, J = problem.evaluate(dk)
    else:
        e, J = problem.residual(dk), jacobian
    residuals = problem.data_residual(e)
    m, p = residuals.size, len(dk)
    estimated = sigma is None
    if estimated:
        dof = m - p
        sigma = float(np.sqrt(np.sum(residuals**2) / dof)) if dof > 0 else float("nan")
    weight = problem.sigma if problem.prior is not None else sigma
    rtol = PRIOR_RANK_RTOL if problem.prior is not None else RANK_RTOL  # with a prior, N is positive definite
    C = information_covariance(J.T @ J if J is not None else information, weight, rtol)
    if problem.prior is not None and problem.sigma != sigma:
        C = C * (sigma / problem.sigma) ** 2
    return CalibrationResult(method=method, parameters=problem.rig.parameters, estimate=np.array(dk, dtype=float),
                             covariance=C, sigma=float(sigma), sigma_estimated=estimated, iterations=iterations,
                             wall_time=wall_time, converged=converged, stop_reason=stop_reason, message=message,
                             residuals=residuals, cost_history=np.array(cost_history), best_estimate_is_last=best_is_last,
                             extra=extra or {}, nuisance=problem.nuisance)
