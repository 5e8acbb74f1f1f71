"""Levenberg-Marquardt on the normal equations, for tall problems with many nuisance parameters.

scipy's MINPACK LM factors the whole ``(m, p)`` Jacobian by an unblocked QR at
every iteration; for the measurement kinds with nuisance parameters (hundreds
of poses, tens of socket or tracker coordinates) that dominates the run. Here
each iteration forms ``AᵀA`` and ``Aᵀe`` of the scaled Jacobian
(:meth:`calib.estimators.problem.Problem.normal_equations`: from the kind's own
structure when it has one, as the sockets' centres, else with one BLAS product) and
solves the damped ``(AᵀA + μ I) δ = Aᵀe`` by Cholesky (p x p). The squared
condition number is harmless for gauge-free problems (cond(A) ~ 1e3 on
MUKCa's data); the damping keeps the system positive definite when the
selection is redundant.

Damping follows Nielsen's rule: a step is accepted when the cost decreases;
then ``μ ← μ · max(1/10, 1 - (2ρ - 1)³)`` with ``ρ`` the actual over the
predicted decrease (Nielsen's bound is 1/3: near a minimum of a nearly linear problem, 1/10 reaches
Gauss-Newton's steps in fewer evaluations), else ``μ ← μ ν`` and ``ν ← 2ν``. It stops when the relative
cost decrease, the scaled step or the gradient falls below its tolerance, for a rejected step as for an
accepted one (as MINPACK does): at a minimum reached to rounding, every step is rejected, and without that
test ``μ`` would double until it overflowed (``inf · 0`` in ``μ I``: a RuntimeWarning, then NaN steps).
It also stops, before evaluating a step, when no step can lower the cost by ``dtol``: the Gauss-Newton
decrement ``gᵀ H⁻¹ g``, the undamped step's predicted decrease, is below ``dtol`` times the cost. That last
step is then taken without an evaluation (it only confirms the minimum; near it the linearised problem is exact
to that order), so that the estimate is the minimum to well below the cost's tolerance.

With ``retune`` (a rule from the data rows' normal equations to a re-weighed prior: another σ, another prior
scale), the weights are re-chosen near a minimum (once an accepted step gains less than :data:`NEAR`, and
wherever the run would stop), and the prior's block of ``AᵀA`` re-weighed (the data's block does not depend on
them): one run reaches the fixed point of "fit, then re-choose σ (and λ)", in about as many iterations as one
fit with them known. It stops only once the rule says they have settled. ``noise`` (σ from the data rows'
cost) is the rule of σ alone, settled when it changes by less than 1 %; :class:`calib.estimators.evidence.
EvidenceRule` chooses σ and the prior's scale by the evidence.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import result as R
from .problem import Problem


@dataclass(frozen=True)
class NormalLMOptions:
    """Options of :func:`normal_lm`.

    Attributes:
        length_scale: Typical size of a length unknown [m] (variable scaling).
        angle_scale: Typical size of an angle unknown [rad].
        ftol: Stop when an accepted step lowers the cost by less than this fraction.
        dtol: Stop, before evaluating a step, when no step can lower the cost by more than this fraction (the
            Gauss-Newton decrement); that last step is then taken without an evaluation.
        xtol: Stop when the scaled step is below ``xtol · (xtol + ||scaled x||)``.
        gtol: Stop when the scaled gradient's largest entry is below this [m].
        tau: Initial damping, relative to the largest diagonal entry of ``AᵀA``.
        max_iterations: Cap on Jacobian evaluations.
    """

    length_scale: float = 0.010
    angle_scale: float = float(np.deg2rad(1.0))
    ftol: float = 1e-12
    dtol: float = 1e-10
    xtol: float = 1e-12
    gtol: float = 1e-14
    tau: float = 1e-6
    max_iterations: int = 200


MAX_DAMPING = 1e20
"""The damping ``μ`` stops the run above this multiple of ``AᵀA``'s largest diagonal entry (at least 1): every
step is then rounding noise. Without a bound, ``μ`` doubles on each rejected step until it overflows."""
SIGMA_RTOL = 0.01
"""With ``noise``: σ has settled when it changes by less than this fraction."""
NEAR = 0.1
"""With ``retune``: the weights are re-chosen once an accepted step lowers the cost by less than this fraction
(near a minimum: the residuals are then those of a fit, not of the start; 0.1 on MUKCa's sockets: the first
re-choice after 3-4 steps, the fixed point in 6-7 evaluations against 8 with 0.01)."""
MU_DROP = 0.1
"""An accepted step divides the damping by at most this factor (Nielsen's rule uses 1/3)."""


def normal_lm(problem: Problem, options: NormalLMOptions = NormalLMOptions(), *, sigma: float | None = None,
              x0: np.ndarray | None = None, noise: Callable[[float], float] | None = None,
              retune: Retune | None = None) -> R.CalibrationResult:
    """Estimate ``[dk; nuisance]`` by damped least squares on the normal equations (linear loss).

    Args:
        problem: Residuals and Jacobian (any kind, with or without a prior).
        options: Scaling, tolerances, damping.
        sigma: Known noise standard deviation [m]; None = estimated from the residuals.
        x0: Starting point (p + k,); default the nominal robot and the kind's initial nuisance values.
        noise: With a prior: σ [m] from the data rows' cost ``Σ e²`` [m²], re-estimated near a minimum
            (the result's ``sigma`` is then the last one, and ``extra["sigma_updates"]`` counts the changes).
        retune: With a prior: ``retune(problem, x, cost, H, g, scale)`` from the data rows' normal equations at
            ``x`` (column-scaled by ``scale``) returns the problem with its prior re-weighed (another σ, another
            prior scale), or None once those have settled (:class:`Retune`); replaces ``noise``.
    """
    start = time.perf_counter()
    scale = problem.scale(options.length_scale, options.angle_scale)
    x = problem.x0 if x0 is None else np.array(x0, dtype=float)
    p = problem.n_robot
    if retune is None and noise is not None:
        retune = _noise_rule(noise)
    tuned = retune is not None and problem.prior is not None

    def equations(x: np.ndarray, problem: Problem):
        """``(data, cost, H, g)``: the data rows' ``(cost, H, g)`` (None without ``retune``) and the whole's."""
        if not tuned:
            return (None, *problem.normal_equations(x, scale))
        data = problem.data_normal_equations(x, scale)
        return (data, *_with_prior(problem, data, x[:p], scale[:p]))

    data, cost, H, g = equations(x, problem)
    updates, settled_at, near = 0, None, x0 is not None  # near: a warm start may be at the minimum already
    costs, mu, nu, iterations = [cost], None, 2.0, 1
    reason, message = R.MAX_ITERATIONS, f"no convergence in {options.max_iterations} evaluations."
    while iterations < options.max_iterations:
        if np.max(np.abs(g)) < options.gtol:  # a minimum (noise-free data start at it): the weights settled there too
            retuned = retune(problem, x, *data, scale) if tuned and settled_at is not x else None
            if retuned is not None:
                problem, updates = retuned, updates + 1
                cost, H, g = _with_prior(problem, data, x[:p], scale[:p])
                continue
            reason, message = R.SOLVER, "the gradient is below gtol."
            break
        decrement, newton = _decrement(H, g) if near else (float("inf"), None)
        if decrement <= options.dtol * cost:  # no step can gain dtol: a minimum
            retuned = retune(problem, x, *data, scale) if tuned and settled_at is not x else None
            if retuned is None:  # the last Gauss-Newton step, too small to be worth an evaluation, is taken
                x = x + scale * newton
                reason, message = R.SOLVER, "no step can lower the cost by dtol (the Gauss-Newton decrement)."
                break
            problem, updates = retuned, updates + 1
            cost, H, g = _with_prior(problem, data, x[:p], scale[:p])
            continue
        mu = options.tau * float(np.max(np.diag(H))) if mu is None else mu
        if not mu < MAX_DAMPING * max(1.0, float(np.max(np.diag(H)))):  # no step of any length lowers the cost
            reason, message = R.NO_PROGRESS, "no step lowers the cost (the damping reached its bound)."
            break
        try:
            lower = np.linalg.cholesky(H + mu * np.eye(len(g)))  # numpy's: scipy.linalg is 0.2 s to import
            step = np.linalg.solve(lower.T, np.linalg.solve(lower, g))
        except np.linalg.LinAlgError:
            mu, nu = mu * nu, 2 * nu
            continue
        x_new = x + scale * step
        data_new, cost_new, H_new, g_new = equations(x_new, problem)
        iterations += 1
        predicted = float(step @ (mu * step + g))
        rho = (cost - cost_new) / predicted if predicted > 0 else -1.0
        small_step = np.linalg.norm(step) <= options.xtol * (options.xtol + np.linalg.norm(x / scale))
        accepted = bool(np.isfinite(cost_new) and rho > 0)
        if accepted:
            small_gain = cost - cost_new <= options.ftol * cost
            cost_before = cost
            x, data, H, g, cost = x_new, data_new, H_new, g_new, cost_new
            costs.append(cost)
            mu *= max(MU_DROP, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
        else:  # at the minimum to rounding, the steps are rejected: a tiny one, or one whose gains are tiny, ends it
            small_gain = bool(np.isfinite(cost_new)) and predicted <= options.ftol * cost and \
                abs(cost - cost_new) <= options.ftol * cost
            cost_before = cost
        if tuned and (small_step or (accepted and cost_before - cost_new <= NEAR * cost_before)
                      or (not accepted and small_gain)):
            retuned = retune(problem, x, *data, scale)
            if retuned is not None:  # the prior re-weighed; the data's block is unchanged
                problem, updates = retuned, updates + 1
                cost, H, g = _with_prior(problem, data, x[:p], scale[:p])
                continue
            settled_at = x  # settled here: the decrement's stop needs no second call at the same point
        if small_gain or small_step:
            reason = R.SOLVER
            message = "the cost stopped decreasing (ftol)." if small_gain else "the step is below xtol."
            break
        if not accepted:
            mu, nu = mu * nu, 2 * nu
        near = not accepted or cost_before - cost_new <= NEAR * cost_before
    extra = {"solver": "normal-equations LM"}
    if tuned:
        sigma = problem.sigma
        extra["sigma_updates"] = updates
    result = R.finish(problem, "lm", x, sigma=sigma, iterations=iterations, wall_time=time.perf_counter() - start,
                      converged=reason == R.SOLVER, stop_reason=reason, message=message, cost_history=costs,
                      extra=extra, information=H / np.outer(scale, scale))
    return result


Retune = Callable[[Problem, np.ndarray, float, np.ndarray, np.ndarray, np.ndarray], "Problem | None"]
"""``retune(problem, x, cost, H, g, scale)``: the data rows' cost ``Σ e²`` [m²], ``H = AᵀA`` and ``g = Aᵀe`` of
``A = J diag(scale)`` at ``x`` (p + k,) give the problem with its prior re-weighed, or None when settled."""


def _with_prior(problem: Problem, data: tuple[float, np.ndarray, np.ndarray], dk: np.ndarray, scale: np.ndarray
                ) -> tuple[float, np.ndarray, np.ndarray]:
    """The whole problem's ``(cost, H, g)`` from its data rows' ``data`` and its prior's rows at ``dk``."""
    cost_d, H_d, g_d = data
    cost_p, H_p, g_p = problem.prior_normal_equations(dk, scale)
    H, g, p = H_d.copy(), g_d.copy(), len(dk)
    H[:p, :p] += H_p
    g[:p] += g_p
    return cost_d + cost_p, H, g


def _decrement(H: np.ndarray, g: np.ndarray) -> tuple[float, np.ndarray | None]:
    """``gᵀ H⁻¹ g``, the largest decrease of the cost ``e·e`` any step can give on the linearised problem, and that
    step ``H⁻¹ g`` (undamped Gauss-Newton, scaled units); ``(inf, None)`` when ``H`` is not positive definite."""
    try:
        lower = np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        return float("inf"), None
    w = np.linalg.solve(lower, g)
    return float(w @ w), np.linalg.solve(lower.T, w)


def _noise_rule(noise: Callable[[float], float]) -> Retune:
    """``noise`` as a :data:`Retune`: σ from the data rows' cost, settled within :data:`SIGMA_RTOL`."""
    def retune(problem: Problem, x, cost: float, H, g, scale) -> Problem | None:
        new = noise(cost)
        return None if abs(new - problem.sigma) <= SIGMA_RTOL * problem.sigma else problem.with_sigma(new)
    return retune
