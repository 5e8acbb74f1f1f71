"""The steps of a calibration, per measurement set of any kind; :func:`calib.runs.run.calibrate` runs them for
one set or several, as one :class:`~calib.runs.run.Run`.

1. :func:`split_data`: the held-out poses (a held-out set, or a fraction by the kind's rule);
2. the fit of every set at once (:func:`calib.runs.fit.fit_stack`; :func:`fit` for one rig and one data set);
3. :func:`pose_outliers`: the outlying poses of a set's calibration data;
4. :func:`figure_rows`, :func:`placement_figures` (sockets) and :func:`held_out_residuals`:
   figures on the calibration data and, for held-out data (``--test``), with the
   calibrated kinematics fixed: sockets re-estimate only the held-out socket
   centres, the other kinds keep every estimate fixed;
5. :func:`calib.measurements.kinds.geometry.geometry`: the estimated frames and points.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from calib.analysis.outliers import MAD_TO_SIGMA, THRESHOLD
from calib.errors import InputError
from calib.estimators import CalibrationResult
from calib.estimators.problem import Problem
from calib.analysis.held_out_accuracy import predicted_rms
from calib.measurements.kinds import held_out_indices, kind_of, observe, sockets
from calib.measurements.kinds.base import figures_of, held_out_of, held_out_scores_of, noise_residual_of, plain_of
from calib.model.rig import Rig
from calib.analysis.rank_rule import _unseen_fixes, refuse_undetermined, refuse_unseen  # noqa: F401
from calib.runs.fit import (SIGMA_FLOOR, SIGMA_RTOL, Calibration, KindRunOptions, SetFit,  # noqa: F401
                            SigmaEstimate, fit, fit_stack)

log = logging.getLogger(__name__)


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
        sigma: The run's σ per coordinate (:attr:`calib.runs.fit.SetFit.sigma`) [m].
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
            (:mod:`calib.analysis.held_out_accuracy`). Every value is None in a row that has a :attr:`reason`.
        reason: Why the row has no figures, or None: a nuisance fitted to the row's own poses that fits them exactly
            (as many unknowns as rows, :func:`exact_fit`), so that its residual of 0 says nothing of the robot.
    """

    set: str
    model: str
    poses: int
    figures: dict[str, float | None]
    reason: str | None = None


def exact_fit(observation, dk: np.ndarray, nu: np.ndarray) -> str | None:
    """Why a nuisance fitted to the observation's own rows measures nothing, or None.

    When the rows of ``e`` (r) are no more than the rank of the nuisance's columns of ``J`` at ``(dk, nu)``, the
    nuisance fits every row exactly, whatever the robot: e.g. 2 held-out poses of a tracker (12 rows) and its
    pose and marker offset (12 unknowns). The rank is numerical (singular values above ``max(shape) eps``
    times the largest).
    """
    if observation.n_data > len(observation.nuisance):  # more rows than unknowns: never exact
        return None
    e, J = observation.evaluate(dk, nu)
    columns = np.asarray(J)[:, len(dk):]
    rows = len(e)
    if columns.size == 0 or rows == 0:
        return None
    s = np.linalg.svd(columns, compute_uv=False)
    rank = int(np.sum(s > max(columns.shape) * np.finfo(float).eps * s[0])) if s[0] > 0 else 0
    if rows > rank:
        return None
    return (f"{rows} residual rows, and the {columns.shape[1]} nuisance unknowns fitted to them (rank {rank}) fit "
            "them exactly whatever the robot: the residual is 0 and says nothing")


def fitted_row(set_name: str, model: str, poses: int, observation, dk: np.ndarray, nu: np.ndarray) -> FigureRow:
    """A row whose nuisance ``nu`` was fitted to the observation's own rows: its figures, or None and the reason
    when that nuisance fits them exactly (:func:`exact_fit`)."""
    figures = set_figures(observation, dk, nu)
    reason = exact_fit(observation, dk, nu)
    if reason is not None:
        figures = {name: None for name in figures}
    return FigureRow(set_name, model, poses, figures, reason)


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


