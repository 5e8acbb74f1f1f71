"""The prior's scale from the data: empirical Bayes (the evidence) on the calibration problem.

The setup's prior is on the physical errors, ``dk ~ N(mean, (Rᵀ R)⁻¹)`` (10 mm and 1 deg by default, ``[prior]``).
This module chooses one multiplier ``λ`` of those physical scales, ``dk ~ N(mean, λ² (Rᵀ R)⁻¹)``, and the noise
``σ``, where the marginal likelihood (the evidence) of the data is stationary: the robot errors integrated over
their prior, the kind's nuisance parameters over a flat one, the model linearised at the estimate (the Laplace
approximation at the MAP). In the prior's units ``u = R (dk - mean)`` the linearised model reads

    z = B u + A_n t + ε,   u ~ N(0, λ² I),  t flat,  ε ~ N(0, σ² I),

with ``B`` the robot columns per unit of ``u`` and ``A_n`` the nuisance columns. Projecting the nuisance out
(``P``) and writing ``h_i`` for the eigenvalues of ``Bᵀ P B`` and ``c_i`` for ``Bᵀ P z`` on its eigenvectors,
the log evidence is, up to a constant (:meth:`EvidenceTerms.log_evidence`),

    -(n/2) log σ² - ½ Σ log(1 + λ² h_i / σ²) - (q - Σ c_i² λ² / (σ² + λ² h_i)) / (2 σ²),

``n`` the data rows less the nuisance's rank and ``q = zᵀ P z``. Its stationary points satisfy MacKay's
equations ``λ² = |u|² / γ`` and ``σ² = |e|² / (n - γ)`` at the MAP ``u`` (residual ``e``), with
``γ = Σ h_i / (h_i + σ²/λ²)`` the number of robot directions the data determine; directions the data do not
see (``h_i = 0``: redundant candidates) do not enter. :func:`evidence_refit` iterates those equations, each
time at the nonlinear estimate refitted at the new ``(λ, σ)``; :class:`EvidenceRule` iterates them within one run
of :func:`calib.estimators.lm_normal.normal_lm`, from the run's own normal equations near each minimum, to the
same fixed point without a fit per step. It does not maximise the linearised evidence
globally: where the linear model fits the data exactly far from the estimate (a Z1 on one known table: the
point's height is linear in the link lengths, and a length along the plane's normal is one of them), that
maximum is at ``σ → 0`` and a huge λ, which the nonlinear problem does not support.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from calib.model.prior import Prior
from .problem import Problem
from .result import CalibrationResult

SCALE_BOUNDS = (0.01, 100.0)
"""λ stays within these bounds [-]: at most 100 times tighter or looser than the setup's prior."""


@dataclass(frozen=True)
class EvidenceTerms:
    """The linearised problem in the prior's units, nuisance projected out.

    Attributes:
        h: (p,) eigenvalues of ``Bᵀ P B``, at least 0 [m² of residual per squared prior unit].
        c: (p,) ``Bᵀ P z`` on the eigenvectors [m · residual].
        q: ``zᵀ P z`` [m²].
        n: Data rows less the rank of the nuisance columns.
    """

    h: np.ndarray
    c: np.ndarray
    q: float
    n: int

    def log_evidence(self, scale: np.ndarray, sigma: np.ndarray) -> np.ndarray:
        """The log evidence (up to a constant) at multipliers ``scale`` and noises ``sigma`` [m] (broadcast)."""
        s2 = np.asarray(sigma, dtype=float)[..., None] ** 2
        l2 = np.asarray(scale, dtype=float)[..., None] ** 2
        fit = self.q - np.sum(self.c**2 * l2 / (s2 + l2 * self.h), axis=-1)
        return (-0.5 * self.n * np.log(s2[..., 0]) - 0.5 * np.sum(np.log1p(l2 * self.h / s2), axis=-1)
                - 0.5 * fit / s2[..., 0])

    def effective_parameters(self, scale: float, sigma: float) -> float:
        """γ: the robot directions the data determine at ``scale`` and ``sigma`` [m] (between 0 and the rank)."""
        return float(np.sum(self.h / (self.h + sigma**2 / scale**2)))


