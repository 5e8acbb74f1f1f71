"""Identifiability and predicted accuracy of a design: what the poses of every measurement set determine of the
robot, each set alone and all together (`calib analyze`).

A kind measures the robot against unknowns of its own (socket centres, a tracker's pose, planes). What a set's data
can estimate of the robot is what is left of the robot's columns once the nuisance columns are projected out
(:func:`calib.analysis.gauge._projected_robot_block`) and the gauge (the origins a base motion reproduces,
:func:`calib.analysis.gauge.gauge_names`) is dropped. On that matrix :func:`design` gives the rank rule, the base
set, the null directions and the observability indices of :mod:`calib.analysis.identifiability`; laser spots, with
no nuisance and no gauge, give exactly the spots analysis.

**Several sets** stack (:class:`calib.measurements.stack.StackedObservation`): each set's rows divided by its
setup σ, then all of them multiplied by the first set's σ, so that the figures read in the first set's units
(metres at its noise; the rank rule, which compares each direction's predicted std with its prior scale, does not
depend on that choice). Every set keeps its nuisance, which is projected out, and a parameter is gauge only when
every set's nuisance absorbs it. :func:`analyze_design` analyses each set alone, then all together; one set is a
stack of one and has one case.

**The predicted held-out figure** (Cramér–Rao) of each set of a case: with ``C = σ² (A_bᵀ A_b)⁻¹`` the covariance
of the case's base set (scaled units) and ``A_ref`` the set's projected Jacobian at held-out poses of its kind
(their own nuisance re-fitted, as sockets' held-out placements are scored; the other kinds' "re-registered" figure),
the RMS model error of the set's held-out residual rows is ``sqrt(trace(A_ref,b C A_ref,bᵀ) / m_ref)`` [m; a kind's
angle rows count in metres through its ``σ / σ_angle`` weight]. It is the model's error alone, without the held-out
measurements' own noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.analysis.gauge import _projected_robot_block, gauge_names
from calib.analysis.identifiability import AnalysisOptions, IdentifiabilityReport, analyze_matrix
from calib.analysis.rank_rule import Verdict, verdict
from calib.measurements.kinds import candidate_poses, kind_of
from calib.measurements.kinds import observe as observe_kind
from calib.measurements.stack import RigStack, SetsData
from calib.model.rig import Rig
from calib.threads import single_threaded

ALL = "all"
"""The name of the case that stacks every set (of several)."""


@dataclass(frozen=True)
class Design:
    """The robot columns a design determines, gauge dropped and nuisance projected out.

    Attributes:
        rig: The rig (one set) or the stack (several) with the non-gauge parameters as its selection (the columns
            of ``A``).
        A: (r, p_free) [m per scaled unit]: ``Q2ᵀ (I - P_nu) J_robot · scales`` (rows compressed, figures kept).
        gauge: The parameters dropped as the gauge.
        n_poses: Poses of the data (every set's).
        n_rows: Measurement rows of the data.
        n_nuisance: The nuisance parameters projected out.
        sigma: The noise per row [m] the rows are in (one set: its setup σ; several: the first set's).
    """

    rig: Rig | RigStack
    A: np.ndarray
    gauge: tuple[str, ...]
    n_poses: int
    n_rows: int
    n_nuisance: int
    sigma: float


def _free(rig: Rig | RigStack, keep: list[int]):
    """``rig`` with the parameters ``keep`` (indices) as its selection."""
    if len(keep) == len(rig.parameters):
        return rig
    return rig.with_parameters(rig.parameter_set("custom", tuple(rig.parameters.names[i] for i in keep),
                                                 error_model=rig.parameters.error_model))


def design(stack: RigStack, data: SetsData, options: AnalysisOptions = AnalysisOptions()) -> Design:
    """The projected, prior-scaled Jacobian of ``data`` (one data set per set) at the nominal robot.

    Args:
        stack: The sets' rigs; their selection is the candidate set.
        data: The poses and what each kind needs of them (labels; the measured values are not used).
        options: The scales (default: the setup's prior).
    """
    if len(stack.names) == 1:  # one set: its kind's rows, in its units
        target, set_data = stack.rigs[stack.names[0]], data.sets[stack.names[0]]
        observation = observe_kind(target, set_data)
        sigma, weight = float(observation.sigma), 1.0
    else:  # several: whitened by each set's σ, then in the first set's units
        target, observation = stack, stack.observe(data)
        sigma = weight = next(iter(observation.sigmas.values()))
    p = len(target.parameters)
    _, J = observation.evaluate(np.zeros(p), observation.nuisance.initial)
    J = np.array(J, dtype=float) * weight
    J[:, :p] *= options.scales(target)
    gauge = gauge_names(target)
    keep = [i for i, name in enumerate(target.parameters.names) if name not in set(gauge)]
    A = J[:, :p] if J.shape[1] == p else _projected_robot_block(J, p)[0]
    return Design(_free(target, keep), A[:, keep], gauge, len(data), observation.n_data, len(observation.nuisance),
                  sigma)


@dataclass(frozen=True)
class Prediction:
    """The predicted held-out figure of one set (module docstring).

    Attributes:
        rms: Predicted RMS model error of the set's held-out residual rows [m]; inf when the base set is empty.
        reference_poses: Held-out poses of the prediction.
    """

    rms: float
    reference_poses: int

    def as_dict(self) -> dict:
        return {"held_out_rms_m": self.rms if math.isfinite(self.rms) else None,
                "reference_poses": self.reference_poses,
                "rule": "Cramér-Rao of the base set; reference poses' nuisance re-fitted; model error only"}


@dataclass(frozen=True)
class Case:
    """What one case (a set alone, or every set together) determines, and how well.

    Attributes:
        name: The set's name, or :data:`ALL`.
        sets: The sets of the case, in the setup's order.
        kinds: ``{set name: kind}`` of those sets.
        report: The rank rule's report over the non-gauge parameters (:class:`IdentifiabilityReport`).
        gauge: The parameters fixed as the gauge.
        n_nuisance: Nuisance parameters projected out (every set's).
        n_candidates: The selection before the gauge is dropped.
        predicted: ``{set name: Prediction}`` of the case's sets; empty without reference poses.
        verdict: What the rank rule of `calib run` says of these data before its fit
            (:func:`calib.analysis.rank_rule.verdict`): whether it would fit them, and why not.
    """

    name: str
    sets: tuple[str, ...]
    kinds: dict[str, str]
    report: IdentifiabilityReport
    gauge: tuple[str, ...]
    n_nuisance: int
    n_candidates: int
    predicted: dict[str, Prediction]
    verdict: Verdict | None = None

    @property
    def kind(self) -> str:
        """The case's kind, or its sets' kinds joined by ``" + "``."""
        return " + ".join(dict.fromkeys(self.kinds.values()))

    @property
    def predicted_rms(self) -> float | None:
        """The predicted held-out RMS [m] of a one-set case (None for several sets, or without a prediction)."""
        return next(iter(self.predicted.values())).rms if len(self.sets) == 1 and self.predicted else None

    def to_text(self) -> str:
        """The report's lines, after one line of what was projected out, and the prediction."""
        what = (f"measurement kind {self.kind}" if len(self.sets) == 1 else
                "measurement sets " + " + ".join(f"{n} ({k})" for n, k in self.kinds.items()) + " together")
        head = (f"{what}: {self.n_candidates} candidate parameters, {len(self.gauge)} fixed as the gauge, "
                f"{self.n_nuisance} nuisance parameters projected out")
        lines = [head, self.report.to_text()]
        if self.predicted:
            n_ref = {p.reference_poses for p in self.predicted.values()}
            ref = f"{n_ref.pop()} reference poses" if len(n_ref) == 1 else "reference poses of each set"
            figures = ", ".join((f"{name} " if len(self.sets) > 1 else "") + f"{1e3 * p.rms:.4g} mm"
                                for name, p in self.predicted.items())
            lines.append("predicted held-out RMS model error (Cramér-Rao on the base set, what the poses leave to "
                         f"the prior at its scale, {ref}, nuisance re-fitted): {figures} per residual row, the noise not "
                         "included (calib run's predicted RMS adds it, in the kind's own measure)")
        if self.verdict is not None:
            lines.append(self.verdict.to_text())
        return "\n".join(lines)

    def as_dict(self) -> dict:
        """JSON-ready: the case, its sets (``members``) and kind(s), the gauge and nuisance counts, the report, and the predictions (one set:
        also ``predicted``, its one prediction)."""
        doc = {"case": self.name, "members": list(self.sets), "kind": self.kind, "n_candidates": self.n_candidates,
               "gauge": list(self.gauge), "n_nuisance": self.n_nuisance, **self.report.as_dict()}
        if self.predicted:
            doc["predicted_sets"] = {name: p.as_dict() for name, p in self.predicted.items()}
            if len(self.sets) == 1:
                doc["predicted"] = next(iter(self.predicted.values())).as_dict()
        if self.verdict is not None:
            doc["run_rank_rule"] = self.verdict.as_dict()
        return doc


@dataclass(frozen=True)
class DesignAnalysis:
    """What the design of every set determines: each set alone, then all of them together.

    Attributes:
        sets: ``{set name: (kind, poses)}`` in the setup's order.
        alone: Each set alone, when there are several (empty for one set).
        joint: Every set together (one set: the set).
    """

    sets: dict[str, tuple[str, int]]
    alone: tuple[Case, ...]
    joint: Case

    @property
    def cases(self) -> tuple[Case, ...]:
        """Each set alone, then all together (one set: its one case)."""
        return (*self.alone, self.joint)

    def to_text(self) -> str:
        """Several sets: a table of every case (rank and each set's predicted held-out figure), then the joint case's
        report; one set: that set's report."""
        if not self.alone:
            return self.joint.to_text()
        names = list(self.sets)
        header = ["case", "rank", *(f"{n} [mm]" for n in names)]
        rows = [[c.name, f"{c.report.rank} of {c.report.n_parameters}",
                 *(f"{1e3 * c.predicted[n].rms:.4g}" if n in c.predicted else "-" for n in names)]
                for c in self.cases]
        widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
        table = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in [header, *rows]]
        sets = ", ".join(f"{n} ({k}, {m} poses)" for n, (k, m) in self.sets.items())
        return "\n".join([f"measurement sets: {sets}. Each set alone and all together: the rank of the robot errors "
                          "after the gauge and every set's nuisance, and the predicted held-out RMS model error of "
                          "each set's residual rows (Cramér-Rao on the base set, what the poses leave to the prior "
                          "at its scale, nuisance re-fitted; - where the case has no data of the set):", *table, "",
                          "all together:", self.joint.to_text()])

    def as_dict(self) -> dict:
        """The joint case's keys at the top (one set: that set's analysis), then ``sets`` (each set's kind and poses)
        and ``cases``: each set alone, then all together (one set: its one case)."""
        return {**self.joint.as_dict(), "sets": {n: {"kind": k, "poses": m} for n, (k, m) in self.sets.items()},
                "cases": [c.as_dict() for c in self.cases]}


def base_covariance(d: Design, report: IdentifiabilityReport) -> tuple[list[int], np.ndarray]:
    """Columns of the base set in ``d.A`` and their covariance ``σ² (A_bᵀ A_b)⁻¹`` [scaled units²]."""
    names = d.rig.parameters.names
    cols = [names.index(n) for n in report.base]
    if not cols:
        return cols, np.zeros((0, 0))
    _, s, Vt = np.linalg.svd(d.A[:, cols], full_matrices=False)
    X = Vt.T / s
    return cols, report.noise_sigma**2 * (X @ X.T)


def predicted_rms(d: Design, report: IdentifiabilityReport, reference: Design) -> float:
    """RMS model error [m] of ``reference``'s residual rows predicted from ``d``'s base-set covariance, and from the
    prior on the directions ``d`` leaves to it.

    ``reference`` is one set's design; its columns are matched to ``d``'s by name (a parameter the reference does
    not have, off its chain or in its own gauge, moves its rows by nothing). The base set's Cramér-Rao covariance
    covers the directions ``d`` sees. A direction it does not see (its null space, from ``report.rank`` on: what the
    rank rule leaves to the prior) keeps an error of one scaled unit (the analysis' length and angle scales, the
    default prior's 10 mm and 1 deg), which moves the reference's rows by their response to it: nothing for the
    re-parameterisations of a redundant selection, which no pose sees, but the full unit for a direction that few
    poses miss and other poses see (a tracker's three poses), where the base set alone would predict as if that
    error did not exist.
    """
    cols, C = base_covariance(d, report)
    if not cols:
        return math.inf
    names = reference.rig.parameters.names
    R = np.zeros((reference.A.shape[0], d.A.shape[1]))  # the reference's rows on d's columns [m per scaled unit]
    for j, name in enumerate(d.rig.parameters.names):
        if name in names:
            R[:, j] = reference.A[:, names.index(name)]
    B = R[:, cols]
    left = 0.0
    if report.rank < d.A.shape[1]:
        null = np.linalg.svd(d.A, full_matrices=True)[2][report.rank:]  # (p - rank, p), unit vectors
        left = float(np.sum((R @ null.T) ** 2))
    return float(np.sqrt((np.sum((B @ C) * B) + left) / reference.n_rows))  # trace(B C Bᵀ) + the prior's share


def sample_design_data(rig: Rig, n: int, rng: np.random.Generator):
    """``n`` poses valid for the rig's kind and their noise-free data on the nominal robot (the kind's
    ``sample_poses`` and ``simulate_set``)."""
    kind = kind_of(rig)
    zero = np.zeros(len(rig.parameters))
    return kind.simulate_set(rig, kind.sample_poses(rig, n, rng), zero, rng, False)[0]


def sample_sets(stack: RigStack, n: int | dict[str, int], rng: np.random.Generator) -> SetsData:
    """For every set in the setup's order, ``n`` (or ``n[name]``) poses valid for its kind and their noise-free
    nominal data (:func:`sample_design_data`), all drawn from ``rng``."""
    return SetsData({name: sample_design_data(rig, n[name] if isinstance(n, dict) else n, rng)
                     for name, rig in stack.rigs.items()})


def candidate_sets(stack: RigStack, n: int | dict[str, int], rng: np.random.Generator,
                   options: dict[str, dict[str, float]] | None = None) -> SetsData:
    """For every set in the setup's order, ``n`` (or ``n[name]``) candidate poses of its kind for ``calib poses``
    (:func:`calib.measurements.kinds.candidate_poses`, with ``options[name]`` of its pool options) and their
    noise-free nominal data, all drawn from ``rng``."""
    options = options or {}
    out = {}
    for name, rig in stack.rigs.items():
        q = candidate_poses(rig, n[name] if isinstance(n, dict) else n, rng, options.get(name))
        out[name] = kind_of(rig).simulate_set(rig, q, np.zeros(len(rig.parameters)), rng, False)[0]
    return SetsData(out)


def _measured(stack: RigStack) -> str:
    words = [getattr(kind_of(rig), "MEASURED", "the measurements") for rig in stack.rigs.values()]
    return " and ".join(dict.fromkeys(words))


def analyze_case(stack: RigStack, data: SetsData, options: AnalysisOptions = AnalysisOptions(),
                 reference: SetsData | None = None, name: str | None = None) -> Case:
    """Identifiability of the stack's selection from ``data`` (one data set per set of ``stack``), gauge fixed and
    every set's nuisance projected out, with each set's predicted held-out figure on ``reference`` when given.

    Args:
        stack: The sets of the case; their selection is the candidate set.
        data: The design (poses and labels; measured values unused).
        options: The rank rule; its ``noise_sigma`` replaces the rows' σ when given.
        reference: Held-out poses of each set's kind, for the predictions (sets it lacks get none).
        name: The case's name (default: the set's, or :data:`ALL`).
    """
    d = design(stack, data, options)
    sigma = d.sigma if options.noise_sigma is None else options.noise_sigma
    rows_per_pose = max(1, d.n_rows // max(d.n_poses, 1))
    p = len(d.rig.parameters)
    fewest = math.ceil((p + d.n_nuisance) / rows_per_pose) if d.A.shape[0] < p else None
    report = analyze_matrix(d.A, d.rig, d.n_poses, d.n_rows, sigma, options, fewest, _measured(stack))
    predicted = {}
    for set_name in stack.names:
        if reference is not None and set_name in reference.sets:
            one = stack.subset((set_name,))
            ref = design(one, SetsData({set_name: reference.sets[set_name]}), options)
            predicted[set_name] = Prediction(predicted_rms(d, report, ref), len(reference.sets[set_name]))
    names = stack.names
    return Case(name or (names[0] if len(names) == 1 else ALL), names, dict(stack.kinds), report, d.gauge,
                d.n_nuisance, len(stack.parameters), predicted, verdict(stack, data))


@single_threaded
def analyze_design(stack: RigStack, data: SetsData, options: AnalysisOptions = AnalysisOptions(),
                   reference: SetsData | None = None) -> DesignAnalysis:
    """Each set alone (when there are several), then every set together (:func:`analyze_case`).

    Args:
        stack: The sets' rigs (:meth:`RigStack.of` for one rig); their selection is the candidate set.
        data: One design per set (poses and labels; measured values unused).
        options: The rank rule and the scales.
        reference: Held-out poses of each set's kind, for the predictions.
    """
    alone = ()
    if len(stack.names) > 1:
        alone = tuple(analyze_case(stack.subset((name,)), SetsData({name: data.sets[name]}), options, reference)
                      for name in stack.names)
    sets = {name: (rig.kind, len(data.sets[name])) for name, rig in stack.rigs.items()}
    return DesignAnalysis(sets, alone, analyze_case(stack, data, options, reference))


__all__ = ["ALL", "Case", "Design", "DesignAnalysis", "Prediction", "analyze_case", "analyze_design",
           "base_covariance", "candidate_sets", "design", "predicted_rms", "sample_design_data", "sample_sets"]
