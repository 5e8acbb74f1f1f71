"""Calibration from several measurement sets at once (laser spots and a tracker, sockets and a plane, ...).

:func:`fit_sets` estimates one vector of robot errors over the union of the sets' parameters
(:class:`calib.measurements.stack.RigStack`) with each set's nuisance, the rows of each set whitened by its
own σ (:class:`calib.measurements.stack.StackedObservation`). The prior is the setup's on the physical errors,
as for one set (:func:`calib.runs.kinds.fit`).

σ per set (variance components). The setup's σ of each set is the start; the fit and the σ then alternate:
``σ_s = sqrt(RSS_s / r_s)``, with ``RSS_s`` the set's residual sum of squares [m²] and ``r_s`` its
*redundancy*, ``n_s - tr(N⁻¹ N_s)``: its rows minus its share of the estimated unknowns, ``N`` the whitened
information of the whole fit (prior included) and ``N_s`` the set's part of it (Förstner's rule: the shares
add up to the rank of ``[dk; nuisance]`` less what the prior decides). Each σ is at least
:data:`calib.runs.kinds.SIGMA_FLOOR` of its setup σ; the iteration stops when every σ changes by less than
:data:`calib.runs.kinds.SIGMA_RTOL`, after at most :data:`calib.runs.kinds.SIGMA_ITERATIONS` fits. With
``fixed_sigma`` each set keeps its setup σ.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calib.analysis.gauge import GaugeSelection, base_prior, select_base, without_gauge
from calib.analysis.outliers import MAD_TO_SIGMA
from calib.estimators import CalibrationResult, Prior
from calib.estimators.problem import Problem
from calib.measurements.kinds import KINDS
from calib.measurements.stack import RigStack, SetsData, StackedObservation
from calib.runs.kinds import (SIGMA_FLOOR, SIGMA_ITERATIONS, SIGMA_RTOL, KindCalibration, KindRunOptions,
                              SigmaEstimate, _solve, refuse_undetermined, refuse_unseen)
from calib.threads import single_threaded


@dataclass(frozen=True)
class SetsCalibration:
    """A calibration from several measurement sets.

    Attributes:
        selection: The gauge and the base set of the stacked data (``selection.rig`` is a RigStack).
        result: The estimator's result over ``[dk; nu_1; nu_2; ...]`` (whitened residuals).
        rig: The RigStack whose selection was estimated (``result.dk``'s layout).
        sigmas: ``{set name: SigmaEstimate}``: the σ each set was weighed with, and how it was obtained.
        observation: The stacked observation at the final σ.
        blind: The directions that move a set's tool point and that no set sees at all, kept at nominal by the
            prior (:func:`calib.runs.kinds.refuse_unseen`).
    """

    selection: GaugeSelection
    result: CalibrationResult
    rig: RigStack
    sigmas: dict[str, SigmaEstimate]
    observation: StackedObservation
    blind: tuple = ()

    @property
    def converged(self) -> bool:
        return self.result.converged

    def set_result(self, name: str) -> CalibrationResult:
        """The result seen from set ``name``: its rig's ``dk``, its nuisance, its block of the covariance and its
        residuals in metres."""
        obs = self.observation
        p = len(self.rig.parameters)
        cols = np.concatenate([obs.columns[name], p + np.arange(len(obs.nuisance))[obs.nuisance_slices[name]]])
        dk, nu = obs.split(self.result.dk, self.result.nuisance_estimate)[name]
        inner = obs.observations[name]
        return replace(self.result, parameters=self.rig.rigs[name].parameters, estimate=np.concatenate([dk, nu]),
                       covariance=self.result.covariance[np.ix_(cols, cols)], sigma=self.sigmas[name].value,
                       residuals=np.asarray(obs.set_residuals(self.result.dk, self.result.nuisance_estimate)[name]),
                       nuisance=inner.nuisance)

    def set_calibration(self, name: str) -> KindCalibration:
        """The fit seen from set ``name`` as one set's calibration: its estimated rig, :meth:`set_result`, its σ."""
        return KindCalibration(self.selection, self.set_result(name), self.sigmas[name].value, self.rig.rigs[name],
                               self.sigmas[name])


def default_selection(stack: RigStack) -> str:
    """The sets' common ``DEFAULT_SELECTION``, or ``"all"`` when they differ (every non-gauge candidate, the prior
    bounding what the stacked data leave redundant)."""
    rules = {getattr(KINDS[kind], "DEFAULT_SELECTION", "base") for kind in stack.kinds.values()}
    return rules.pop() if len(rules) == 1 else "all"


def redundancy(observation: StackedObservation, problem: Problem, x: np.ndarray) -> dict[str, float]:
    """``{set name: r_s}``: each set's rows minus its share ``tr(N⁻¹ N_s)`` of the estimated unknowns.

    Args:
        observation: The stacked observation (whitened rows).
        problem: The problem it belongs to (its prior information is part of ``N``).
        x: (p + k,) the estimate.
    """
    _, J = observation.evaluate(*problem.split(x))
    scale = np.linalg.norm(J, axis=0)
    scale[scale == 0] = 1.0
    A = J / scale
    N = A.T @ A + problem.with_sigma(1.0).prior_information() / np.outer(scale, scale) if problem.prior is not None \
        else A.T @ A
    lam, V = np.linalg.eigh(N)
    keep = lam > 1e-12 * lam[-1]
    N_inv = (V[:, keep] / lam[keep]) @ V[:, keep].T
    out = {}
    for name, rows in observation.rows.items():
        A_s = A[rows]
        out[name] = float((rows.stop - rows.start) - np.sum((A_s @ N_inv) * A_s))
    return out


def _sigmas(observation: StackedObservation, problem: Problem, result: CalibrationResult, loss: str,
            setup: dict[str, float]) -> dict[str, tuple[float, str, float]]:
    """``{set: (σ, source, r_s)}`` from the result's residuals (:func:`redundancy`; MAD for a robust loss)."""
    r = redundancy(observation, problem, result.estimate)
    raw = observation.set_residuals(result.dk, result.nuisance_estimate)
    out = {}
    for name, e in raw.items():
        if r[name] <= 0:
            out[name] = (setup[name], "setup (no degrees of freedom)", r[name])
            continue
        value = float(np.sqrt(np.sum(e**2) / r[name])) if loss == "linear" else float(MAD_TO_SIGMA * np.median(np.abs(e)))
        floor = SIGMA_FLOOR * setup[name]
        out[name] = (value, "estimated", r[name]) if value > floor else (floor, "floor", r[name])
    return out


@single_threaded
def fit_sets(stack: RigStack, data: SetsData, options: KindRunOptions = KindRunOptions()) -> SetsCalibration:
    """Fix the gauge of the stacked data, choose the base set, and estimate it with every set's nuisance.

    See the module docstring for the per-set σ. ``options.sigma`` (one σ for every set) is refused: each set
    states its own in the setup; ``options.fixed_sigma`` keeps them.

    The rank rule of one set runs on the stack before the fit (:func:`calib.runs.kinds.refuse_unseen`): a direction
    that the stacked data cannot see but that moves some set's tool point is refused.

    Raises:
        ValueError: ``options.sigma`` is given.
        IdentifiabilityError: a custom selection the stacked sets cannot determine, or a direction they cannot see.
    """
    if options.sigma is not None:
        raise ValueError("several measurement sets take each set's own sigma from the setup, not one sigma")
    selection = select_base(stack, data)
    if stack.preset == "custom":
        refuse_undetermined(stack, selection)
    blind = refuse_unseen(stack, data)
    rule = options.selection or default_selection(stack)
    base = selection.rig if rule == "base" else without_gauge(stack)
    prior = None
    if options.use_prior:
        prior = base_prior(selection) if rule == "base" else Prior.from_spec(base)
    observation = base.observe(data)
    setup = dict(observation.sigmas)
    fixed = options.fixed_sigma or options.method == "online-ekf"
    current = {name: (value, "setup", 0.0) for name, value in setup.items()}
    x, fits = None, 0
    while True:
        problem = Problem(base, data, prior=prior, sigma=1.0 if prior is not None else None, observation=observation)
        result = _solve(base, data, observation, prior, 1.0, options, x)
        fits += 1
        if fixed:
            r = redundancy(observation, problem, result.estimate)
            current = {name: (setup[name], "setup", r[name]) for name in setup}
            break
        new = _sigmas(observation, problem, result, options.loss, setup)
        settled = all(abs(new[n][0] - observation.sigmas[n]) <= SIGMA_RTOL * observation.sigmas[n] for n in new)
        current = new
        if settled or fits >= SIGMA_ITERATIONS:
            break
        observation = observation.with_sigmas({n: v[0] for n, v in new.items()})
        x = result.estimate
    sigmas = {name: SigmaEstimate(float(observation.sigmas[name]), source, float(setup[name]), fits,
                                  int(round(dof))) for name, (_, source, dof) in current.items()}
    return SetsCalibration(selection, result, base, sigmas, observation, blind)


__all__ = ["SetsCalibration", "default_selection", "fit_sets", "redundancy"]