def evidence_terms(H: np.ndarray, g: np.ndarray, cost: float, n_data: int, p: int, root: np.ndarray,
                   column_scale: np.ndarray, u0: np.ndarray) -> EvidenceTerms:
    """The terms of the evidence from the data's normal equations at the linearisation point.

    Args:
        H: (p + k, p + k) ``AᵀA`` of the column-scaled data Jacobian ``A = J diag(column_scale)``.
        g: (p + k,) ``Aᵀ e``, ``e`` the data residual (measured minus predicted) [m].
        cost: ``eᵀ e`` [m²].
        n_data: Data rows.
        p: Robot columns (the first ones).
        root: (p, p) the prior's root ``R`` at scale 1 [1/m, 1/rad].
        column_scale: (p + k,) the column scale of ``A`` [m, rad].
        u0: (p,) ``R (dk - mean)`` at the linearisation point [-].
    """
    H_rn, H_nn = H[:p, p:], H[p:, p:]
    if H_nn.size:
        w, V = np.linalg.eigh(H_nn)
        keep = w > 1e-12 * max(float(w.max()), 1e-300)
        pinv = (V[:, keep] / w[keep]) @ V[:, keep].T
        k = int(keep.sum())
    else:
        pinv, k = np.zeros((0, 0)), 0
    S = H[:p, :p] - H_rn @ pinv @ H_rn.T  # the robot block with the nuisance projected out
    g_s = g[:p] - H_rn @ pinv @ g[p:]
    M = root * column_scale[None, :p]  # u = R dk = M · (scaled dk)
    v = np.linalg.solve(M, u0)  # the scaled step from the prior's mean to the linearisation point
    T = np.linalg.solve(M.T, np.linalg.solve(M.T, S).T)  # M⁻ᵀ S M⁻¹ (symmetric)
    b = np.linalg.solve(M.T, g_s + S @ v)
    q = float(cost - g[p:] @ pinv @ g[p:] + 2 * v @ g_s + v @ S @ v)
    h, W = np.linalg.eigh(0.5 * (T + T.T))
    return EvidenceTerms(np.clip(h, 0.0, None), W.T @ b, max(q, 0.0), max(n_data - k, 1))


@dataclass(frozen=True)
class PriorScale:
    """The multiplier of the setup's prior scales a calibration used, and how it was chosen.

    Attributes:
        value: ``λ`` [-]: the prior on the physical errors was ``λ`` times the setup's (10 mm, 1 deg by default).
        rule: ``"setup"`` (``λ = 1``) or ``"evidence"`` (maximum of the marginal likelihood, this module).
        effective_parameters: γ, the robot directions the data determine at that prior (NaN for ``"setup"``).
        fits: Refits made to choose it (after the first fit, at ``λ = 1``); 0 when it was chosen within the one
            LM run (:class:`EvidenceRule`).
        dof: σ's degrees of freedom by the evidence: data rows less the nuisance's rank and γ (NaN for ``"setup"``).
    """

    value: float = 1.0
    rule: str = "setup"
    effective_parameters: float = math.nan
    fits: int = 0
    dof: float = math.nan


SCALE_RTOL = 0.01
"""λ (and σ) are re-chosen until they change by less than this fraction."""
MAX_FITS = 8
"""At most this many refits."""


def evidence_refit(problem: Problem, prior: Prior, result: CalibrationResult,
                   solve: Callable[[Prior, float, np.ndarray], CalibrationResult], floor: float,
                   sigma_rule: Callable[[CalibrationResult], float] | None = None
                   ) -> tuple[CalibrationResult, float, PriorScale]:
    """MacKay's fixed point of the evidence at the estimate: re-choose λ (and σ), refit warm started, until settled.

    At the MAP of the current ``(λ, σ)``: ``γ = Σ h_i / (h_i + σ²/λ²)``, then ``λ² = |u|² / γ`` and
    ``σ² = |e|² / (n - γ)`` (``u = R (dk - mean)``, ``e`` the data residual), λ within :data:`SCALE_BOUNDS` and
    σ at least ``floor``. The fixed point is a stationary point of the evidence of the problem linearised there;
    evaluated at the nonlinear estimate itself, it never extrapolates the linearisation to a far-away exact fit.

    Args:
        problem: The data's problem (no prior): its normal equations give ``h``.
        prior: The setup's prior on the estimated parameters (``λ = 1``).
        result: The fit at ``λ = 1`` (its σ the start).
        solve: ``solve(prior, sigma, x0)``: the estimator's fit with that prior weighed at σ [m], from ``x0``.
        floor: Least σ [m].
        sigma_rule: σ of a fit by another rule (then only λ follows the evidence); None = σ by the evidence.

    Returns:
        The last fit, its σ [m], and the :class:`PriorScale`.
    """
    p = problem.n_robot
    root = prior.root_matrix
    column_scale = problem.scale(0.010, math.radians(1.0))
    scale, sigma, fits = 1.0, float(result.sigma), 0
    while True:
        x = result.estimate
        cost, H, g = problem.data_normal_equations(x, column_scale)
        u = root @ (x[:p] - prior.mean)
        terms = evidence_terms(H, g, cost, problem.n_data, p, root, column_scale, u)
        gamma = terms.effective_parameters(scale, sigma)
        new_scale = min(max(math.sqrt(float(u @ u) / max(gamma, 1e-12)), SCALE_BOUNDS[0]), SCALE_BOUNDS[1])
        e = np.asarray(result.residuals, dtype=float).ravel()
        new_sigma = max(math.sqrt(float(e @ e) / max(terms.n - gamma, 1.0)), floor) if sigma_rule is None else sigma
        settled = abs(new_scale - scale) <= SCALE_RTOL * scale and abs(new_sigma - sigma) <= SCALE_RTOL * sigma
        if settled or fits >= MAX_FITS:
            break
        scale, sigma = new_scale, new_sigma
        result = solve(prior.scaled(scale), sigma, x)
        fits += 1
        if sigma_rule is not None:
            sigma = max(sigma_rule(result), floor)
    return result, sigma, PriorScale(scale, "evidence", gamma, fits, terms.n - gamma)


