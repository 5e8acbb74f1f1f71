"""The steps of a calibration from one measurement set of any kind; :func:`calib.runs.run.calibrate` runs
them for one set or several, as one :class:`~calib.runs.run.Run`.

1. :func:`split_data`: the held-out poses (a held-out set, or a fraction by the kind's rule);
2. :func:`fit`: fix the gauge, keep a base set of the setup's selection
   (:mod:`calib.analysis.gauge`), and estimate it jointly with the kind's
   nuisance parameters by damped least squares with the setup's weak prior on the physical errors
   (its marginal on a base set, :func:`calib.analysis.gauge.base_prior`), σ estimated from the
   residuals (:func:`estimate_sigma`);
3. :func:`pose_outliers`: the outlying poses of the calibration data;
4. :func:`figure_rows`, :func:`placement_figures` (sockets) and :func:`held_out_residuals`:
   figures on the calibration data and, for held-out data (``--test``), with the
   calibrated kinematics fixed: sockets re-estimate only the held-out socket
   centres, the other kinds keep every estimate fixed;
5. :func:`calib.measurements.kinds.geometry.geometry`: the estimated frames and points.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np

from calib.analysis.gauge import (GaugeSelection, UnseenDirection, base_prior, select_base, unseen_directions,
                                  without_gauge)
from calib.analysis.outliers import MAD_TO_SIGMA, THRESHOLD, inlier_sigma
from calib.errors import IdentifiabilityError, InputError
from calib.estimators import CalibrationResult, EKFOptions, GaussNewtonOptions, LMOptions, Prior, check_method
from calib.estimators.ekf import ekf
from calib.estimators.evidence import EvidenceRule, PriorScale, evidence_refit
from calib.estimators.lm import levenberg_marquardt
from calib.estimators.lse import gauss_newton
from calib.estimators.online import online_ekf_rows
from calib.estimators.lm_normal import NormalLMOptions, normal_lm
from calib.estimators.problem import Problem
from calib.analysis.held_out_accuracy import predicted_rms
from calib.analysis.identifiability import AnalysisOptions, check_identifiable
from calib.measurements.kinds import held_out_indices, kind_of, observe, sockets
from calib.measurements.kinds.base import figures_of, held_out_of, held_out_scores_of, plain_of
from calib.measurements.stack import RigStack
from calib.model.rig import Rig
from calib.model.setup_file import PRIOR_SCALES
from calib.threads import single_threaded

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class KindRunOptions:
    """Options of :func:`calib.runs.run.calibrate`.

    Attributes:
        loss: ``linear``, ``huber``, ``soft_l1`` or ``cauchy``.
        use_prior: Add the setup's weak Gaussian prior on the physical robot errors (default on: it bounds the
            gauge's near-null directions).
        sigma: Noise per coordinate [m], kept fixed; None = the setup's ``measurement.sigma`` as the start of
            :func:`estimate_sigma` (or kept fixed with ``fixed_sigma``).
        fixed_sigma: Keep the setup's σ instead of estimating it from the residuals.
        method: ``lm`` (damped least squares), ``lse`` (Gauss-Newton), ``ekf`` (the paper's batch-iterated EKF)
            or ``online-ekf`` (one pose at a time), all over ``[dk; nuisance]`` with the gauge fixed; the first
            three reach the same MAP estimate (prior rows included), the online EKF approaches it in one pass
            and weighs every pose with the setup's σ (it cannot see the residuals of poses to come).
        online_passes: With ``online-ekf``: passes over the poses, each later one relinearised at the last
            estimate (:func:`calib.estimators.online.online_ekf_rows`); 1 = the online estimate.
        outlier_threshold: Poses whose residual distance exceeds this many σ are listed.
        selection: ``"base"`` (the gauge fixed and a base set of the rest, :mod:`calib.analysis.gauge`) or
            ``"all"`` (the gauge fixed, every other candidate estimated: the damped solver handles the
            redundant directions, and the fit is exact where a base set of the Rx·Ry·Rz convention is only
            first-order exact, see docs/real-data.md). None: the kind's ``DEFAULT_SELECTION``.
        test_fraction: Without a held-out set, hold out about this fraction of the poses (seeded; the kind's
            rule, :func:`calib.measurements.kinds.held_out_indices`: sockets hold out whole placements), in [0, 1).
        seed: Seed of that split.
        reject: Iterative outlier rejection (:func:`calib.runs.run.fit_rejecting`): fit, drop the poses with an
            item (a spot, a marker, a pose) beyond ``outlier_threshold`` σ, refit, until the kept poses stop changing.
        rejection_rounds: At most this many fits with ``reject``.
        prior_scale: ``"setup"`` (the setup's prior as it is) or ``"evidence"``: one multiplier of the setup's
            physical prior scales chosen from the data (:mod:`calib.estimators.evidence`; not with the online
            EKF, which cannot revisit the poses). None: the setup's ``[prior] scale``.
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
            raise ValueError(f"selection must be 'base' or 'all', not {self.selection!r}")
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
"""The estimated σ is at least this fraction of the setup's σ (noise-free data: the prior then weighs
(1e-3)² = 1e-6 of its weight at the setup's σ, and pulls nothing measurable)."""
SIGMA_RTOL = 0.01
"""σ is re-estimated until it changes by less than this fraction (:data:`calib.estimators.lm_normal.SIGMA_RTOL`
within the linear loss's one run)."""
SIGMA_ITERATIONS = 8
"""At most this many fits."""
GAUSS_NEWTON = GaussNewtonOptions(tol=1e-13, cost_tol=1e-15, max_iterations=200)
"""Gauss-Newton's stopping rule here: the step below 1e-13 (m, rad), or the cost settled to 1e-15."""
EKF = EKFOptions(tol=1e-13, cost_tol=1e-15, max_iterations=2000)
"""The batch EKF here: ``R = σ² I`` (set per fit: the rows are in metres of noise σ), the paper's ``P0 = Q =
1e-4 I`` (1 cm, 0.57 deg: the prior's scale), so that a step is about Gauss-Newton's where the data decide and
half of it where only the prior does; the fixed point, the MAP estimate, does not depend on them."""
WARM_START = NormalLMOptions(tau=1e-12)
"""The damping of the fits after the first (σ re-estimated: the previous estimate is near the minimum)."""


@dataclass(frozen=True)
class SigmaEstimate:
    """The σ a calibration used, and how it was obtained.

    Attributes:
        value: σ per residual coordinate [m]: weighs the prior against the data, and scales the covariance.
        source: ``"estimated"`` (from the residuals), ``"floor"`` (the estimate fell to ``SIGMA_FLOOR`` of the
            setup's σ: the data are fitted to the noise floor), ``"setup"`` (the setup's, kept fixed),
            ``"given"`` (an explicit option) or ``"setup (no degrees of freedom)"``.
        setup: The setup's σ, the instrument's noise and the start of the iteration [m].
        iterations: Values of σ used: fits made (a robust loss), or σ updates within the one fit plus one.
        dof: Degrees of freedom of the residuals: data rows minus the rank of ``[dk; nuisance]`` (source
            ``"evidence"``: data rows minus the nuisance's rank and γ, rounded).
    """

    value: float
    source: str
    setup: float
    iterations: int
    dof: int


@dataclass(frozen=True)
class KindCalibration:
    """A calibration of a kind with nuisance parameters.

    Attributes:
        selection: The gauge and the base set (``selection.rig`` is the base-set rig).
        result: The estimator's result (``result.dk`` on ``rig.parameters``).
        sigma: Noise per coordinate used for the prior and the covariance [m].
        rig: The rig whose selection was estimated (``result.dk``'s layout).
        sigma_estimate: How ``sigma`` was obtained.
        prior_scale: The multiplier of the setup's prior scales used, and its rule.
        blind: The directions that move the tool point and that the data do not see at all, kept at nominal by
            the prior (:func:`refuse_unseen`).
    """

    selection: GaugeSelection
    result: CalibrationResult
    sigma: float
    rig: Rig
    sigma_estimate: SigmaEstimate | None = None
    prior_scale: PriorScale = PriorScale()
    blind: tuple[UnseenDirection, ...] = ()

    @property
    def converged(self) -> bool:
        """The estimator's stopping rule was met."""
        return self.result.converged


@dataclass(frozen=True)
class PoseOutlier:
    """A pose whose residual lies beyond the threshold.

    Attributes:
        pose: Index of the pose in the calibration data.
        line: Its line in the measurement file (0 when not from a file).
        residual: Length of its largest item's residual [m] (:func:`item_distances`: a spot's 2 coordinates, a
            marker's 3; a whole pose for the kinds without items: 3 for sockets, 6 for poses, 1 for plane).
        sigmas: The same in σ [-].
        item: The item's name (a beam, a marker), or empty when the pose is one item.
    """

    pose: int
    line: int
    residual: float
    sigmas: float
    item: str = ""


@dataclass(frozen=True)
class PoseOutliers:
    """The outlying poses of the calibration data, largest first.

    Attributes:
        threshold: The threshold [σ].
        sigma: The run's σ per coordinate (:attr:`KindCalibration.sigma`) [m].
        n_poses: Number of poses examined.
        poses: The poses beyond ``threshold · sigma``.
    """

    threshold: float
    sigma: float
    n_poses: int
    poses: tuple[PoseOutlier, ...]

    def __len__(self) -> int:
        return len(self.poses)


@dataclass(frozen=True)
class PlacementRow:
    """One sockets placement, with the nominal and the calibrated kinematics.

    Attributes:
        placement: The label.
        poses: Number of poses.
        nominal: Figures of the nominal kinematics (:class:`~calib.measurements.kinds.sockets.PlacementFigures`).
        calibrated: Figures of the calibrated kinematics.
    """

    placement: str
    poses: int
    nominal: sockets.PlacementFigures
    calibrated: sockets.PlacementFigures


@dataclass(frozen=True)
class HeldOutResiduals:
    """Residuals of held-out poses with every estimate of the calibration fixed, the nuisance included.

    Attributes:
        poses: Number of poses.
        rms: RMS of the per-pose residual lengths [m].
        max: The largest per-pose residual length [m].
    """

    poses: int
    rms: float
    max: float


@dataclass(frozen=True)
class FigureRow:
    """One row of the figures a user compares first: a set of poses under one model.

    Attributes:
        set: ``"calibration"``, ``"testing"``, or ``"testing: "`` and the kind's own held-out score
            (``"testing: transfer"``).
        model: ``"registration only"`` (the nominal robot, the nuisance fitted to the set) or ``"calibrated"``.
        poses: Number of poses.
        figures: ``{name with its unit: value}``, as the kind states them (``rms_mm``, ``height_rms_mm``, ...); a
            calibrated held-out row also has ``predicted_rms_mm``, the Cramér–Rao prediction of its ``rms_mm``
            (:mod:`calib.analysis.held_out_accuracy`).
    """

    set: str
    model: str
    poses: int
    figures: dict[str, float]


def set_figures(observation, dk: np.ndarray, nu: np.ndarray) -> dict[str, float]:
    """The kind's own figures (``observation.figures``), else the RMS and largest per-pose residual length [mm]."""
    return figures_of(observation, dk, nu)


def held_out_observation(observation, test):
    """The observation of held-out ``test`` and whether its nuisance is its own (refitted with the robot fixed).

    The kind's ``held_out`` keeps the training nuisance's meaning (a tracker, planes: every estimate fixed);
    without it, or when the held-out set has other nuisance parameters (other socket placements), the held-out
    nuisance is refitted.
    """
    held = held_out_of(observation, test, observe)
    return held, held.nuisance.names != observation.nuisance.names


def figure_rows(rig: Rig, data, result: CalibrationResult, test=None, sigma: float | None = None
                ) -> tuple[FigureRow, ...]:
    """Registration-only and calibrated figures of the calibration data and, with ``test``, of held-out data.

    Registration only is the nominal robot with the kind's nuisance fitted to the set (FIGAROH's first row).
    Held out, the calibrated row keeps every estimate (or refits the held-out set's own nuisance, see
    :func:`held_out_observation`), with the Cramér–Rao prediction of its RMS at ``sigma`` (the run's σ); a kind
    with ``held_out_scores`` gives its own rows instead.
    """
    zero = np.zeros(len(rig.parameters))
    observation = Problem(rig, data).observation
    plain = plain_of(observation)  # registration only: no joint compliances either
    rows = [FigureRow("calibration", "registration only", len(data),
                      set_figures(plain, zero, plain.fit_nuisance(zero))),
            FigureRow("calibration", "calibrated", len(data),
                      set_figures(observation, result.dk, result.nuisance_estimate))]
    if test is None:
        return tuple(rows)
    own = Problem(rig, test).observation
    own = plain_of(own)
    rows.append(FigureRow("testing", "registration only", len(test), set_figures(own, zero, own.fit_nuisance(zero))))
    scores = held_out_scores_of(observation)
    if scores is not None:
        for name, doc in scores(test, result.dk, result.nuisance_estimate).items():
            doc = dict(doc)
            poses = int(doc.pop("poses", len(test)))
            rows.append(FigureRow(f"testing: {name}", "calibrated", poses, doc))
        return tuple(rows)
    held, refit = held_out_observation(observation, test)
    nu = held.fit_nuisance(result.dk) if refit else result.nuisance_estimate
    doc = set_figures(held, result.dk, nu)
    e, _ = held.evaluate(result.dk, nu)
    items = item_distances(held.data_residual(e), len(test)).size
    run_sigma = result.sigma if sigma is None else sigma
    doc["predicted_rms_mm"] = 1e3 * predicted_rms(held, result.dk, nu, result.covariance, run_sigma, items, refit)
    rows.append(FigureRow("testing", "calibrated", len(test), doc))
    return tuple(rows)


SetFigures = tuple[PlacementRow, ...] | HeldOutResiduals
"""Figures of one set: per placement (sockets), or held-out residuals (the other kinds)."""


@dataclass(frozen=True)
class Split:
    """Which poses of the input calibrated and which were held out.

    Attributes:
        calibration_lines: File lines (or pose indices) of the calibration poses, rejected ones included.
        testing_lines: File lines of the held-out poses (of the input file; of ``--test`` FILE when given).
        test_fraction: The fraction asked for (0 with a held-out file).
        seed: Seed of the split.
        test_source: The held-out file, or None.
        testing: Indices of the held-out poses in the input data (empty with a held-out file).
    """

    calibration_lines: tuple[int, ...]
    testing_lines: tuple[int, ...]
    test_fraction: float
    seed: int
    test_source: str | None = None
    testing: tuple[int, ...] = ()


def refuse_undetermined(rig: Rig | RigStack, selection: GaugeSelection) -> None:
    """Raise :class:`IdentifiabilityError` when a custom selection holds directions the data cannot determine.

    A direction is undetermined once the nuisance is fitted (``selection.null``): for a marker of unknown offset,
    the last joint's rotation about its own axis; for a flush contact, a rotation the contact tilts reproduce.
    ``rig`` may be several measurement sets (a :class:`~calib.measurements.stack.RigStack`), each set's nuisance
    fitted.
    """
    if not selection.null:
        return
    shown = "; ".join(d.describe() for d in selection.null[:6])
    more = f"; and {len(selection.null) - 6} more" if len(selection.null) > 6 else ""
    several = isinstance(rig, RigStack)
    who = f"the measurement sets ({', '.join(rig.names)}) together" if several else "the data"
    own = "each set's own unknowns are" if several else f"the {rig.kind} kind's own unknowns are"
    raise IdentifiabilityError(
        f"{who} cannot determine {len(selection.null)} of the {len(rig.parameters)} selected parameters once "
        f"{own} fitted: {shown}{more}.", unidentifiable=tuple(d.names[0] for d in selection.null),
        path=rig.setup.path, key="parameters.estimate",
        hint=f"Remove them from parameters.estimate, {'add a set that sees them, ' if several else ''}or use "
             'preset = "full" (every candidate, the prior bounding the redundant directions).')


def refuse_unseen(rig: Rig, data, problem=None) -> tuple[UnseenDirection, ...]:
    """Raise :class:`IdentifiabilityError` when the data see a direction that moves the tool point so weakly that
    the noise moves the fit along it; return the directions they do not see at all.

    The rank rule of :func:`calib.analysis.gauge.unseen_directions`, before any fit: the error names each weakly
    seen direction by its largest members and the fixes. A direction the data do not see at all (``std`` inf)
    gets no gradient: the prior holds it at its nominal value, so the calibrated URDF is no worse there than the
    nominal one, and no better. Those are returned (and logged as one warning line) for the report and
    ``results.json`` to name; a custom selection that the data cannot determine is refused before this, by
    :func:`refuse_undetermined`. ``rig`` and ``data`` may be several measurement sets (a
    :class:`~calib.measurements.stack.RigStack` and its :class:`~calib.measurements.stack.SetsData`); ``problem``
    is their ``Problem`` when the caller has one (its Jacobian is reused).
    """
    every = unseen_directions(rig, data, problem=problem)
    unseen = tuple(d for d in every if not math.isinf(d.std))
    blind = tuple(d for d in every if math.isinf(d.std))
    several = isinstance(rig, RigStack)
    who = f"the measurement sets ({', '.join(rig.names)}) together" if several else "the data"
    if blind:
        log.warning("%s do not see %d direction%s of the selected parameters at all (the prior keeps %s at nominal: "
                    "the calibrated URDF is no better there than the nominal one): %s%s", who, len(blind),
                    "s" if len(blind) > 1 else "", "them" if len(blind) > 1 else "it",
                    "; ".join(d.describe() for d in blind[:4]), f"; and {len(blind) - 4} more" if len(blind) > 4 else "")
    if not unseen:
        return blind
    first = unseen[0]
    shown = "; ".join(f"{d.describe()} (predicted {1e3 * d.std:.0f} mm)" for d in unseen[:4]) + (
        f"; and {len(unseen) - 4} more" if len(unseen) > 4 else "")
    point = "the sets' tool points" if several else "the tool point"
    tracker = "trackers of each set's point on its poses give" if several else \
        "tracker of the point on the same poses gives"
    raise IdentifiabilityError(
        f"{who} cannot see {len(unseen)} direction{'s' if len(unseen) > 1 else ''} of the {len(rig.parameters)} "
        f"selected parameters that move{'s' if len(unseen) == 1 else ''} {point} (rank {first.rank} where "
        f"{'' if several else 'a '}{tracker} {first.reference_rank}; scaled units 10 mm, 1 deg): {shown}. "
        "The fit would converge and the calibrated URDF be wrong away from the data.",
        unidentifiable=tuple(d.terms[0][0] for d in unseen), path=rig.setup.path, key="measurement",
        hint=f"Add measurements that see it ({'; '.join(_unseen_fixes(rig))}), or estimate a smaller selection "
             "(parameters.estimate without these parameters).")


def _unseen_fixes(rig) -> list[str]:
    """The sets' own ways to see more (a kind's ``unseen_fix(rig)``), then a second kind of measurement."""
    rigs = rig.rigs if isinstance(rig, RigStack) else {None: rig}
    fixes = []
    for name, one in rigs.items():
        fix = getattr(kind_of(one), "unseen_fix", None)
        if fix is not None:
            text = fix(one)
            fixes.append(text if name is None else f"set {name}: {text}".replace("measurement.", f"measurement.{name}."))
    return fixes + ["a second kind of measurement"]


@single_threaded
def fit(rig: Rig, data, options: KindRunOptions = KindRunOptions()) -> KindCalibration:
    """Fix the gauge, choose the base set, and estimate it with the nuisance parameters.

    The prior is the setup's on the physical errors: on every non-gauge candidate (``selection = "all"``)
    or its marginal on the base set (:func:`calib.analysis.gauge.base_prior`). σ is estimated from the
    residuals (:func:`estimate_sigma`) unless an option fixes it. With ``prior_scale = "evidence"`` the prior's
    scale is chosen from the data: with σ, within the one LM run of the linear loss (:func:`_fit_by_evidence`),
    else by refits (:func:`scaled_by_evidence`).

    The linear loss uses Levenberg-Marquardt on the normal equations (:mod:`calib.estimators.lm_normal`,
    the same minimum as scipy's MINPACK LM in a fraction of the time on these tall problems); a robust
    loss uses scipy's ``trf`` (:func:`calib.estimators.lm.levenberg_marquardt`), the prior's rows
    kept out of the loss.
    """
    if getattr(kind_of(rig), "FULL_RANK", False):  # the kind's selection must be seen whole (laser spots)
        check_identifiable(rig, data, AnalysisOptions(noise_sigma=options.sigma))
    candidates = Problem(rig, data)  # one Jacobian at the start for the base set and the rank rule
    selection = select_base(rig, data, problem=candidates)
    if rig.preset == "custom":
        refuse_undetermined(rig, selection)
    blind = refuse_unseen(rig, data, candidates)
    rule = options.selection or kind_of(rig).DEFAULT_SELECTION
    base = selection.rig if rule == "base" else without_gauge(rig)
    prior = None
    if options.use_prior:
        prior = base_prior(selection) if rule == "base" else Prior.from_spec(base)
    observation = Problem(base, data).observation
    setup_sigma = observation.sigma
    dof = observation.n_data - selection.rank - len(observation.nuisance)
    online = options.method == "online-ekf"

    def finish(result: CalibrationResult, estimate: SigmaEstimate) -> KindCalibration:
        cal = KindCalibration(selection, result, estimate.value, base, estimate, blind=blind)
        if (options.prior_scale or rig.setup.prior.scale) == "setup" or prior is None or online:
            return cal
        return scaled_by_evidence(cal, data, observation, prior, options, dof)

    given = options.sigma is not None or options.fixed_sigma
    if (prior is not None and not online and options.loss == "linear" and options.method == "lm"
            and (options.prior_scale or rig.setup.prior.scale) == "evidence" and (EVIDENCE_SIGMA or given)):
        return _fit_by_evidence(base, data, observation, prior, options, dof,
                                KindCalibration(selection, None, setup_sigma, base, blind=blind))
    if given or dof <= 0 or online:
        sigma = options.sigma if options.sigma is not None else setup_sigma
        source = "given" if options.sigma is not None else ("setup" if options.fixed_sigma or online
                                                            else "setup (no degrees of freedom)")
        result = _solve(base, data, observation, prior, sigma, options)
        return finish(result, SigmaEstimate(float(sigma), source, float(setup_sigma), 1, int(dof)))
    floor = SIGMA_FLOOR * setup_sigma
    if options.loss == "linear" and options.method == "lm":  # σ re-estimated within one run (lm_normal's ``noise``)
        problem = Problem(base, data, prior=prior, sigma=setup_sigma if prior is not None else None,
                          observation=observation)
        result = normal_lm(problem, sigma=None if prior is None else setup_sigma,
                           noise=lambda cost: max(floor, float(np.sqrt(cost / dof))))
        value, source = estimate_sigma(result, dof, options.loss, setup_sigma)
        if prior is None:  # σ weighed nothing: the estimate scales the covariance
            result = _rescaled(result, value)
        fits = 1 + int(result.extra.get("sigma_updates", 0))
        return finish(result, SigmaEstimate(float(result.sigma), source, float(setup_sigma), fits, int(dof)))
    sigma, x, fits = float(setup_sigma), None, 0
    while True:  # fit, then σ from the residuals (robustly for a robust loss), until σ settles
        result = _solve(base, data, observation, prior, sigma, options, x)
        fits += 1
        new, source = estimate_sigma(result, dof, options.loss, setup_sigma)
        if prior is None:
            sigma, result = new, _rescaled(result, new)
            break
        if abs(new - sigma) <= SIGMA_RTOL * sigma or fits >= SIGMA_ITERATIONS:
            break
        sigma, x = new, result.estimate
    return finish(result, SigmaEstimate(float(sigma), source, float(setup_sigma), fits, int(dof)))


EVIDENCE_SIGMA = True
"""With ``prior_scale = "evidence"`` and σ estimated (linear loss): σ is chosen with λ by the evidence (its dof
are the data rows less the nuisance and the γ directions the data determine), not by :func:`estimate_sigma`."""


def scaled_by_evidence(cal: KindCalibration, data, observation, prior: Prior, options: KindRunOptions,
                       dof: int) -> KindCalibration:
    """``cal`` refitted with the setup's prior scaled by the λ of :func:`calib.estimators.evidence.evidence_refit`.

    σ: kept where an option fixes it; else chosen with λ by the evidence (linear loss; also when the data rows do
    not exceed the rank, since the evidence counts only the γ directions the data determine) or re-estimated by
    :func:`estimate_sigma` after each refit (a robust loss).
    """
    setup_sigma = cal.sigma_estimate.setup
    given = options.sigma is not None or options.fixed_sigma
    joint = EVIDENCE_SIGMA and not given and options.loss == "linear"  # also without dof by the rank (γ < rank)
    fixed = not joint and cal.sigma_estimate.source not in ("estimated", "floor")

    def rule(result: CalibrationResult) -> float:
        return cal.sigma if fixed else estimate_sigma(result, dof, options.loss, setup_sigma)[0]

    def solve(scaled: Prior, sigma: float, x0: np.ndarray) -> CalibrationResult:
        return _solve(cal.rig, data, observation, scaled, sigma, options, x0)

    problem = Problem(cal.rig, data, observation=observation)
    result, sigma, scale = evidence_refit(problem, prior, cal.result, solve, SIGMA_FLOOR * setup_sigma,
                                          None if joint else rule)
    source = cal.sigma_estimate.source if fixed else ("floor" if sigma <= SIGMA_FLOOR * setup_sigma * (1 + 1e-9)
                                                      else ("evidence" if joint else "estimated"))
    dof = int(round(scale.dof)) if joint else cal.sigma_estimate.dof  # the evidence's: rows - nuisance - γ
    estimate = replace(cal.sigma_estimate, value=float(sigma), source=source,
                       iterations=cal.sigma_estimate.iterations + scale.fits, dof=dof)
    return replace(cal, result=result, sigma=float(sigma), sigma_estimate=estimate, prior_scale=scale)


def _fit_by_evidence(rig: Rig, data, observation, prior: Prior, options: KindRunOptions, dof: int,
                     cal: KindCalibration) -> KindCalibration:
    """``cal`` fitted with the prior's scale λ (and σ, unless an option fixes it) chosen by the evidence within one
    run of the linear loss's LM (lm_normal's ``retune``, :class:`calib.estimators.evidence.EvidenceRule`): the
    fixed point :func:`scaled_by_evidence` reaches by refits, without a fit per step."""
    setup_sigma = float(observation.sigma)
    given = options.sigma is not None or options.fixed_sigma
    sigma = float(options.sigma) if options.sigma is not None else setup_sigma
    floor = SIGMA_FLOOR * setup_sigma
    rule = EvidenceRule(prior, floor, sigma, fixed_sigma=given)
    result = normal_lm(Problem(rig, data, prior=prior, sigma=sigma, observation=observation), sigma=sigma,
                       retune=rule)
    if given:
        estimate = SigmaEstimate(sigma, "given" if options.sigma is not None else "setup", setup_sigma, 1, int(dof))
    else:
        sigma = float(result.sigma)
        estimate = SigmaEstimate(sigma, "floor" if sigma <= floor * (1 + 1e-9) else "evidence", setup_sigma,
                                 1 + rule.updates, int(round(rule.dof)))  # the evidence's dof: rows - nuisance - γ
    return replace(cal, result=result, sigma=sigma, sigma_estimate=estimate, prior_scale=rule.prior_scale())


def estimate_sigma(result: CalibrationResult, dof: int, loss: str, setup_sigma: float) -> tuple[float, str]:
    """σ per residual coordinate from a fit's data residuals, and ``"estimated"`` or ``"floor"``.

    Linear loss: ``sqrt(Σ e² / dof)``; a robust loss: the same over the items (:func:`item_distances`: a spot, a
    marker, a pose) within :data:`~calib.analysis.outliers.THRESHOLD` σ, started from ``1.4826 · median |e|``
    (:func:`calib.analysis.outliers.inlier_sigma`: outliers do not inflate it, and without outliers it is the
    linear estimate for any noise, where the MAD alone overestimates uniform noise by 28 %).
    The estimate is at least :data:`SIGMA_FLOOR` times the setup's σ.

    Args:
        result: The fit.
        dof: Degrees of freedom: data rows minus the rank of ``[dk; nuisance]``.
        loss: The fit's loss.
        setup_sigma: The setup's σ [m].
    """
    e = np.asarray(result.residuals, dtype=float)
    if loss == "linear":
        value = float(np.sqrt(np.sum(e**2) / dof))
    else:
        items = e if e.ndim == 3 else e.reshape(len(e), 1, -1)
        value = inlier_sigma(items, n_parameters=e.size - dof)
    floor = SIGMA_FLOOR * setup_sigma
    return (value, "estimated") if value > floor else (floor, "floor")


def _solve(rig: Rig, data, observation, prior: Prior | None, sigma: float, options: KindRunOptions,
           x0: np.ndarray | None = None) -> CalibrationResult:
    """One fit by ``options.method`` with σ fixed at ``sigma`` (the prior's rows in the problem)."""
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


def item_distances(residuals: np.ndarray, n_poses: int) -> np.ndarray:
    """(n, items) residual length of each item of each pose [m].

    A kind whose natural residual shape (``observation.data_residual``) has three axes ``(n, items, coords)``
    has several items per pose (spots: the beams; points: the markers); any other shape is one item per pose.
    """
    r = np.asarray(residuals, dtype=float)
    if r.ndim == 3:
        return np.linalg.norm(r, axis=-1)
    return np.linalg.norm(r.reshape(n_poses, -1), axis=1)[:, None]


def pose_outliers(result: CalibrationResult, data, threshold: float = THRESHOLD,
                  sigma: float | None = None, items: tuple[str, ...] = ()) -> PoseOutliers:
    """Poses with an item (:func:`item_distances`) whose residual length exceeds ``threshold`` σ, largest first.

    Args:
        sigma: Noise per coordinate [m]: the run's one σ (:func:`calib.runs.run.calibrate` passes it, so that the
            report states one σ); None = ``1.4826 · median(|e|)`` over every data coordinate.
        items: Names of the items of a pose (the observation's ``item_names``), for the report.
    """
    distance = item_distances(result.residuals, len(data))
    sigma = float(MAD_TO_SIGMA * np.median(np.abs(result.residuals))) if sigma is None else float(sigma)
    worst = distance.max(axis=1)
    which = distance.argmax(axis=1)
    bad = np.flatnonzero(worst > threshold * max(sigma, np.finfo(float).tiny))
    names = tuple(items) if len(items) == distance.shape[1] else ("",) * distance.shape[1]
    rows = sorted((PoseOutlier(int(i), int(data.lines[i]), float(worst[i]), float(worst[i] / sigma),
                               names[which[i]]) for i in bad), key=lambda o: -o.residual)
    return PoseOutliers(threshold, sigma, len(data), tuple(rows))


@dataclass(frozen=True)
class Rejection:
    """What iterative outlier rejection (:func:`calib.runs.run.fit_rejecting`) did.

    Attributes:
        kept: Indices of the poses the final fit used, ascending.
        rejected: Indices of the dropped poses, ascending.
        rounds: Fits made.
        stable: True when the kept poses stopped changing (False: a cycle, or out of rounds).
        lines: File lines of the rejected poses.
    """

    kept: np.ndarray
    rejected: np.ndarray
    rounds: int
    stable: bool
    lines: tuple[int, ...] = ()


def _robust_sigma(cal: KindCalibration) -> float:
    """σ per coordinate from a fit's residuals, insensitive to outliers: ``1.4826 · median |e|``, scaled by
    ``sqrt(m / dof)`` for what the fit absorbed (m residual coordinates, ``dof`` degrees of freedom)."""
    e = np.abs(np.asarray(cal.result.residuals, dtype=float)).ravel()
    dof = cal.sigma_estimate.dof if cal.sigma_estimate is not None else e.size
    return float(MAD_TO_SIGMA * np.median(e)) * float(np.sqrt(e.size / max(dof, 1)))


def _all_item_distances(cal: KindCalibration, kept, data) -> np.ndarray:
    """(n, items) item residual lengths of every pose of ``data`` at the calibration of ``kept`` [m] (its nuisance
    kept where it means the same, :func:`held_out_observation`, else refitted with the robot fixed)."""
    observation, refit = held_out_observation(Problem(cal.rig, kept).observation, data)
    dk, nu = cal.result.dk, cal.result.nuisance_estimate
    if refit:
        nu = observation.fit_nuisance(dk)
    e, _ = observation.evaluate(dk, nu)
    return item_distances(observation.data_residual(e), len(data))


def placement_figures(rig: Rig, data, dk: np.ndarray) -> tuple[PlacementRow, ...] | None:
    """Per-placement figures, nominal and with ``dk``, of a kind with placements (its ``evaluate_placements``:
    sockets re-estimate the centres with ``dk`` fixed); None for the other kinds."""
    evaluate = getattr(kind_of(rig), "evaluate_placements", None)
    if evaluate is None:
        return None
    nominal = evaluate(rig, data, np.zeros(len(rig.parameters)))
    calibrated = evaluate(rig, data, dk)
    return tuple(PlacementRow(a.placement, a.poses, a, b) for a, b in zip(nominal, calibrated))


def held_out_residuals(rig: Rig, train, test, result: CalibrationResult) -> HeldOutResiduals:
    """Residuals of held-out data with every estimate of the calibration fixed (nuisance included; refitted with
    the robot fixed when the held-out set has nuisance parameters of its own, :func:`held_out_observation`)."""
    held, refit = held_out_observation(Problem(rig, train).observation, test)
    nu = held.fit_nuisance(result.dk) if refit else result.nuisance_estimate
    e, _ = held.evaluate(result.dk, nu)
    distance = item_distances(held.data_residual(e), len(test))
    return HeldOutResiduals(len(test), float(np.sqrt(np.mean(distance**2))), float(distance.max()))


def split_data(rig: Rig, data, options: KindRunOptions, test=None):
    """``(calibration, test, split)``: ``test`` when given, else ``options.test_fraction`` of ``data`` held out
    by the kind's rule (seeded), else no held-out set.

    Raises:
        InputError: both a held-out set and a fraction; a fraction that holds out no pose.
    """
    if test is not None and options.test_fraction > 0:
        raise InputError("give a held-out set or a test fraction, not both.", key="test_fraction",
                         hint="Pass test_fraction=0 with a held-out set (CLI: --test FILE without --test-fraction).")
    lines = np.asarray(data.lines)
    if test is None and options.test_fraction > 0:
        rows = held_out_indices(rig, data, options.test_fraction, options.seed)
        if len(rows) == 0:
            raise InputError(f"test fraction {options.test_fraction} holds out no pose of {len(data)}.",
                             key="test_fraction", hint="Hold out more (or 0 for none), or give a held-out file.")
        keep = np.setdiff1d(np.arange(len(data)), rows)
        split = Split(tuple(lines[keep].tolist()), tuple(lines[rows].tolist()), options.test_fraction, options.seed,
                      testing=tuple(int(i) for i in rows))
        return data.subset(keep), data.subset(rows), split
    source = str(test.source) if test is not None and test.source else None
    held = tuple(np.asarray(test.lines).tolist()) if test is not None else ()
    return data, test, Split(tuple(lines.tolist()), held, 0.0, options.seed, source)


__all__ = ["SigmaEstimate", "estimate_sigma", "SIGMA_FLOOR", "KindRunOptions", "KindCalibration",
           "PoseOutlier", "PoseOutliers", "PlacementRow", "HeldOutResiduals", "FigureRow", "figure_rows", "set_figures",
           "fit", "pose_outliers", "placement_figures", "held_out_residuals", "Split", "Rejection",
           "item_distances", "split_data", "held_out_observation", "scaled_by_evidence"]