def figure_rows(rig: Rig, data, result: CalibrationResult, test=None, sigma: float | None = None,
                same_file: bool = False) -> tuple[FigureRow, ...]:
    """Registration-only and calibrated figures of the calibration data and, with ``test``, of held-out data.

    Registration only is the nominal robot with the kind's nuisance fitted to the set (FIGAROH's first row).
    Held out, the calibrated row keeps every estimate (or refits the held-out set's own nuisance, see
    :func:`held_out_observation`), with the Cramér–Rao prediction of its RMS at ``sigma`` (the run's σ); a kind
    with ``held_out_scores`` gives its own rows instead. A held-out RMS far above its prediction is one warning
    (:func:`held_out_warning`; ``same_file``: the held-out poses were held out of the calibration file).
    """
    zero = np.zeros(len(rig.parameters))
    observation = Problem(rig, data).observation
    plain = plain_of(observation)  # registration only: no joint compliances either
    rows = [fitted_row("calibration", "registration only", len(data), plain, zero, plain.fit_nuisance(zero)),
            FigureRow("calibration", "calibrated", len(data),
                      set_figures(observation, result.dk, result.nuisance_estimate))]
    if test is None:
        return tuple(rows)
    own = Problem(rig, test).observation
    own = plain_of(own)
    rows.append(fitted_row("testing", "registration only", len(test), own, zero, own.fit_nuisance(zero)))
    scores = held_out_scores_of(observation)
    if scores is not None:
        for name, doc in scores(test, result.dk, result.nuisance_estimate).items():
            doc = dict(doc)
            poses = int(doc.pop("poses", len(test)))
            rows.append(FigureRow(f"testing: {name}", "calibrated", poses, doc))
        return tuple(rows)
    held, refit = held_out_observation(observation, test)
    nu = held.fit_nuisance(result.dk) if refit else result.nuisance_estimate
    if refit:  # the held-out set's own nuisance, fitted to it: it may fit it exactly
        row = fitted_row("testing", "calibrated", len(test), held, result.dk, nu)
        if row.reason is not None:
            rows.append(FigureRow(row.set, row.model, row.poses, {**row.figures, "predicted_rms_mm": None},
                                  row.reason))
            return tuple(rows)
    doc = set_figures(held, result.dk, nu)
    e, _ = held.evaluate(result.dk, nu)
    items = item_distances(held.data_residual(e), len(test)).size
    run_sigma = result.sigma if sigma is None else sigma
    doc["predicted_rms_mm"] = 1e3 * predicted_rms(held, result.dk, nu, result.covariance, run_sigma, items, refit)
    warning = held_out_warning(test.source or "the held-out set", doc, rows[1].figures, same_file, result.converged,
                               run_sigma)
    if warning:
        log.warning("%s", warning)
    rows.append(FigureRow("testing", "calibrated", len(test), doc))
    return tuple(rows)


HELD_OUT_WARNING = 3.0
"""A held-out RMS above this many times its prediction is named in one warning line."""


