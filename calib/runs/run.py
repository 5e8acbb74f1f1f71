"""One calibration run from measurements, for one measurement set or several, as one typed :class:`Run`.

A setup names one measurement set (``[measurement]``, named after its kind) or several (``[measurement.NAME]``);
either way the run is over a :class:`~calib.measurements.stack.RigStack` (:meth:`RigStack.of` makes the stack
of one rig) and one data set per set (:class:`~calib.measurements.stack.SetsData`). :func:`calibrate`:

1. splits each set (its ``--test`` data, or ``options.test_fraction`` of its poses by the kind's rule,
   :func:`calib.runs.kinds.split_data`);
2. fits (:func:`calib.runs.fit.fit_stack`), or fits rejecting outliers (:func:`fit_rejecting`), with the prior
   on the physical errors, its scale and each set's σ from the data;
3. gives each set its block (:class:`SetRun`): its view of the fit, outlying poses, registration-only and
   calibrated figures (training and held out, with the Cramér–Rao prediction), placements, geometry and the
   estimated frames the calibrated URDF gets.

:mod:`calib.report.outputs` writes a :class:`Run` (``results.json``, ``report.md``, ``scene.html``, the
calibrated URDF).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from calib.analysis.workspace_check import WorkspaceCheck, workspace_check
from calib.errors import IdentifiabilityError
from calib.estimators import CalibrationResult
from calib.estimators.problem import Problem
from calib.measurements.kinds import check_held_out
from calib.measurements.kinds.base import fixed_links_of, item_names_of
from calib.measurements.kinds.geometry import KindGeometry, geometry
from calib.measurements.stack import RigStack, SetsData
from calib.model.rig import Rig
from calib.model.urdf_writer import on_tool_frame
from calib.analysis.rank_rule import refuse_moved_unseen
from calib.runs.fit import Calibration, KindRunOptions, SetFit, fit_stack
from calib.runs.kinds import (FigureRow, HeldOutResiduals, PlacementRow, PoseOutliers, Rejection, SetFigures, Split,
                              _all_item_distances, _robust_sigma, figure_rows, held_out_residuals, placement_figures,
                              pose_outliers, split_data)

log = logging.getLogger(__name__)


def set_calibrations(cal: Calibration) -> dict[str, SetFit]:
    """``{set name: the fit seen from that set}`` (:meth:`Calibration.of`): its rig's ``dk``, its nuisance, its σ
    and its block of the covariance."""
    return {name: cal.of(name) for name in cal.names}


def fit_rejecting(stack: RigStack, data: SetsData, options: KindRunOptions = KindRunOptions()
                  ) -> tuple[Calibration, dict[str, Rejection]]:
    """:func:`fit_stack`, then drop the poses with an outlying item and refit, until the kept poses stop changing.

    Each round tests every pose of every set, those dropped earlier included, against the latest estimate (their
    nuisance the estimate's, or refitted with the robot fixed when the kept poses have other nuisance parameters,
    such as a placement all of whose poses were dropped), so that a pose dropped while outliers still pulled the
    fit comes back. A set's threshold is ``options.outlier_threshold`` times its given σ, or its robust
    ``1.4826 · median |e| · sqrt(m / dof)`` over its kept poses (outliers do not inflate it; the factor restores
    what the fit absorbed; ``dof`` is the set's redundancy).

    Raises:
        IdentifiabilityError: too few poses would remain to determine the estimate.
    """
    names = stack.names
    kept = {name: np.arange(len(data.sets[name])) for name in names}
    history, stable, rounds = [], False, 0
    given = options.sigma is not None or options.fixed_sigma
    while True:
        rounds += 1
        sub = SetsData({name: data.sets[name].subset(kept[name]) for name in names})
        cal = fit_stack(stack, sub, options)
        per = set_calibrations(cal)
        new, rows = {}, 0.0
        for name in names:
            c = per[name]
            distance = _all_item_distances(c, sub.sets[name], data.sets[name])
            scale = c.sigma if given else _robust_sigma(c)
            new[name] = np.flatnonzero(distance.max(axis=1) <= options.outlier_threshold *
                                       max(scale, np.finfo(float).tiny))
        if all(np.array_equal(new[n], kept[n]) for n in names):
            stable = True
            break
        key = tuple(tuple(new[n]) for n in names)
        if key in history or rounds >= options.rejection_rounds:
            break
        for name in names:
            rows += len(new[name]) * per[name].result.residuals.size / max(len(kept[name]), 1)
        if rows <= cal.selection.rank + len(cal.result.nuisance):
            n = sum(len(d) for d in data.sets.values())
            source = data.sets[names[0]].source if len(names) == 1 else stack.setup.path
            raise IdentifiabilityError(
                f"outlier rejection would keep only {sum(len(v) for v in new.values())} of {n} poses, too few to "
                f"determine the {cal.selection.rank} seen directions of the robot errors.", path=source,
                hint="Most poses disagree with the model: check the setup and the measurement file, or use a robust "
                     "loss (--loss huber) without --reject.")
        history.append(tuple(tuple(kept[n]) for n in names))
        kept = new
    out = {}
    for name in names:
        n = len(data.sets[name])
        rejected = np.setdiff1d(np.arange(n), kept[name])
        out[name] = Rejection(kept[name], rejected, rounds, stable,
                              tuple(int(v) for v in np.asarray(data.sets[name].lines)[rejected]))
    return cal, out


@dataclass(frozen=True, eq=False)
class SetRun:
    """One measurement set of a :class:`Run`: what the fit says about it.

    Attributes:
        name: The set's name (a single ``[measurement]``: its kind).
        rig: The set's nominal rig (its candidates).
        data: The calibration data the estimate used (rejected poses left out).
        test: The held-out data, or None.
        calibration: The fit seen from this set: ``rig`` its estimated selection, ``result`` over ``[dk; nuisance]``
            of that rig (its block of the covariance), ``sigma`` its σ and how it was obtained.
        outliers: Outlying poses of the calibration data, in this set's σ.
        calibration_figures: Per-placement figures on the calibration data (a kind with placements), else None.
        testing: Figures on ``test`` (per placement, or :class:`~calib.runs.kinds.HeldOutResiduals`), or None.
        geometry: The estimated frames and points of the set's nuisance (empty for laser spots).
        fixed_links: ``(name, parent link, (4, 4) placement)`` of each estimated frame the calibrated URDF gets
            as a fixed link (markers, the tracked frame, the touching point); fixed to the ``tool`` frame when the
            chain appends one (:func:`calib.model.urdf_writer.on_tool_frame`).
        figures: Registration-only and calibrated figures (:func:`calib.runs.kinds.figure_rows`).
        split: Which input poses calibrated and which were held out.
        rejection: What outlier rejection dropped (``options.reject``), or None.
        workspace: The correction against its predicted error over the joint ranges
            (:func:`calib.analysis.workspace_check.workspace_check`), or None.
    """

    name: str
    rig: Rig
    data: object
    test: object | None
    calibration: SetFit
    outliers: PoseOutliers
    calibration_figures: tuple[PlacementRow, ...] | None
    testing: SetFigures | None
    geometry: KindGeometry
    fixed_links: tuple[tuple[str, str, np.ndarray], ...]
    figures: tuple[FigureRow, ...]
    split: Split
    rejection: Rejection | None = None
    workspace: WorkspaceCheck | None = None

    @property
    def result(self) -> CalibrationResult:
        """The fit seen from this set (``dk`` on :attr:`base`'s parameters, this set's nuisance)."""
        return self.calibration.result

    @property
    def base(self) -> Rig:
        """The set's rig of the estimated selection (``result.dk``'s layout)."""
        return self.calibration.rig

    @property
    def kind(self) -> str:
        return self.rig.kind

    @property
    def rejected_lines(self) -> tuple[int, ...]:
        """File lines of the poses outlier rejection dropped."""
        return () if self.rejection is None else self.rejection.lines

    @property
    def placements(self) -> dict[str, tuple[PlacementRow, ...]]:
        """``{"calibration": rows, "testing": rows}``: the per-placement figures of a kind with placements."""
        named = (("calibration", self.calibration_figures), ("testing", self.testing))
        return {name: f for name, f in named if f is not None and not isinstance(f, HeldOutResiduals)}


def set_run(name: str, rig: Rig, data, test, cal: SetFit, options: KindRunOptions, split: Split,
            rejection: Rejection | None = None) -> SetRun:
    """The block of set ``name`` from its view of the fit ``cal`` (:func:`set_calibrations`)."""
    base, result = cal.rig, cal.result
    observation = Problem(base, data).observation
    stacked = cal.calibration.observation
    outliers = pose_outliers(result, data, options.outlier_threshold, sigma=cal.sigma,
                             items=item_names_of(observation),
                             residuals=stacked.set_noise_residuals(cal.calibration.result.residuals)[name])
    placements = placement_figures(base, data, result.dk)
    testing = None
    if test is not None:
        testing = placement_figures(base, test, result.dk) or held_out_residuals(base, data, test, result)
    links = on_tool_frame(base, fixed_links_of(observation, result.nuisance_estimate))
    p = len(base.parameters)
    away = workspace_check(base, result.dk, result.covariance[:p, :p])
    if not away.determined:
        log.warning("measurement set %s: %s", name, away.sentence(capital=False))
    return SetRun(name, rig, data, test, cal, outliers, placements, testing,
                  geometry(observation, result.nuisance_estimate), tuple(links),
                  figure_rows(base, data, result, test, cal.sigma, split.test_source is None),
                  split, rejection, away)


@dataclass(frozen=True, eq=False)
class Run:
    """The outcome of :func:`calibrate`: one calibration from one measurement set or several.

    Attributes:
        stack: The nominal rigs of the setup's sets (the candidates; one set: :meth:`RigStack.of` its rig).
        options: The options.
        calibration: The fit of every set at once (:class:`~calib.runs.fit.Calibration`): gauge, base set,
            result over ``[dk; nuisance of every set]``, each set's σ and the prior's scale.
        sets: ``{set name: SetRun}`` in the setup's order.
        auto_selection: What ``preset = "auto"`` chose (:mod:`calib.analysis.auto_selection`), or None.

    With one set, ``run.data``, ``run.outliers``, ``run.figures``, ... are that set's (:attr:`only`).
    """

    stack: RigStack
    options: KindRunOptions
    calibration: Calibration
    sets: dict[str, SetRun]
    auto_selection: object | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.sets)

    @property
    def several(self) -> bool:
        """The run has more than one measurement set."""
        return len(self.sets) > 1

    @property
    def only(self) -> SetRun:
        """The run's one set.

        Raises:
            ValueError: the run has several sets (ask ``run.sets[NAME]``).
        """
        if self.several:
            raise ValueError(f"this run has {len(self.sets)} measurement sets ({', '.join(self.sets)}): "
                             "ask run.sets[NAME]")
        return next(iter(self.sets.values()))

    @property
    def rig(self) -> Rig | RigStack:
        """The nominal rig of a run of one set; the stack of a run of several."""
        return self.stack if self.several else self.only.rig

    @property
    def base(self) -> Rig | RigStack:
        """The rig of a run of one set (the stack of a run of several) whose parameters were estimated
        (``result.dk``'s layout)."""
        return self.calibration.rig if self.several else self.only.base

    @property
    def result(self) -> CalibrationResult:
        """The fit's result over ``[dk; every set's nuisance]``."""
        return self.calibration.result

    @property
    def converged(self) -> bool:
        """The estimator's stopping rule was met."""
        return self.calibration.converged

    @property
    def kind(self) -> str:
        """The measurement kind of a run of one set."""
        return self.only.kind

    # the one set's block, for a run of one set
    data = property(lambda self: self.only.data, doc="The one set's calibration data.")
    test = property(lambda self: self.only.test, doc="The one set's held-out data, or None.")
    outliers = property(lambda self: self.only.outliers, doc="The one set's outlying poses.")
    figures = property(lambda self: self.only.figures, doc="The one set's figure rows.")
    calibration_figures = property(lambda self: self.only.calibration_figures, doc="The one set's placements.")
    testing = property(lambda self: self.only.testing, doc="The one set's held-out figures, or None.")
    geometry = property(lambda self: self.only.geometry, doc="The one set's geometry.")
    fixed_links = property(lambda self: self.only.fixed_links, doc="The one set's estimated fixed links.")
    split = property(lambda self: self.only.split, doc="The one set's split.")
    rejection = property(lambda self: self.only.rejection, doc="The one set's rejection, or None.")
    rejected_lines = property(lambda self: self.only.rejected_lines, doc="The one set's rejected lines.")

    def all_fixed_links(self) -> list[tuple[str, str, np.ndarray]]:
        """Every set's estimated frames as fixed links of the calibrated URDF; a name two sets share gets its set's
        name in front (``tracker_m1``)."""
        counts: dict[str, int] = {}
        for s in self.sets.values():
            for link in s.fixed_links:
                counts[link[0]] = counts.get(link[0], 0) + 1
        return [(f"{s.name}_{n}" if counts[n] > 1 else n, parent, M)
                for s in self.sets.values() for n, parent, M in s.fixed_links]


def calibrate(stack: RigStack, data: SetsData, options: KindRunOptions = KindRunOptions(),
              test: dict[str, object] | None = None, auto_selection=None) -> Run:
    """Calibrate from every set of ``data``; evaluate on each set's ``test`` data, or on the poses
    ``options.test_fraction`` holds out of each set.

    Args:
        stack: The setup's rigs (:func:`calib.measurements.stack.build_stack`, or :meth:`RigStack.of` one rig).
        data: One data set per set.
        test: ``{set name: held-out data}`` of some of the sets.
        auto_selection: What ``preset = "auto"`` chose, carried to the outputs.

    Raises:
        MeasurementFileError: a held-out set its calibration set cannot evaluate (checked before the fit).
        InputError: a held-out set and a test fraction both, or a fraction that holds out nothing.
        IdentifiabilityError: the data cannot determine the selection (before the fit), or see fewer directions
            at the fitted robot than at the nominal one (:func:`~calib.analysis.rank_rule.refuse_moved_unseen`; nothing is
            written).
    """
    test = dict(test or {})
    train, held, splits = {}, {}, {}
    for name in stack.names:
        rig = stack.rigs[name]
        train[name], t, splits[name] = split_data(rig, data.sets[name], options, test.get(name))
        if t is not None:
            check_held_out(rig, train[name], t)
            held[name] = t
    train = SetsData(train)
    rejections: dict[str, Rejection] = {}
    if options.reject:
        cal, rejections = fit_rejecting(stack, train, options)
        train = SetsData({name: d.subset(rejections[name].kept) for name, d in train.sets.items()})
    else:
        cal = fit_stack(stack, train, options)
    refuse_moved_unseen(stack, train, cal)
    per = set_calibrations(cal)
    sets = {name: set_run(name, stack.rigs[name], train.sets[name], held.get(name), per[name], options,
                          splits[name], rejections.get(name)) for name in stack.names}
    return Run(stack, options, cal, sets, auto_selection)


def calibrate_kind(rig: Rig, data, options: KindRunOptions = KindRunOptions(), test=None,
                   auto_selection=None) -> Run:
    """:func:`calibrate` of one data set on one rig (a stack of one, the set named after its table)."""
    stack = RigStack.of(rig)
    name = stack.names[0]
    return calibrate(stack, SetsData({name: data}), options, None if test is None else {name: test},
                     auto_selection)


__all__ = ["Run", "SetRun", "calibrate", "calibrate_kind", "fit_stack", "fit_rejecting", "set_calibrations",
           "set_run"]
