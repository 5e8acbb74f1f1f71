"""The paper's simulation study (Section V), for any rig.

One trial: draw 150 measurable poses for the actual robot (paper errors by
default), split them into the paper's six cases (10/140 ... 150/0), and compute

* Table II: distances before calibration (nominal model vs true spots);
* Table III: noise-free estimation: iterations, time and max |dk - dk_true| for
  Gauss-Newton (the paper's LSE), the damped LM and the paper's EKF;
* Table IV: with noise, distances after calibration against the noise-free true
  spots on the calibration and testing sets, for LSE (damped least squares),
  Gauss-Newton and EKF, beside the Cramér-Rao prediction.

``run_study`` repeats trials over seeds (optionally in parallel processes) and
aggregates every figure as mean and standard deviation.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from calib.threads import single_thread
from calib.analysis.accuracy import distance_stats, predicted_mean
from calib.estimators import EKFOptions, calibrate
from calib.measurements.dataset import MeasurementSet
from calib.model.noise import NoiseModel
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
class TrialOutput:
    """One trial: JSON-ready figures plus arrays for plots and the calibrated URDF.

    Attributes:
        seed: The trial's seed.
        figures: Tables II-IV as nested dicts (distances in mm, times in s).
        dk_true: (p,) true errors [m, rad].
        estimate: (p,) noisy estimate of the largest case (damped least squares) [m, rad].
        std: (p,) its standard deviations [m, rad].
        measurements: All poses of the trial with their noisy spots.
    """

    seed: int
    figures: dict
    dk_true: np.ndarray
    estimate: np.ndarray
    std: np.ndarray
    measurements: MeasurementSet


def _stats_mm(rig: Rig, a: np.ndarray, b: np.ndarray) -> dict:
    return distance_stats(a, b, rig.laser_names).as_dict(1e-3)


def _mm(rig: Rig, values: np.ndarray) -> dict:
    return {l: float(v * 1e3) for l, v in zip(rig.laser_names, values)}


def run_trial(rig: Rig, seed: int, options: StudyOptions = StudyOptions(),
              progress: Callable[[int], None] | None = None) -> TrialOutput:
    """One trial of the study on ``rig`` with ``seed``."""
    with single_thread():
        return _run_trial(rig, seed, options, progress or (lambda n: None))


def _run_trial(rig: Rig, seed: int, options: StudyOptions, progress: Callable[[int], None]) -> TrialOutput:
    rng = np.random.default_rng(seed)
    noise = rig.setup.noise if options.noise is None else options.noise
    dk_true = make_errors(rig, options.errors, rng)
    q = sample_poses(rig, options.n_poses, rng, dk_true=dk_true)
    true_spots = rig.spots(q, dk_true)
    noisy = true_spots + noise.sample(rng, true_spots.shape)
    nominal = rig.spots(q, check=False)
    sigma = noise.sigma if noise.sigma > 0 else None
    figures: dict = {"table2": {}, "table3": {}, "table4": {}}
    last = None
    for n in options.cases:
        cal, test = slice(0, n), slice(n, None)
        sets = {"calibration": cal, "testing": test}
        figures["table2"][n] = {name: _stats_mm(rig, nominal[s], true_spots[s]) for name, s in sets.items()}
        clean = MeasurementSet(rig.joint_names, rig.laser_names, q[cal], true_spots[cal])
        row3 = {}
        for method in METHODS_NOISE_FREE:
            r = calibrate(rig, clean, method, options=options.ekf if method == "ekf" else None)
            row3[method] = {"iterations": r.iterations, "time_s": r.wall_time, "converged": r.converged,
                            "stop_reason": r.stop_reason, "max_abs_error": float(np.max(np.abs(r.estimate - dk_true)))}
        figures["table3"][n] = row3
        data = MeasurementSet(rig.joint_names, rig.laser_names, q[cal], noisy[cal])
        row4: dict = {}
        for method in METHODS_NOISY:
            r = calibrate(rig, data, method, sigma=sigma, options=options.ekf if method == "ekf" else None)
            est = rig.spots(q, r.estimate, check=False)
            row4[method] = {name: _stats_mm(rig, est[s], true_spots[s]) for name, s in sets.items()}
            row4[method].update(iterations=r.iterations, time_s=r.wall_time, converged=r.converged,
                                stop_reason=r.stop_reason)
            if method == "lm":
                row4["predicted"] = {name: _mm(rig, predicted_mean(rig, q[s], r.estimate, r.covariance))
                                     for name, s in sets.items()}
                last = r
        figures["table4"][n] = row4
        progress(1)
    return TrialOutput(seed, figures, dk_true, last.estimate, last.std,
                       MeasurementSet(rig.joint_names, rig.laser_names, q, noisy))


def _trial_in_process(urdf: str, setup: str | None, seed: int, options: StudyOptions) -> TrialOutput:
    return run_trial(load_rig(urdf, setup), seed, options)


def run_study(rig: Rig, options: StudyOptions = StudyOptions(),
              progress: Callable[[int], None] | None = None) -> list[TrialOutput]:
    """All trials, in seed order. ``progress(k)`` is called as work completes (units: cases)."""
    progress = progress or (lambda n: None)
    seeds = [options.seed + k for k in range(options.trials)]
    if options.jobs <= 1 or options.trials == 1:
        return [run_trial(rig, s, options, progress) for s in seeds]
    urdf = str(rig.robot.path)
    setup = str(rig.setup.path) if rig.setup.path else None
    with ProcessPoolExecutor(max_workers=options.jobs) as pool:
        futures = [pool.submit(_trial_in_process, urdf, setup, s, options) for s in seeds]
        out = []
        for f in futures:
            out.append(f.result())
            progress(len(options.cases))
        return out


def aggregate(values: list) -> object:
    """Mean and standard deviation of every number across trials, keeping the nesting.

    Numbers become ``{"mean": m, "std": s}``; booleans become the fraction that is
    True; strings become the sorted list of distinct values.
    """
    first = values[0]
    if isinstance(first, dict):
        return {k: aggregate([v[k] for v in values]) for k in first}
    if isinstance(first, bool):
        return {"fraction_true": float(np.mean(values))}
    if isinstance(first, (int, float)):
        arr = np.array(values, dtype=float)
        return {"mean": float(np.mean(arr)), "std": float(np.std(arr)), "n": len(arr)}
    return sorted(set(map(str, values)))