def held_out_warning(source: str, held: dict, calibration: dict, same_file: bool, converged: bool, sigma: float
                     ) -> str | None:
    """The warning line when the held-out RMS exceeds :data:`HELD_OUT_WARNING` times its Cramér–Rao prediction,
    else None; its advice follows what the figures show.

    The calibration poses' own RMS cannot exceed the held-out prediction but by chance (in-sample residuals are
    smaller than out-of-sample ones), so when it does too, the fit does not fit its own poses: the estimate is not
    the minimum, σ is too small for the data, or the model misses errors, whatever the held-out poses. Otherwise the
    held-out poses differ from the calibration poses: held out of the same file, the model misses errors that they
    show (or the calibration poses do not determine the robot there); from another file, that file may also be
    another robot or instrument (another ``calib simulate --errors random`` seed is another robot).

    Args:
        source: The held-out set's name in the line (its file).
        held: The held-out calibrated row's figures (``rms_mm``, ``predicted_rms_mm``) [mm].
        calibration: The calibration set's calibrated row's figures (``rms_mm``) [mm].
        same_file: The held-out poses were held out of the calibration file (``--test-fraction``).
        converged: The calibration converged.
        sigma: The run's σ per coordinate [m].
    """
    predicted, rms = held.get("predicted_rms_mm"), held.get("rms_mm", 0.0)
    if predicted is None or not np.isfinite(predicted) or not rms > HELD_OUT_WARNING * predicted > 0:
        return None
    head = (f"{source}: the held-out RMS {rms:.3g} mm is {rms / predicted:.0f} times its Cramér-Rao prediction "
            f"{predicted:.3g} mm")
    own = calibration.get("rms_mm", 0.0)
    if own > HELD_OUT_WARNING * predicted:
        status = "the fit did not converge" if not converged else "the estimate is not the minimum of its cost"
        return (f"{head}, and the calibration poses' own RMS {own:.3g} mm is {own / predicted:.0f} times it too: "
                f"the fit does not fit its own poses, whatever the held-out poses: {status}, the σ of "
                f"{1e3 * sigma:.3g} mm is below the data's noise, or the model misses errors (docs/estimators.md, "
                "docs/running.md).")
    if same_file:
        return (f"{head}, while the calibration poses fit: the model misses errors that the held-out poses show, or "
                "the calibration poses do not determine the robot where the held-out poses are (docs/running.md, "
                "docs/identifiability.md).")
    return (f"{head}: the held-out poses may come from another robot or instrument (with --errors random, `calib "
            "simulate` with another seed simulates another robot: hold poses out of the one file with --test-fraction, "
            "or use --errors paper), or the model misses errors that they show (docs/running.md).")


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
                  sigma: float | None = None, items: tuple[str, ...] = (),
                  residuals: np.ndarray | None = None) -> PoseOutliers:
    """Poses with an item (:func:`item_distances`) whose residual length exceeds ``threshold`` σ, largest first.

    Args:
        sigma: Noise per coordinate [m]: the run's one σ (:func:`calib.runs.run.calibrate` passes it, so that the
            report states one σ); None = ``1.4826 · median(|e|)`` over every data coordinate.
        items: Names of the items of a pose (the observation's ``item_names``), for the report.
        residuals: The data's rows in metres of equal noise (:func:`~calib.measurements.kinds.base.noise_residual_of`)
            when they differ from ``result.residuals`` (flush: its tilts weighed); None = ``result.residuals``.
    """
    residuals = result.residuals if residuals is None else residuals
    distance = item_distances(residuals, len(data))
    sigma = float(MAD_TO_SIGMA * np.median(np.abs(residuals))) if sigma is None else float(sigma)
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


def _robust_sigma(cal: SetFit) -> float:
    """σ per coordinate from a fit's residuals, insensitive to outliers: ``1.4826 · median |e|``, scaled by
    ``sqrt(m / dof)`` for what the fit absorbed (m residual coordinates, ``dof`` degrees of freedom)."""
    e = np.abs(cal.calibration.observation.set_noise_residuals(cal.calibration.result.residuals)[cal.name]).ravel()
    dof = cal.sigma_estimate.dof if cal.sigma_estimate is not None else e.size
    return float(MAD_TO_SIGMA * np.median(e)) * float(np.sqrt(e.size / max(dof, 1)))


def _all_item_distances(cal: SetFit, kept, data) -> np.ndarray:
    """(n, items) item residual lengths of every pose of ``data`` at the calibration of ``kept`` [m] (its nuisance
    kept where it means the same, :func:`held_out_observation`, else refitted with the robot fixed)."""
    observation, refit = held_out_observation(Problem(cal.rig, kept).observation, data)
    dk, nu = cal.result.dk, cal.result.nuisance_estimate
    if refit:
        nu = observation.fit_nuisance(dk)
    e, _ = observation.evaluate(dk, nu)
    return item_distances(noise_residual_of(observation, e), len(data))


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


__all__ = ["SigmaEstimate", "SIGMA_FLOOR", "KindRunOptions", "Calibration", "SetFit", "PoseOutlier", "PoseOutliers",
           "PlacementRow", "HeldOutResiduals", "FigureRow", "exact_fit", "figure_rows", "set_figures", "fit", "fit_stack",
           "pose_outliers", "placement_figures", "held_out_residuals", "Split", "Rejection", "item_distances",
           "split_data", "held_out_observation", "held_out_warning", "HELD_OUT_WARNING", "refuse_undetermined",
           "refuse_unseen"]
