"""What each measurement set determines alone, and what all of them determine together (`calib analyze` on a
setup of several ``[measurement.NAME]`` sets, docs/fusion.md).

For every case, one set alone and then all of them stacked (:class:`calib.measurements.stack.StackedObservation`,
each set weighed by its setup σ), it gives the rank of the robot errors once the gauge is fixed and every set's
nuisance projected out (:func:`calib.analysis.gauge.select_base`), and the Cramér-Rao prediction of how far each
set's measured frames (the lasers, the marker's link, ...) would be from the truth after that case's
calibration (:func:`calib.analysis.frame_error.predicted_frame_error` at the set's poses). The covariance is the
fit's, prior included, at the nominal robot; a parameter the case does not estimate (not on its chains, or part of
its gauge) keeps the prior's uncertainty.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.analysis.frame_error import predicted_frame_error
from calib.analysis.gauge import select_base, without_gauge
from calib.estimators.problem import Problem
from calib.estimators.result import covariance
from calib.measurements.stack import RigStack, SetsData
from calib.model.prior import Prior

ALL = "all"
"""The name of the case that stacks every set."""


@dataclass(frozen=True)
class SetsCase:
    """One case of :func:`analyze_sets`.

    Attributes:
        name: The set's name, or :data:`ALL`.
        sets: The sets calibrated together in this case.
        rank: Rank of the robot errors once the gauge is fixed and the nuisance projected out.
        candidates: Selected robot errors not fixed as gauge.
        gauge: Parameters fixed at nominal as the gauge.
        frame_error: ``{set name: predicted RMS distance of its frames to the truth}`` at its poses [m].
    """

    name: str
    sets: tuple[str, ...]
    rank: int
    candidates: int
    gauge: tuple[str, ...]
    frame_error: dict[str, float]

    def as_dict(self) -> dict:
        return {"case": self.name, "sets": list(self.sets), "rank": self.rank, "candidates": self.candidates,
                "gauge": list(self.gauge), "predicted_frame_error_mm": {k: 1e3 * v for k, v in self.frame_error.items()}}


def case_covariance(stack: RigStack, data: SetsData) -> tuple[RigStack, np.ndarray, object]:
    """The non-gauge stack of ``stack``'s sets, the (p, p) covariance of its errors [m², rad²] at the nominal
    robot (prior included, each set at its setup σ), and the gauge selection."""
    selection = select_base(stack, data)
    free = without_gauge(stack)
    problem = Problem(free, data, prior=Prior.from_spec(free), sigma=1.0)
    _, J = problem.evaluate(problem.x0)
    p = len(free.parameters)
    return free, covariance(J, 1.0)[:p, :p], selection


def frame_covariance(rig, free: RigStack, C: np.ndarray) -> np.ndarray:
    """(p_set, p_set) the covariance of a set rig's errors: the case's where it estimates them, else the prior's."""
    names = rig.parameters.names
    out = np.diag(Prior.from_spec(rig).sigma ** 2)
    where = [i for i, n in enumerate(names) if n in free.parameters]
    cols = [free.parameters.index(names[i]) for i in where]
    out[np.ix_(where, where)] = C[np.ix_(cols, cols)]
    return out


def analyze_sets(stack: RigStack, data: SetsData) -> tuple[SetsCase, ...]:
    """Each set alone, then all together: rank and predicted frame errors (see the module docstring)."""
    cases = [(name, (name,)) for name in stack.names] + [(ALL, stack.names)]
    out = []
    for name, members in cases:
        sub = stack.subset(members)
        free, C, selection = case_covariance(sub, SetsData({m: data.sets[m] for m in members}))
        errors = {}
        for target, rig in stack.rigs.items():
            q = data.sets[target].q
            errors[target] = predicted_frame_error(rig, q, np.zeros(len(rig.parameters)), frame_covariance(rig, free, C))
        out.append(SetsCase(name, members, selection.rank, len(free.parameters), selection.gauge, errors))
    return tuple(out)


def sets_text(cases: tuple[SetsCase, ...], poses: dict[str, int]) -> str:
    """The cases as a plain-text table: one row per case, one predicted-error column per set [mm]."""
    names = list(poses)
    header = ["case", "rank", *(f"{n} frames [mm]" for n in names)]
    rows = [[c.name, f"{c.rank} of {c.candidates}", *(f"{1e3 * c.frame_error[n]:.3f}" for n in names)] for c in cases]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in [header, *rows]]
    sets = ", ".join(f"{n} ({k} poses)" for n, k in poses.items())
    return "\n".join([f"measurement sets: {sets}; rank of the robot errors after the gauge and every set's nuisance, "
                      "and the predicted RMS distance of each set's frames to the truth after calibrating from each "
                      "case (Cramér-Rao, prior included; errors a case does not estimate keep the prior's 10 mm / "
                      "1 deg):", *lines])


__all__ = ["ALL", "SetsCase", "analyze_sets", "case_covariance", "sets_text"]
