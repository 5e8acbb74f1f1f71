"""The paper's simulated study on a rig, as one typed :class:`StudyRun`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from calib.analysis.auto_selection import BaseSelection
from calib.model.noise import NoiseModel
from calib.model.rig import Rig
from calib.study.figures import StudyFigures, aggregate
from calib.study.trials import StudyOptions, Trial, run_study


@dataclass(frozen=True, eq=False)
class StudyRun:
    """The outcome of :func:`paper_study`.

    Attributes:
        rig: The rig studied.
        options: The study's options.
        noise: The camera noise of Table IV (the options' or the setup's).
        trials: Every trial, in seed order.
        figures: Tables II-IV: the one trial's, or aggregated over the trials
            (:func:`calib.study.figures.aggregate`).
        selection: What ``preset = "auto"`` chose; None for other presets.
    """

    rig: Rig
    options: StudyOptions
    noise: NoiseModel
    trials: tuple[Trial, ...]
    figures: StudyFigures
    selection: BaseSelection | None = None

    @property
    def aggregated(self) -> bool:
        """True when ``figures`` combines several trials (numbers are then :class:`~calib.study.figures.Spread`)."""
        return len(self.trials) > 1

    @property
    def paper(self) -> bool:
        """True when the rig is the paper's, so that its published figures compare."""
        return self.rig.is_paper_model

    @property
    def largest_case(self) -> int:
        """Calibration poses of the largest case, whose ``lm`` estimate of the first trial is the calibration."""
        return max(self.options.cases)

    @property
    def first(self) -> Trial:
        """The first trial, whose largest-case estimate is the calibrated URDF's."""
        return self.trials[0]


def paper_study(rig: Rig, options: StudyOptions = StudyOptions(), progress: Callable[[int], None] | None = None,
                selection: BaseSelection | None = None) -> StudyRun:
    """The paper's Section V on ``rig`` (see :mod:`calib.study.trials`).

    Args:
        rig: The rig.
        options: Seeds, trials, poses, cases, errors, noise and EKF settings.
        progress: Called with the number of cases completed, as work completes.
        selection: What ``preset = "auto"`` chose for ``rig``, carried to the outputs.
    """
    trials = tuple(run_study(rig, options, progress))
    figures = trials[0].figures if len(trials) == 1 else aggregate([t.figures for t in trials])
    noise = rig.setup.noise if options.noise is None else options.noise
    return StudyRun(rig, options, noise, trials, figures, selection)
