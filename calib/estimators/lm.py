"""Damped least squares: Levenberg-Marquardt through ``scipy.optimize.least_squares``
with the analytic Jacobian, parameter scaling, and robust losses.

Plain Gauss-Newton from the nominal robot can overshoot when few poses make
``JᵀJ`` ill-conditioned (10 poses with the paper's errors diverge for some
seeds); the trust region here cannot. With the ``linear`` loss it uses MINPACK's
LM; a robust loss (``huber``, ``soft_l1``, ``cauchy``) needs scipy's ``trf``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from calib.errors import InputError, suggest
from . import result as R
from .problem import Problem

LOSSES = ("linear", "huber", "soft_l1", "cauchy")


@dataclass(frozen=True)
class LMOptions:
    """Options of :func:`levenberg_marquardt`.

    Attributes:
        loss: ``linear`` (least squares), ``huber``, ``soft_l1`` or ``cauchy``.
        f_scale: Residual size where a robust loss starts to down-weight [m];
            None = 3 sigma of the noise (or 3 mm when sigma is unknown).
        length_scale: Typical size of a length error, for ``x_scale`` [m].
        angle_scale: Typical size of an angle error, for ``x_scale`` [rad].
        xtol: scipy's relative step tolerance.
        ftol: scipy's relative cost tolerance.
        gtol: scipy's gradient tolerance.
        max_nfev: Cap on residual evaluations; None = scipy's default.
    """

    loss: str = "linear"
    f_scale: float | None = None
    length_scale: float = 0.010
    angle_scale: float = np.deg2rad(1.0)
    xtol: float = 1e-12
    ftol: float = 1e-12
    gtol: float = 1e-12
    max_nfev: int | None = None

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise InputError(f"unknown loss {self.loss!r}.{suggest(str(self.loss), LOSSES)}", key="loss",
                             hint=f"Pass one of {', '.join(LOSSES)}.")


def levenberg_marquardt(problem: Problem, options: LMOptions = LMOptions(), *, sigma: float | None = None,
                        dk0: np.ndarray | None = None) -> R.CalibrationResult:
    """Estimate ``dk`` with a damped, scaled, optionally robust least-squares solver.

    Args:
        problem: Data and rig.
        options: Loss, scaling and tolerances.
        sigma: Known noise standard deviation [m]; None = estimate it from the residuals.
        dk0: Starting point (p + k,); default the nominal robot and the kind's initial nuisance values.
    """
    start = time.perf_counter()
    p = problem.n_parameters
    x0 = problem.x0 if dk0 is None else np.array(dk0, dtype=float)
    x_scale = problem.scale(options.length_scale, options.angle_scale)
    costs: list[float] = []

    def fun(x: np.ndarray) -> np.ndarray:
        e, _ = problem.evaluate(x)
        costs.append(float(e @ e))
        return -e  # scipy minimises ||f||²; f = predicted - measured

    def jac(x: np.ndarray) -> np.ndarray:
        return problem.evaluate(x)[1]

    robust = options.loss != "linear"
    f_scale = options.f_scale
    if f_scale is None:
        f_scale = 3.0 * sigma if sigma else 0.003
    kwargs = dict(jac=jac, x_scale=x_scale, xtol=options.xtol, ftol=options.ftol, gtol=options.gtol,
                  max_nfev=options.max_nfev)
    m = problem.n_data + (problem.n_robot if problem.prior is not None else 0)
    if robust or m < p:
        loss = options.loss if problem.prior is None else _data_rows_only(options.loss, problem.n_data)
        kwargs.update(method="trf", loss=loss, f_scale=f_scale)
    else:
        kwargs.update(method="lm")
    with np.errstate(all="ignore"):
        import scipy.optimize  # about 0.1 s to import: commands that never estimate (analyze, poses) skip it

        sol = scipy.optimize.least_squares(fun, x0, **kwargs)
    finite = bool(np.all(np.isfinite(sol.x)) and np.isfinite(sol.cost))
    converged = bool(sol.status > 0) and finite
    reason = R.SOLVER if converged else (R.DIVERGED if not finite else R.MAX_ITERATIONS)
    dk = sol.x if finite else x0
    extra = {"nfev": int(sol.nfev), "njev": int(sol.njev or 0), "scipy_status": int(sol.status), "loss": options.loss,
             "f_scale": float(f_scale)}
    if robust:
        extra["weights"] = problem.data_residual(_robust_weights(sol.fun[: problem.n_data], options.loss, f_scale))
    return R.finish(problem, "lm", dk, sigma=sigma, iterations=int(sol.njev or sol.nfev),
                    wall_time=time.perf_counter() - start, converged=converged, stop_reason=reason,
                    message=str(sol.message), cost_history=costs, best_is_last=finite, extra=extra)


def _data_rows_only(loss: str, n_data: int):
    """scipy's ``loss`` as a callable that applies it to the first ``n_data`` rows and leaves the prior's alone.

    ``z`` (m,) is ``(f / f_scale)²``; the result (3, m) holds ``rho(z)``, ``rho'(z)`` and ``rho''(z)``, the
    formulas of scipy's own ``huber``, ``soft_l1`` and ``cauchy``, and ``z, 1, 0`` (least squares) on the rows
    after ``n_data``: the prior is a Gaussian term, not a measurement that can be an outlier.
    """

    def rho(z: np.ndarray) -> np.ndarray:
        out = np.empty((3, len(z)))
        out[0], out[1], out[2] = z, 1.0, 0.0
        d = z[:n_data]
        if loss == "huber":
            small = d <= 1
            root = np.sqrt(np.maximum(d, 1e-300))
            out[0, :n_data] = np.where(small, d, 2 * root - 1)
            out[1, :n_data] = np.where(small, 1.0, 1.0 / root)
            out[2, :n_data] = np.where(small, 0.0, -0.5 / (root * np.maximum(d, 1e-300)))
        elif loss == "soft_l1":
            t = 1 + d
            out[0, :n_data] = 2 * (np.sqrt(t) - 1)
            out[1, :n_data] = t**-0.5
            out[2, :n_data] = -0.5 * t**-1.5
        elif loss == "cauchy":
            t = 1 + d
            out[0, :n_data] = np.log1p(d)
            out[1, :n_data] = 1 / t
            out[2, :n_data] = -1 / t**2
        return out

    return rho


def _robust_weights(f: np.ndarray, loss: str, f_scale: float) -> np.ndarray:
    """IRLS weight of each residual under the robust loss (1 = full weight)."""
    z = (f / f_scale) ** 2
    if loss == "huber":
        return np.where(z <= 1, 1.0, 1.0 / np.sqrt(np.maximum(z, 1e-300)))
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1.0 + z)
    if loss == "cauchy":
        return 1.0 / (1.0 + z)
    return np.ones_like(f)
