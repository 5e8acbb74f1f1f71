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
see (``h_i = 0``: redundant candidates) do not enter. :func:`calib.runs.fit.fit_stack` iterates those equations
(for several measurement sets, each set's σ over its redundancy), each time at the nonlinear estimate refitted at
the new ``(λ, σ)``; for one set with the linear loss, :class:`EvidenceRule` iterates them within one run of
:func:`calib.estimators.lm_normal.normal_lm`, from the run's own normal equations. It does not maximise the
linearised evidence
globally: where the linear model fits the data exactly far from the estimate (a Z1 on one known table: the
point's height is linear in the link lengths, and a length along the plane's normal is one of them), that
maximum is at ``σ → 0`` and a huge λ, which the nonlinear problem does not support.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.model.prior import Prior
from .problem import Problem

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
        effective_parameters: γ, the robot directions the data determine at that prior (NaN without a prior).
        fits: Refits made after the first fit, to settle λ and every set's σ (:mod:`calib.runs.fit`); 0 when
            they were settled within the one LM run (:class:`EvidenceRule`).
        dof: The sets' redundancies added up: data rows less the nuisance's rank and γ (NaN without a prior).
    """

    value: float = 1.0
    rule: str = "setup"
    effective_parameters: float = math.nan
    fits: int = 0
    dof: float = math.nan


class EvidenceRule:
    """MacKay's equations within one run: a :data:`~calib.estimators.lm_normal.Retune` of
    :func:`calib.estimators.lm_normal.normal_lm` for one measurement set.

    Near a minimum of the current ``(λ, σ)`` (and again where the run would stop) the run calls it with the data's
    normal equations there: it re-chooses ``λ`` (within :data:`SCALE_BOUNDS`) and ``σ`` (at least ``floor``) from
    them, ``γ = Σ h_i / (h_i + σ²/λ²)``, ``λ² = |u|² / γ``, ``σ² = |e|² / (n - γ)``, and returns the problem with the
    prior re-weighed, or None once both changed by less than ``rtol``. The run then stops at the MAP of the last
    ``(λ, σ)``, where the equations give both back to that tolerance: the fixed point that refitting at each new
    ``(λ, σ)`` reaches (:func:`calib.runs.fit.fit_stack`), without a fit per step. Started at ``λ = 1`` and the
    problem's σ; after the run, :attr:`scale`, :attr:`sigma`, :attr:`gamma` and :attr:`dof` (``n - γ``, the
    rows less the nuisance's rank and γ: the set's redundancy) are the last values.

    Args:
        prior: The setup's prior on the estimated parameters (``λ = 1``).
        floor: Least σ [m].
        sigma: The starting σ [m] (the problem's).
        fixed_sigma: Keep σ; only λ follows the evidence.
        fixed_scale: Keep ``λ = 1``; only σ follows (over the redundancy ``n - γ``).
        rtol: λ and σ have settled when they change by less than this fraction.
    """

    def __init__(self, prior: Prior, floor: float, sigma: float, fixed_sigma: bool = False,
                 fixed_scale: bool = False, rtol: float = 0.01) -> None:
        self.prior, self.floor, self.fixed_sigma, self.fixed_scale = prior, float(floor), fixed_sigma, fixed_scale
        self.scale, self.sigma, self.rtol = 1.0, float(sigma), float(rtol)
        self.updates, self.gamma, self.dof, self.u2 = 0, math.nan, math.nan, math.nan

    def __call__(self, problem: Problem, x: np.ndarray, cost: float, H: np.ndarray, g: np.ndarray,
                 column_scale: np.ndarray) -> Problem | None:
        p = problem.n_robot
        root = self.prior.root_matrix
        u = root @ (x[:p] - self.prior.mean)
        terms = evidence_terms(H, g, cost, problem.n_data, p, root, column_scale, u)
        self.gamma = terms.effective_parameters(self.scale, self.sigma)
        self.dof, self.u2 = terms.n - self.gamma, float(u @ u)
        new_scale = self.scale if self.fixed_scale else \
            min(max(math.sqrt(self.u2 / max(self.gamma, 1e-12)), SCALE_BOUNDS[0]), SCALE_BOUNDS[1])
        new_sigma = self.sigma if self.fixed_sigma else max(math.sqrt(cost / max(self.dof, 1.0)), self.floor)
        if abs(new_scale - self.scale) <= self.rtol * self.scale and \
                abs(new_sigma - self.sigma) <= self.rtol * self.sigma:
            return None
        if self.updates >= MAX_UPDATES:
            return None
        self.scale, self.sigma, self.updates = new_scale, new_sigma, self.updates + 1
        return Problem(problem.rig, problem.data, self.prior.scaled(new_scale), new_sigma,
                       observation=problem.observation)


MAX_UPDATES = 50
"""At most this many ``(λ, σ)`` updates within one run of :class:`EvidenceRule`."""


__all__ = ["EvidenceTerms", "evidence_terms", "SCALE_BOUNDS", "PriorScale", "EvidenceRule"]
