"""The paper's batch-iterated extended Kalman filter, eqs. (16)-(17).

Each iteration relinearises at the current estimate and applies

    dk += P Jᵀ (J P Jᵀ + R)⁻¹ e                 (16)
    P   = (I - P Jᵀ (J P Jᵀ + R)⁻¹ J) P + Q       (17)

with the whole data set as one measurement. Written literally, (16) solves a
6n x 6n system. With ``R = r I`` the information form is the same algebra at
O(n p²) a step:

    A   = P⁻¹ + JᵀJ / r
    dk += A⁻¹ Jᵀ e / r
    P   = A⁻¹ + Q

(Woodbury's identity; both forms are in this module and agree to 1e-10 in the
tests). At a fixed point ``Jᵀe = 0``: the least-squares solution, whatever Q,
R and P0; the EKF differs from LSE only through where it stops.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from calib.errors import InputError
from . import result as R
from .iterate import iterate, stop_message
from .problem import Problem

FORMS = ("information", "literal")
"""The two algebraic forms of eqs. (16)-(17)."""


@dataclass(frozen=True)
class EKFOptions:
    """Options of :func:`ekf`; the defaults are the paper's Section V settings.

    Attributes:
        q: ``Q = q I`` (p x p), the "system noise" [SI units²]. Paper: 1e-4.
        r: ``R = r I`` (6n x 6n), the measurement noise [m²]. Paper: 1e-4
            (written ``I34`` there; R must match the measurement vector).
        p0: ``P0 = p0 I``. Not given in the paper; 1e-4, the scale of Q and R
            (1 cm, 0.57 deg: the size of the paper's errors).
        tol: The paper's rule: stop when ``||step||`` and ``||e||`` are below it.
        cost_tol: Noisy data: stop when the cost changes by less than this fraction
            and ``||step||`` is below ``tol``.
        max_iterations: The paper's limit.
        form: ``"information"`` (O(n p²)) or ``"literal"`` (eqs. 16-17 as written, O(n³)).
        divergence_factor: Stop as diverged when the cost exceeds this multiple of the initial cost.
    """

    q: float = 1e-4
    r: float = 1e-4
    p0: float = 1e-4
    tol: float = 1e-7
    cost_tol: float = 1e-14
    max_iterations: int = 10_000
    form: str = "information"
    divergence_factor: float = 1e6

    def __post_init__(self) -> None:
        if self.form not in FORMS:
            raise InputError(f"unknown EKF form {self.form!r}.", key="form", hint=f"Pass one of {', '.join(FORMS)}.")


def information_step(P: np.ndarray, J: np.ndarray, e: np.ndarray, r: float, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One iteration of (16)-(17) in information form: (step (p,), next P (p, p))."""
    import scipy.linalg  # here, not at the top: a run that never calls it skips 0.2 s of import
    p = P.shape[0]
    P_inv = scipy.linalg.cho_solve(scipy.linalg.cho_factor(P), np.eye(p))
    A = P_inv + (J.T @ J) / r
    A_factor = scipy.linalg.cho_factor(A)
    step = scipy.linalg.cho_solve(A_factor, J.T @ e / r)
    P_next = scipy.linalg.cho_solve(A_factor, np.eye(p)) + Q
    return step, 0.5 * (P_next + P_next.T)


def literal_step(P: np.ndarray, J: np.ndarray, e: np.ndarray, r: float, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One iteration of (16)-(17) exactly as written: (step (p,), next P (p, p))."""
    import scipy.linalg  # here, not at the top: a run that never calls it skips 0.2 s of import
    S = J @ P @ J.T + r * np.eye(J.shape[0])
    K = scipy.linalg.solve(S, J @ P, assume_a="pos").T  # P Jᵀ S⁻¹, S symmetric
    step = K @ e
    P_next = (np.eye(P.shape[0]) - K @ J) @ P + Q
    return step, P_next


def ekf(problem: Problem, options: EKFOptions = EKFOptions(), *, sigma: float | None = None,
        dk0: np.ndarray | None = None) -> R.CalibrationResult:
    """Estimate ``dk`` with the paper's iterated EKF.

    The reported covariance is ``sigma² (JᵀJ)⁻¹`` at the estimate, like every
    method's; the filter's own P (which Q keeps above ``q I``) is in
    ``result.extra["P"]``.
    """
    start = time.perf_counter()
    p = problem.n_parameters
    dk0 = problem.x0 if dk0 is None else dk0
    state = {"P": options.p0 * np.eye(p)}
    Q = options.q * np.eye(p)
    step_fn = information_step if options.form == "information" else literal_step

    def step(J: np.ndarray, e: np.ndarray) -> np.ndarray:
        delta, state["P"] = step_fn(state["P"], J, e, options.r, Q)
        return delta

    out = iterate(problem, dk0, step, tol=options.tol, cost_tol=options.cost_tol,
                  max_iterations=options.max_iterations, divergence_factor=options.divergence_factor, step_alone=False)
    message = stop_message(out.reason, "The EKF", options.max_iterations)
    return R.finish(problem, "ekf", out.estimate, sigma=sigma, iterations=out.iterations,
                    wall_time=time.perf_counter() - start, converged=out.reason in (R.TOLERANCE, R.COST),
                    stop_reason=out.reason, message=message, cost_history=out.costs, best_is_last=not out.diverged, jacobian=out.jacobian,
                    extra={"P": state["P"], "options": options})
