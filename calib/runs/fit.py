"""The fit of a calibration from one measurement set or several: one problem, one rule for σ and the prior's scale.

A calibration is over a :class:`~calib.measurements.stack.RigStack` and one data set per set
(:class:`~calib.measurements.stack.SetsData`); a single ``[measurement]`` is a stack of one set.
:func:`fit_stack` fixes the gauge of the stacked data, keeps a base set (or every non-gauge candidate), and
estimates ``x = [dk; nu_1; ...; nu_S]``: one vector of robot errors and each set's nuisance, each set's rows
weighed by its own σ_s, with the setup's prior on the physical errors scaled by one multiplier λ
(:class:`Calibration`; :meth:`Calibration.of` is a set's view, :class:`SetFit`).

**σ and λ, one rule for any number of sets.** At the estimate, in the prior's units and with every set's nuisance
projected out, the data's information on the robot errors has eigenvalues ``h_i`` (rows in units of the
reference σ, the first set's); direction ``i`` is determined by the data to ``γ_i = h_i / (h_i + σ_ref²/λ²)``,
and set ``s`` takes the part of it that its own information has (``γ_s = Σ_i γ_i t_si / Σ_u t_ui``, ``t_si`` the
set's information along direction ``i``). Then

    σ_s² = |e_s|² / r_s,    r_s = n_s − k_s − γ_s,        λ² = |u|² / γ,    γ = Σ_i γ_i,

with ``e_s`` the set's data residual [m], ``n_s`` its rows, ``k_s`` the rank of its nuisance, ``r_s`` its
*redundancy* (its rows less its share of the directions the data determine) and ``u`` the estimated robot errors
in units of the setup's prior. For one set these are MacKay's fixed point of the evidence
(:mod:`calib.estimators.evidence`); for several, Förstner's variance components with the prior included. A robust
loss takes ``σ_s`` from the set's inliers (:func:`calib.analysis.outliers.inlier_sigma`, ``n_s − r_s``
parameters). λ follows the data with ``[prior] scale = "evidence"`` (the default) and stays 1 with ``"setup"``.
Without a prior there is no λ and the directions the data see count whole (``γ_i`` 1 for the rank rule's
``rank`` directions). Each σ_s is at least :data:`SIGMA_FLOOR` of its setup σ; a set with ``r_s < 1`` keeps its
σ.

**How it is reached.** The start is the fit at λ = 1 with every set's setup σ times one common factor from the
data: with the linear loss and ``lm``, re-estimated within the one damped run
(:func:`calib.estimators.lm_normal.normal_lm`, ``noise``: ``sqrt(cost / (rows − rank − nuisance))``, the rows in
units of the first set's σ); otherwise the fit at the setup's σ. Then the rule above is evaluated at the estimate,
and the fit repeated warm started at the new σ_s and λ, until every one changes by less than
:data:`SIGMA_RTOL` (at most :data:`EVIDENCE_FITS` refits).

``sigma`` (one σ for every set), ``fixed_sigma`` and the online EKF keep the σ they are given (the online EKF
the setup's: it takes the poses one at a time and cannot see the residuals of poses to come, so it keeps the setup's
prior too).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np

from calib.analysis.gauge import GaugeSelection, UnseenDirection, base_prior, select_base, without_gauge
from calib.analysis.identifiability import AnalysisOptions, check_identifiable
from calib.analysis.outliers import THRESHOLD, inlier_sigma
from calib.analysis.rank_rule import refuse_moved_unseen, refuse_undetermined, refuse_unseen
from calib.errors import IdentifiabilityError, InputError
from calib.estimators import CalibrationResult, EKFOptions, GaussNewtonOptions, LMOptions, Prior, check_method
from calib.estimators.ekf import ekf
from calib.estimators.evidence import SCALE_BOUNDS, EvidenceRule, PriorScale
from calib.estimators.lm import levenberg_marquardt
from calib.estimators.lm_normal import NormalLMOptions, normal_lm
from calib.estimators.lse import gauss_newton
from calib.estimators.online import online_ekf_rows
from calib.estimators.problem import Problem
from calib.measurements.kinds import KINDS, kind_of
from calib.measurements.stack import RigStack, SetsData, StackedObservation
from calib.model.rig import Rig
from calib.model.setup_file import PRIOR_SCALES
from calib.threads import single_threaded

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class KindRunOptions:
    """Options of :func:`calib.runs.run.calibrate` (and :func:`fit_stack`).

    Attributes:
        loss: ``linear``, ``huber``, ``soft_l1`` or ``cauchy``.
        use_prior: Add the setup's weak Gaussian prior on the physical robot errors (default on: it bounds the
            gauge's near-null directions).
        sigma: Noise per coordinate [m] of every set, kept fixed; None = each set's setup σ as the start of the
            estimate (or kept fixed with ``fixed_sigma``).
        fixed_sigma: Keep each set's setup σ instead of estimating it from the residuals.
        method: ``lm`` (damped least squares), ``lse`` (Gauss-Newton), ``ekf`` (the paper's batch-iterated EKF)
            or ``online-ekf`` (one pose at a time), all over ``[dk; nuisance]`` with the gauge fixed; the first
            three reach the same MAP estimate (prior rows included), the online EKF reaches it pose by pose (each
            update relinearises the poses already in) and weighs every pose with the setup's σ and the setup's
            prior (it cannot see the residuals of poses to come).
        online_passes: With ``online-ekf``: Gauss-Newton steps of the full MAP cost after the last pose, less one
            (:func:`calib.estimators.online.online_ekf_rows`); 1 = the online estimate.
        outlier_threshold: Poses whose residual distance exceeds this many σ are listed.
        selection: ``"base"`` (the gauge fixed and a base set of the rest, :mod:`calib.analysis.gauge`) or
            ``"all"`` (the gauge fixed, every other candidate estimated: the damped solver handles the
            redundant directions, and the fit is exact where a base set of the Rx·Ry·Rz convention is only
            first-order exact, see docs/real-data.md). None: the kinds' ``DEFAULT_SELECTION`` (``"all"`` when
            the sets' kinds differ).
        test_fraction: Without a held-out set, hold out about this fraction of the poses (seeded; the kind's
            rule, :func:`calib.measurements.kinds.held_out_indices`: sockets hold out whole placements), in [0, 1).
        seed: Seed of that split.
        reject: Iterative outlier rejection (:func:`calib.runs.run.fit_rejecting`): fit, drop the poses with an
            item (a spot, a marker, a pose) beyond ``outlier_threshold`` σ, refit, until the kept poses stop changing.
        rejection_rounds: At most this many fits with ``reject``.
        prior_scale: ``"setup"`` (the setup's prior as it is) or ``"evidence"``: one multiplier λ of the setup's
            physical prior scales chosen from the data (the module docstring; not with the online EKF, which
            cannot see the poses to come). None: the setup's ``[prior] scale``.
    """

    loss: str = "linear"
    use_prior: bool = True
    sigma: float | None = None
    fixed_sigma: bool = False
    method: str = "lm"
    online_passes: int = 1
    outlier_threshold: float = THRESHOLD
    selection: str | None = None
    test_fraction: float = 0.0
    seed: int = 0
    reject: bool = False
    rejection_rounds: int = 10
    prior_scale: str | None = None

    def __post_init__(self) -> None:
        LMOptions(loss=self.loss)  # raises on an unknown loss
        if not 0.0 <= self.test_fraction < 1.0:
            raise InputError(f"test_fraction must be in [0, 1), not {self.test_fraction}.", key="test_fraction")
        if self.selection not in (None, "base", "all"):
            raise InputError(f"selection must be 'base' or 'all', not {self.selection!r}.", key="selection")
        if self.sigma is not None and not self.sigma > 0:
            raise InputError(f"sigma must be a positive number of metres, not {self.sigma!r}.", key="sigma")
        check_method(self.method)
        if self.prior_scale not in (None, *PRIOR_SCALES):
            raise InputError(f"prior_scale must be one of {', '.join(PRIOR_SCALES)}, not {self.prior_scale!r}.",
                             key="prior_scale")
        if self.loss != "linear" and self.method != "lm":
            raise InputError(f"loss {self.loss!r} goes with method 'lm', not {self.method!r}.", key="loss",
                             hint="Use --method lm with a robust loss, or --loss linear.")


SIGMA_FLOOR = 1e-3
"""An estimated σ is at least this fraction of its setup σ (noise-free data: the prior then weighs
(1e-3)² = 1e-6 of its weight at the setup's σ, and pulls nothing measurable)."""
SIGMA_RTOL = 0.01
"""σ (every set's) and λ are re-estimated until they change by less than this fraction
(:data:`calib.estimators.lm_normal.SIGMA_RTOL` within the linear loss's first run)."""
SIGMA_ITERATIONS = 8
"""At most this many fits to settle σ at the setup's prior before the rule (a robust loss, lse, ekf)."""
EVIDENCE_FITS = 8
"""At most this many refits of the rule (σ per set and λ)."""
GAUSS_NEWTON = GaussNewtonOptions(tol=1e-13, cost_tol=1e-15, max_iterations=200)
"""Gauss-Newton's stopping rule here: the step below 1e-13 (m, rad), or the cost settled to 1e-15."""
EKF = EKFOptions(tol=1e-13, cost_tol=1e-15, max_iterations=2000)
"""The batch EKF here: ``R = σ² I`` (set per fit: the rows are in metres of noise σ), the paper's ``P0 = Q =
1e-4 I`` (1 cm, 0.57 deg: the prior's scale), so that a step is about Gauss-Newton's where the data decide and
half of it where only the prior does; the fixed point, the MAP estimate, does not depend on them."""
WARM_START = NormalLMOptions(tau=1e-12)
"""The damping of the fits after the first (σ re-estimated: the previous estimate is near the minimum)."""
ONLINE_SOURCE = "setup (online EKF)"
"""The σ source of the online EKF: the setup's σ and prior, kept (pose by pose, it cannot see the poses to come)."""


@dataclass(frozen=True)
class SigmaEstimate:
    """The σ a set was weighed with, and how it was obtained.

    Attributes:
        value: σ per residual coordinate [m]: weighs the set's rows against the other sets' and the prior, and
            scales the covariance.
        source: ``"evidence"`` (the module's rule, λ chosen from the data too), ``"estimated"`` (the same rule at the
            setup's prior, or from the inliers with a robust loss), ``"floor"`` (the estimate fell to
            :data:`SIGMA_FLOOR` of the setup's σ: the set is fitted to its noise floor), ``"setup"`` (the setup's,
            kept fixed), ``"given"`` (an explicit option), ``"setup (online EKF)"`` or
            ``"setup (no degrees of freedom)"`` (the set's redundancy is below 1).
        setup: The setup's σ, the instrument's noise and the start of the estimate [m].
        iterations: Values of σ used: fits made, plus the σ updates within the first one.
        dof: The set's redundancy ``r_s``, rounded: its rows less its nuisance's rank and its share of the
            directions the data determine.
    """

    value: float
    source: str
    setup: float
    iterations: int
    dof: int


@dataclass(frozen=True)
class Calibration:
    """The fit of every measurement set at once (one set: a stack of one).

    Attributes:
        selection: The gauge and the base set of the stacked data (``selection.rig`` is a RigStack).
        result: The estimator's result over ``[dk; nu_1; nu_2; ...]``, its residuals the stacked rows in units of
            ``observation.sigma`` (the first set's σ; for one set, its rows in metres).
        rig: The RigStack whose selection was estimated (``result.dk``'s layout).
        sigmas: ``{set name: SigmaEstimate}``: the σ each set was weighed with, and how it was obtained.
        observation: The stacked observation at the final σ.
        prior_scale: The multiplier λ of the setup's prior scales used, and its rule.
        blind: The directions that move a set's tool point and that no set sees at all, kept at nominal by the
            prior (:func:`refuse_unseen`).
        rule: What was estimated: ``"base"`` (a base set) or ``"all"`` (every non-gauge candidate).
        first_order: The σ of each set the base set's fit reached, when it fitted the data only to first order and
            every candidate was estimated instead (:func:`fit_stack`); empty otherwise.
    """

    selection: GaugeSelection
    result: CalibrationResult
    rig: RigStack
    sigmas: dict[str, SigmaEstimate]
    observation: StackedObservation
    prior_scale: PriorScale = PriorScale()
    blind: tuple[UnseenDirection, ...] = ()
    rule: str = "base"
    first_order: dict[str, float] = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        """The estimator's stopping rule was met."""
        return self.result.converged

    @property
    def names(self) -> tuple[str, ...]:
        return self.rig.names

    def set_result(self, name: str) -> CalibrationResult:
        """The result seen from set ``name``: its rig's ``dk``, its nuisance, its block of the covariance, its σ and
        its residuals in metres in its kind's shape."""
        obs = self.observation
        p = len(self.rig.parameters)
        k = obs.nuisance_slices[name]
        cols = np.concatenate([obs.columns[name], p + np.arange(k.start, k.stop)])
        dk, nu = obs.split(self.result.dk, self.result.nuisance_estimate)[name]
        return replace(self.result, parameters=self.rig.rigs[name].parameters, estimate=np.concatenate([dk, nu]),
                       covariance=self.result.covariance[np.ix_(cols, cols)], sigma=self.sigmas[name].value,
                       residuals=obs.set_data_residuals(self.result.residuals)[name],
                       nuisance=obs.observations[name].nuisance)

    def of(self, name: str) -> "SetFit":
        """Set ``name``'s view of the fit."""
        return SetFit(name, self, self.rig.rigs[name], self.set_result(name))


@dataclass(frozen=True)
class SetFit:
    """One set's view of a :class:`Calibration`: its rig and its part of the result.

    Attributes:
        name: The set's name.
        calibration: The fit of every set.
        rig: The set's rig of the estimated selection (``result.dk``'s layout).
        result: :meth:`Calibration.set_result`.
    """

    name: str
    calibration: Calibration
    rig: Rig
    result: CalibrationResult

    sigma_estimate = property(lambda self: self.calibration.sigmas[self.name], doc="The set's SigmaEstimate.")
    sigma = property(lambda self: self.sigma_estimate.value, doc="The set's σ per coordinate [m].")
    selection = property(lambda self: self.calibration.selection, doc="The fit's gauge and base set.")
    prior_scale = property(lambda self: self.calibration.prior_scale, doc="The fit's prior scale λ.")
    blind = property(lambda self: self.calibration.blind, doc="The directions no set sees at all.")

    @property
    def converged(self) -> bool:
        return self.calibration.converged


def default_selection(stack: RigStack) -> str:
    """The sets' common ``DEFAULT_SELECTION``, or ``"all"`` when they differ (every non-gauge candidate, the prior
    bounding what the stacked data leave redundant)."""
    rules = {getattr(KINDS[kind], "DEFAULT_SELECTION", "base") for kind in stack.kinds.values()}
    return rules.pop() if len(rules) == 1 else "all"


def _solve(rig: RigStack, data: SetsData, observation: StackedObservation, prior: Prior | None,
           options: KindRunOptions, x0: np.ndarray | None = None) -> CalibrationResult:
    """One fit by ``options.method``, every set's rows weighed by its σ (the observation's), the prior's rows in
    units of the observation's reference σ."""
    sigma = observation.sigma
    problem = Problem(rig, data, prior=prior, sigma=sigma if prior is not None else None, observation=observation)
    if options.method == "online-ekf":
        return online_ekf_rows(problem, prior if prior is not None else Prior.from_spec(rig), sigma,
                               passes=options.online_passes)
    if options.method == "lse":
        return gauss_newton(problem, GAUSS_NEWTON, sigma=sigma, dk0=x0)
    if options.method == "ekf":
        return ekf(problem, replace(EKF, r=sigma**2), sigma=sigma, dk0=x0)
    if options.loss == "linear":  # a warm start (σ re-estimated) is near the minimum: start almost undamped
        return normal_lm(problem, NormalLMOptions() if x0 is None else WARM_START, sigma=sigma, x0=x0)
    return levenberg_marquardt(problem, LMOptions(loss=options.loss), sigma=sigma, dk0=x0)


def _rescaled(result: CalibrationResult, sigma: float) -> CalibrationResult:
    """The result with its covariance for ``sigma`` instead of its own σ."""
    factor = (sigma / result.sigma) ** 2 if result.sigma > 0 else 1.0
    return replace(result, covariance=result.covariance * factor, sigma=float(sigma), sigma_estimated=True)


@dataclass(frozen=True)
class Shares:
    """The rule's terms at an estimate (module docstring).

    Attributes:
        redundancy: ``{set name: r_s}`` [-].
        gamma: γ, the robot directions the data determine [-].
        u2: ``|u|²``, the robot errors in the setup prior's units, squared [-] (0 without a prior).
    """

    redundancy: dict[str, float]
    gamma: float
    u2: float


def shares(observation: StackedObservation, problem: Problem, x: np.ndarray, prior: Prior | None, scale: float,
           rank: int) -> Shares:
    """Each set's redundancy and γ at ``x`` (p + k,), the prior at ``scale`` times the setup's (None: no prior, the
    data's top ``rank`` directions counted whole).

    In the prior's units (``u = R dk``, ``R`` the setup prior's root; without a prior, 10 mm / 1 deg), each set's
    information on the robot errors with its own nuisance projected out is ``T_s``; ``T = Σ T_s = W diag(h) Wᵀ``.
    Direction ``i`` counts ``γ_i = h_i / (h_i + σ_ref² / scale²)`` and set ``s`` takes ``γ_i (Wᵀ T_s W)_ii / h_i``
    of it (the parts add up to ``γ_i``; one set takes it whole).
    """
    p = problem.n_robot
    column = problem.scale(0.010, math.radians(1.0))
    dk, nu = problem.split(x)
    blocks = observation.set_normal_equations(dk, nu, column)
    if prior is not None:
        M = prior.root_matrix * column[None, :p]  # u = R dk = M · (scaled dk)
    else:
        M = np.eye(p)
    projected, ranks = {}, {}
    for name, (_, H, _) in blocks.items():
        k = observation.nuisance_slices[name]
        n_idx = p + np.arange(k.start, k.stop)
        S = H[:p, :p]
        ranks[name] = 0
        if len(n_idx):
            H_nn = H[np.ix_(n_idx, n_idx)]
            w, V = np.linalg.eigh(H_nn)
            keep = w > 1e-12 * max(float(w.max()), 1e-300)
            pinv = (V[:, keep] / w[keep]) @ V[:, keep].T
            H_rn = H[:p, n_idx]
            S = S - H_rn @ pinv @ H_rn.T
            ranks[name] = int(keep.sum())
        projected[name] = np.linalg.solve(M.T, np.linalg.solve(M.T, S).T)  # M⁻ᵀ S M⁻¹
    T = sum(projected.values())
    h, W = np.linalg.eigh(0.5 * (T + T.T))
    h = np.clip(h, 0.0, None)
    if prior is not None:
        gamma_i = h / (h + observation.sigma**2 / scale**2)
    else:
        gamma_i = np.zeros_like(h)
        if rank > 0:
            gamma_i[np.argsort(-h, kind="stable")[:rank]] = 1.0
    names = list(blocks)
    if len(names) == 1:
        parts = {names[0]: np.ones_like(h)}
    else:
        diag = {name: np.einsum("ij,jk,ki->i", W.T, projected[name], W) for name in names}
        total = sum(diag.values())
        parts = {name: np.divide(diag[name], total, out=np.zeros_like(h), where=total > 0) for name in names}
    redundancy = {name: observation.observations[name].n_data - ranks[name] - float(np.sum(gamma_i * parts[name]))
                  for name in names}
    u = prior.root_matrix @ (dk - prior.mean) if prior is not None else np.zeros(0)
    return Shares(redundancy, float(np.sum(gamma_i)), float(u @ u))


def _sigma_rule(e: np.ndarray, r: float, loss: str) -> float:
    """σ [m] of a set's data residual ``e`` (its kind's shape) over its redundancy ``r``: ``sqrt(|e|² / r)``; a robust
    loss, the same over its inliers (:func:`calib.analysis.outliers.inlier_sigma`, ``e.size - r`` parameters)."""
    e = np.asarray(e, dtype=float)
    if loss == "linear":
        flat = e.ravel()
        return math.sqrt(float(flat @ flat) / r)
    items = e if e.ndim == 3 else e.reshape(len(e), 1, -1)
    return inlier_sigma(items, n_parameters=e.size - r)


def _check_full_rank(stack: RigStack, data: SetsData, options: KindRunOptions) -> None:
    """A kind whose selection must be seen whole (``FULL_RANK``: laser spots) is checked by its own rank rule
    (:func:`calib.analysis.identifiability.check_identifiable`) when it is the only set; beside other sets the
    stacked rank rule (:func:`refuse_unseen`) decides."""
    if len(stack.rigs) != 1:
        return
    name, rig = next(iter(stack.rigs.items()))
    if getattr(kind_of(rig), "FULL_RANK", False):
        check_identifiable(rig, data.sets[name], AnalysisOptions(noise_sigma=options.sigma))


FIRST_ORDER_RATIO = 1.5
"""A base set's fit is suspected of fitting only to first order when a set's estimated σ exceeds this multiple of
its setup's σ (the instrument's noise; noise-free sockets on the UR10 gave 2.6-2.8 times, on TIAGo Pro 6.7 times;
MUKCa's real data 0.6 times). Below it, a first-order misfit is smaller than the noise."""
FIRST_ORDER_GAIN = 0.5
"""... and every candidate's fit replaces it when it brings every such set's σ below this fraction of the base
set's."""


@single_threaded
def fit_stack(stack: RigStack, data: SetsData, options: KindRunOptions = KindRunOptions()) -> Calibration:
    """Fix the gauge of the stacked data, choose the base set, and estimate it with every set's nuisance.

    The prior is the setup's on the physical errors: on every non-gauge candidate (``selection = "all"``) or its
    marginal on the base set (:func:`calib.analysis.gauge.base_prior`), scaled by λ. σ per set and λ follow the
    module docstring's rule. The rank rules run before the fit (:func:`refuse_undetermined`,
    :func:`refuse_unseen`).

    A base set is chosen at the nominal robot, where its columns span the others': with errors of the prior's size
    the dependence is exact only to first order, and the base set may not fit what every candidate fits (1.7 mm
    per residual row on noise-free sockets of TIAGo Pro's arm). So when the selection is the kinds' default
    (``options.selection`` None) and a set's estimated σ exceeds :data:`FIRST_ORDER_RATIO` times its setup's, every
    non-gauge candidate is estimated too, and that fit is kept (with a warning, and ``first_order`` the base set's
    σ) when it brings every such set's σ below :data:`FIRST_ORDER_GAIN` of the base set's; otherwise the misfit is
    the robot's (unmodelled errors) and the base set's fit is kept.

    The linear loss uses Levenberg-Marquardt on the normal equations (:mod:`calib.estimators.lm_normal`, each
    set's own structure kept); a robust loss uses scipy's ``trf`` (:func:`calib.estimators.lm.levenberg_marquardt`),
    the prior's rows kept out of the loss.

    Raises:
        IdentifiabilityError: a custom selection the data cannot determine, or a direction they cannot see.
    """
    rule = options.selection or default_selection(stack)
    checked = _checked(stack, data, options)
    cal = _fit_stack(stack, data, options, rule, *checked)
    if options.selection is not None or rule != "base":
        return cal
    high = {n: s.value for n, s in cal.sigmas.items()
            if s.source in ("evidence", "estimated") and s.value > FIRST_ORDER_RATIO * s.setup}
    if not high:
        return cal
    every = _fit_stack(stack, data, options, "all", *checked)
    if any(every.sigmas[n].value > FIRST_ORDER_GAIN * value for n, value in high.items()):
        return cal
    for n, value in high.items():
        log.warning(f"measurement set {n}: the base set fits these data only to first order (σ {value * 1e3:.4g} mm, "
                    f"{value / cal.sigmas[n].setup:.1f} times the setup's {cal.sigmas[n].setup * 1e3:.4g} mm): every "
                    f"non-gauge candidate was estimated instead (σ {every.sigmas[n].value * 1e3:.4g} mm). The "
                    "individual values of redundant parameters are then arbitrary, their combinations determined; "
                    "--selection base keeps the base set.")
    return replace(every, first_order=high)


def _checked(stack: RigStack, data: SetsData, options: KindRunOptions
             ) -> tuple[float, GaugeSelection, tuple[UnseenDirection, ...]]:
    """What every selection rule's fit starts from, computed (and warned of) once: the first set's setup σ [m], the
    gauge and base set, and the directions no set sees; after the rank rules' refusals."""
    _check_full_rank(stack, data, options)
    start = stack.observe(data)
    reference = start.sigmas[stack.names[0]]
    candidates = Problem(stack, data, observation=start.with_sigmas(start.sigmas, reference))
    selection = select_base(stack, data, problem=candidates)
    if stack.preset == "custom":
        refuse_undetermined(stack, selection)
    return reference, selection, refuse_unseen(stack, data, candidates)


def _fit_stack(stack: RigStack, data: SetsData, options: KindRunOptions, rule: str, reference: float,
               selection: GaugeSelection, blind: tuple[UnseenDirection, ...]) -> Calibration:
    """:func:`fit_stack` with the selection ``rule`` (``"base"`` or ``"all"``), from :func:`_checked`'s results."""
    names = stack.names
    first = names[0]
    base = selection.rig if rule == "base" else without_gauge(stack)
    prior = None
    if options.use_prior:
        prior = base_prior(selection) if rule == "base" else Prior.from_spec(base)
    observation = base.observe(data, reference=reference)
    setup = dict(observation.sigmas)
    online = options.method == "online-ekf"
    given = options.sigma is not None
    fixed = given or options.fixed_sigma or online
    evidence = (options.prior_scale or stack.setup.prior.scale) == "evidence" and prior is not None and not online
    dof = observation.n_data - selection.rank - len(observation.nuisance)
    if (len(names) == 1 and prior is not None and not online and options.loss == "linear"
            and options.method == "lm" and (evidence or not fixed) and (dof > 0 or fixed)):
        return replace(_fit_within_one_run(stack, data, selection, base, observation, prior, options, evidence, blind),
                       rule=rule)

    # the start: the fit at λ = 1, the setup's σ (times one common factor from the data with the linear lm)
    iterations = 1
    if fixed or dof <= 0:
        sigmas = {n: float(options.sigma) for n in names} if given else setup
        observation = observation.with_sigmas(sigmas, sigmas[first])
        result = _solve(base, data, observation, prior, options)
    elif options.loss == "linear" and options.method == "lm":
        floor = SIGMA_FLOOR * reference
        problem = Problem(base, data, prior=prior, sigma=reference if prior is not None else None,
                          observation=observation)
        result = normal_lm(problem, sigma=None if prior is None else reference,
                           noise=lambda cost: max(floor, float(np.sqrt(cost / dof))))
        iterations += int(result.extra.get("sigma_updates", 0))
        if prior is not None:  # the common factor σ_ref(end) / σ_ref(setup) of every set's σ
            common = float(result.sigma)
            observation = observation.with_sigmas({n: common * (setup[n] / reference) for n in names}, common)
    else:
        result = _solve(base, data, observation, prior, options)

    # the rule: σ per set over its redundancy, λ from the data, refitted warm started until settled
    scale, fits = 1.0, 0
    floors = {n: SIGMA_FLOOR * setup[n] for n in names}
    while True:
        terms = shares(observation, Problem(base, data, observation=observation), result.estimate, prior, scale,
                       selection.rank)
        new_scale = scale
        if evidence:
            new_scale = min(max(math.sqrt(terms.u2 / max(terms.gamma, 1e-12)), SCALE_BOUNDS[0]), SCALE_BOUNDS[1])
        new = dict(observation.sigmas)
        if not fixed:
            residuals = observation.set_noise_residuals(result.residuals)
            for n in names:
                if terms.redundancy[n] >= 1.0:
                    new[n] = max(_sigma_rule(residuals[n], terms.redundancy[n], options.loss), floors[n])
        now = observation.sigmas
        if prior is None:  # only the ratios weigh: σ_s / σ_first
            moved = any(abs(new[n] / new[first] - now[n] / now[first]) > SIGMA_RTOL * now[n] / now[first]
                        for n in names)
        else:
            moved = abs(new_scale - scale) > SIGMA_RTOL * scale or \
                any(abs(new[n] - now[n]) > SIGMA_RTOL * now[n] for n in names)
        if not moved or fits >= EVIDENCE_FITS:
            break
        scale = new_scale
        observation = observation.with_sigmas(new, new[first])
        result = _solve(base, data, observation, None if prior is None else prior.scaled(scale), options,
                        result.estimate)
        fits += 1
    final = dict(observation.sigmas)
    if prior is None and not fixed:  # σ weighed only the sets against each other: the estimate scales the covariance
        final = new
        result = _rescaled(result, new[first] / observation.sigmas[first] * observation.sigma)
    sigmas = {n: SigmaEstimate(float(final[n]), _source(n, final[n], floors[n], terms, options, evidence),
                               float(setup[n]), iterations + fits, int(round(terms.redundancy[n]))) for n in names}
    prior_scale = PriorScale() if prior is None else PriorScale(
        scale, "evidence" if evidence else "setup", terms.gamma, fits, sum(terms.redundancy.values()))
    return Calibration(selection, result, base, sigmas, observation, prior_scale, blind, rule)


def _fit_within_one_run(stack: RigStack, data: SetsData, selection: GaugeSelection, base: RigStack,
                        observation: StackedObservation, prior: Prior, options: KindRunOptions, evidence: bool,
                        blind: tuple[UnseenDirection, ...]) -> Calibration:
    """The rule of one set with the linear loss's LM, settled within the one run: λ and σ re-chosen from the run's
    own normal equations near each minimum (:class:`calib.estimators.evidence.EvidenceRule`, lm_normal's
    ``retune``), the same fixed point as the refits of :func:`fit_stack` to :data:`SIGMA_RTOL`, without a fit per
    step."""
    name = stack.names[0]
    setup = float(observation.sigmas[name])
    given = options.sigma is not None
    sigma = float(options.sigma) if given else setup
    floor = SIGMA_FLOOR * setup
    observation = observation.with_sigmas({name: sigma}, sigma)
    rule = EvidenceRule(prior, floor, sigma, fixed_sigma=given or options.fixed_sigma, fixed_scale=not evidence,
                        rtol=SIGMA_RTOL)
    result = normal_lm(Problem(base, data, prior=prior, sigma=sigma, observation=observation), sigma=sigma,
                       retune=rule)
    observation = observation.with_sigmas({name: float(result.sigma)}, float(result.sigma))
    terms = Shares({name: rule.dof}, rule.gamma, rule.u2)
    value = float(result.sigma)
    sigmas = {name: SigmaEstimate(value, _source(name, value, floor, terms, options, evidence), setup,
                                  1 + rule.updates, int(round(rule.dof)))}
    prior_scale = PriorScale(rule.scale, "evidence" if evidence else "setup", rule.gamma, 0, rule.dof)
    return Calibration(selection, result, base, sigmas, observation, prior_scale, blind)


def _source(name: str, value: float, floor: float, terms: Shares, options: KindRunOptions, evidence: bool) -> str:
    """How set ``name``'s σ ``value`` [m] was obtained (:attr:`SigmaEstimate.source`)."""
    if options.sigma is not None:
        return "given"
    if options.method == "online-ekf":
        return ONLINE_SOURCE
    if options.fixed_sigma:
        return "setup"
    if terms.redundancy[name] < 1.0:
        return "setup (no degrees of freedom)"
    if value <= floor * (1 + 1e-9):
        return "floor"
    return "evidence" if evidence and options.loss == "linear" else "estimated"


def fit(rig: Rig, data, options: KindRunOptions = KindRunOptions()) -> SetFit:
    """:func:`fit_stack` of one data set on one rig (a stack of one), seen from its set (:meth:`Calibration.of`)."""
    stack = RigStack.of(rig)
    name = stack.names[0]
    return fit_stack(stack, SetsData({name: data}), options).of(name)


__all__ = ["KindRunOptions", "SigmaEstimate", "SIGMA_FLOOR", "SIGMA_RTOL", "Calibration", "SetFit", "Shares",
           "default_selection", "fit", "fit_stack", "refuse_moved_unseen", "refuse_undetermined", "refuse_unseen",
           "shares"]