class EvidenceRule:
    """MacKay's equations of :func:`evidence_refit` within one run: a :data:`~calib.estimators.lm_normal.Retune`
    of :func:`calib.estimators.lm_normal.normal_lm`.

    Near a minimum of the current ``(λ, σ)`` (and again where the run would stop) the run calls it with the data's
    normal equations there: it re-chooses ``λ`` (within :data:`SCALE_BOUNDS`) and ``σ`` (at least ``floor``) from
    them and returns the problem with the prior re-weighed, or None once both changed by less than
    :data:`SCALE_RTOL`. The run then stops at the MAP of the last ``(λ, σ)``, where the equations give both back to
    that tolerance: the fixed point of :func:`evidence_refit`, without a fit per step. Started at ``λ = 1`` and the
    problem's σ; after the run, :attr:`scale` and :attr:`sigma` are the last values, :meth:`prior_scale` their
    record.

    Args:
        prior: The setup's prior on the estimated parameters (``λ = 1``).
        floor: Least σ [m].
        sigma: The starting σ [m] (the problem's).
        fixed_sigma: Keep σ; only λ follows the evidence.
    """

    def __init__(self, prior: Prior, floor: float, sigma: float, fixed_sigma: bool = False) -> None:
        self.prior, self.floor, self.fixed_sigma = prior, float(floor), fixed_sigma
        self.scale, self.sigma = 1.0, float(sigma)
        self.updates, self.gamma, self.dof = 0, math.nan, math.nan
        self.weight_rtol = 2 * SCALE_RTOL * (1 if fixed_sigma else 2)  # the prior's weight (σ/λ)² when settled

    def __call__(self, problem: Problem, x: np.ndarray, cost: float, H: np.ndarray, g: np.ndarray,
                 column_scale: np.ndarray) -> Problem | None:
        p = problem.n_robot
        root = self.prior.root_matrix
        u = root @ (x[:p] - self.prior.mean)
        terms = evidence_terms(H, g, cost, problem.n_data, p, root, column_scale, u)
        self.gamma = terms.effective_parameters(self.scale, self.sigma)
        self.dof = terms.n - self.gamma
        new_scale = min(max(math.sqrt(float(u @ u) / max(self.gamma, 1e-12)), SCALE_BOUNDS[0]), SCALE_BOUNDS[1])
        new_sigma = self.sigma if self.fixed_sigma else max(math.sqrt(cost / max(terms.n - self.gamma, 1.0)),
                                                            self.floor)
        if abs(new_scale - self.scale) <= SCALE_RTOL * self.scale and \
                abs(new_sigma - self.sigma) <= SCALE_RTOL * self.sigma:
            return None
        if self.updates >= MAX_UPDATES:
            return None
        self.scale, self.sigma, self.updates = new_scale, new_sigma, self.updates + 1
        return Problem(problem.rig, problem.data, self.prior.scaled(new_scale), new_sigma,
                       observation=problem.observation)

    def prior_scale(self) -> PriorScale:
        """The record of the chosen λ (``fits`` 0: no refit)."""
        return PriorScale(self.scale, "evidence", self.gamma, 0, self.dof)


MAX_UPDATES = 50
"""At most this many ``(λ, σ)`` updates within one run of :class:`EvidenceRule`."""


__all__ = ["EvidenceTerms", "evidence_terms", "SCALE_BOUNDS", "PriorScale", "evidence_refit", "EvidenceRule"]
