"""The paper's simulation study (Section V), for any rig.

One trial: draw 150 measurable poses for the actual robot (paper errors by
default), split them into the paper's six cases (10/140 ... 150/0), and compute

* Table II: distances before calibration (nominal model vs true spots);
* Table III: noise-free estimation: iterations, time and max |dk - dk_true| for
  Gauss-Newton (the paper's LSE), the damped LM and the paper's EKF;
* Table IV: with noise, distances after calibration against the noise-free true
  spots on the calibration and testing sets, for the damped LM, Gauss-Newton and
  the EKF, beside the Cramér-Rao prediction.

Every figure is a typed record of :mod:`calib.study.figures`. ``run_study``
repeats trials over seeds (optionally in parallel processes);
:func:`calib.study.figures.aggregate` combines them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from calib.threads import single_thread
from calib.workers import map_in_processes
from calib.analysis.accuracy import distance_stats, predicted_mean
from calib.estimators import CalibrationResult, EKFOptions, GaussNewtonOptions, LMOptions, calibrate
from calib.measurements.dataset import MeasurementSet
from calib.model.noise import NoiseModel
from calib.study.figures import (BeamStats, NoiseFreeFit, NoisyFit, SetDistances, SetMeans, StudyCase,
                                 StudyFigures, beam_stats_mm)
from calib.measurements.kinds.laser_screen import laser_screen
from calib.study.paper_figures import CASES
from calib.model.rig import Rig, load_rig
from calib.measurements.simulation import make_errors, sample_poses

METHODS_NOISE_FREE = ("lse", "lm", "ekf")
METHODS_NOISY = ("lm", "lse", "ekf")


@dataclass(frozen=True)
class StudyOptions:
    """Options of the simulated study.

    Attributes:
        seed: Seed of the first trial; trial k uses ``seed + k``.
        trials: Number of trials (seeds).
        jobs: Parallel worker processes for the trials.
        n_poses: Poses drawn per trial (paper: 150).
        cases: Calibration-set sizes (paper: 10, 30, 50, 70, 100, 150).
        errors: True errors: ``"paper"``, ``"random"`` or ``"none"``.
        noise: Camera noise of Table IV; None = the setup's noise model.
        ekf: EKF settings (default: the paper's Q = R = 1e-4 I).
    """

    seed: int = 0
    trials: int = 1
    jobs: int = 1
    n_poses: int = 150
    cases: tuple[int, ...] = CASES
    errors: str = "paper"
    noise: NoiseModel | None = None
    ekf: EKFOptions = field(default_factory=EKFOptions)


@dataclass(frozen=True)
class Trial:
    """One trial: its figures, and the arrays behind the plots and the calibrated URDF.

    Attributes:
        seed: The trial's seed.
        figures: Tables II-IV of this trial.
        dk_true: (p,) true errors [m, rad].
        estimate: (p,) noisy estimate of the largest case (damped least squares, ``lm``) [m, rad].
        std: (p,) its standard deviations [m, rad].
        measurements: All poses of the trial with their noisy spots.
    """

    seed: int
    figures: StudyFigures
    dk_true: np.ndarray
    estimate: np.ndarray
    std: np.ndarray
    measurements: MeasurementSet


def run_trial(rig: Rig, seed: int, options: StudyOptions = StudyOptions(),
              progress: Callable[[int], None] | None = None) -> Trial:
    """One trial of the study on ``rig`` with ``seed``."""
    with single_thread():
        return _run_trial(rig, seed, options, progress or (lambda n: None))


def _estimator_options(method: str, options: StudyOptions) -> EKFOptions | None:
    return options.ekf if method == "ekf" else None


def _run_trial(rig: Rig, seed: int, options: StudyOptions, progress: Callable[[int], None]) -> Trial:
    rng = np.random.default_rng(seed)
    noise = rig.setup.noise if options.noise is None else options.noise
    dk_true = make_errors(rig, options.errors, rng)
    q = sample_poses(rig, options.n_poses, rng, dk_true=dk_true)
    true_spots = laser_screen(rig).spots(q, dk_true)
    noisy = MeasurementSet(rig.joint_names, rig.frame_names, q, true_spots + noise.sample(rng, true_spots.shape))
    clean = MeasurementSet(rig.joint_names, rig.frame_names, q, true_spots)
    sigma = noise.sigma if noise.sigma > 0 else None
    cases, last = [], None
    _warm_up(rig, clean.subset(np.arange(min(options.cases))), options)
    for n in options.cases:
        before = _distances(rig, laser_screen(rig).spots(q, check=False), true_spots, n)
        noise_free = _noise_free_fits(rig, clean.subset(np.arange(n)), dk_true, options)
        noisy_fits, last = _noisy_fits(rig, noisy, true_spots, n, sigma, options)
        predicted = SetMeans(_mm(rig, predicted_mean(rig, q[:n], last.estimate, last.covariance)),
                             _mm(rig, predicted_mean(rig, q[n:], last.estimate, last.covariance)))
        cases.append(StudyCase(n, before, noise_free, noisy_fits, predicted))
        progress(1)
    return Trial(seed, StudyFigures(tuple(cases)), dk_true, last.estimate, last.std, noisy)


def _distances(rig: Rig, spots: np.ndarray, true_spots: np.ndarray, n: int) -> SetDistances:
    """Distances to the true spots on the first ``n`` poses (calibration) and the rest (testing)."""
    return SetDistances(_stats_mm(rig, spots[:n], true_spots[:n]), _stats_mm(rig, spots[n:], true_spots[n:]))


def _warm_up(rig: Rig, clean: MeasurementSet, options: StudyOptions) -> None:
    """Run every estimator once, for two iterations, before any is timed.

    The first call of an estimator in a process pays for lazy imports and first-use
    set-up (about 0.15 s for ``lm``, whose scipy solver loads then); Table III's times
    are of the estimation alone.
    """
    capped = {"lse": GaussNewtonOptions(max_iterations=2), "lm": LMOptions(max_nfev=2),
              "ekf": dataclasses.replace(options.ekf, max_iterations=2)}
    for method in METHODS_NOISE_FREE:
        calibrate(rig, clean, method, options=capped[method])


def _noise_free_fits(rig: Rig, clean: MeasurementSet, dk_true: np.ndarray,
                     options: StudyOptions) -> dict[str, NoiseFreeFit]:
    """Table III: every estimator on the noise-free calibration spots."""
    fits = {}
    for method in METHODS_NOISE_FREE:
        r = calibrate(rig, clean, method, options=_estimator_options(method, options))
        fits[method] = NoiseFreeFit(r.iterations, r.wall_time, r.converged, r.stop_reason,
                                    float(np.max(np.abs(r.estimate - dk_true))))
    return fits


def _noisy_fits(rig: Rig, noisy: MeasurementSet, true_spots: np.ndarray, n: int, sigma: float | None,
                options: StudyOptions) -> tuple[dict[str, NoisyFit], CalibrationResult]:
    """Table IV: every estimator on the first ``n`` noisy poses; also the ``lm`` result."""
    data = noisy.subset(np.arange(n))
    fits, lm = {}, None
    for method in METHODS_NOISY:
        r = calibrate(rig, data, method, sigma=sigma, options=_estimator_options(method, options))
        after = _distances(rig, laser_screen(rig).spots(noisy.q, r.estimate, check=False), true_spots, n)
        fits[method] = NoisyFit(after, r.iterations, r.wall_time, r.converged, r.stop_reason)
        lm = r if method == "lm" else lm
    return fits, lm


def _stats_mm(rig: Rig, a: np.ndarray, b: np.ndarray) -> dict[str, BeamStats]:
    return beam_stats_mm(distance_stats(a, b, rig.frame_names))


def _mm(rig: Rig, values: np.ndarray) -> dict[str, float]:
    return {l: float(v * 1e3) for l, v in zip(rig.frame_names, values)}


def _trial_in_process(task: tuple[str, str | None, int, StudyOptions]) -> Trial:
    """One trial in a worker process: (URDF path, setup path, seed, options)."""
    urdf, setup, seed, options = task
    return run_trial(load_rig(urdf, setup), seed, options)


def run_study(rig: Rig, options: StudyOptions = StudyOptions(),
              progress: Callable[[int], None] | None = None) -> list[Trial]:
    """All trials, in seed order. ``progress(k)`` is called as work completes (units: cases)."""
    progress = progress or (lambda n: None)
    seeds = [options.seed + k for k in range(options.trials)]
    if options.jobs <= 1 or options.trials == 1:
        return [run_trial(rig, s, options, progress) for s in seeds]
    urdf = str(rig.robot.path)
    setup = str(rig.setup.path) if rig.setup.path else None
    return map_in_processes(_trial_in_process, [(urdf, setup, s, options) for s in seeds], options.jobs,
                            on_result=lambda _: progress(len(options.cases)))
