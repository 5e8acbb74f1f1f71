"""Outlier study: robust losses and rejection on MyBot.

Per seed: the paper's errors (10 mm, 1 deg on all 34 parameters) and camera
noise (uniform, +-2 mm per coordinate); 100 calibration poses and 200 held-out
test poses; a fraction (default 5 %) of the calibration spots displaced by
20-50 mm in a random direction. Each method calibrates with LM (scipy), and is
scored by its held-out error: the mean distance between the spots of the
calibrated model and the TRUE noise-free spots of the test poses. Reported:
the mean over seeds, the worst seed, and the ratio to the clean-data
least-squares fit of the same seed.

Seeded and re-runnable; prints Markdown (docs/robustness.md).

Usage:
    PYTHONPATH=. python scripts/robustness_study.py [--seeds 10] [--fractions 0,0.05,0.1,0.2]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from calib.measurements.kinds.laser_screen import laser_screen  # noqa: E402
from calib.threads import single_thread  # noqa: E402
from calib.model.bundled import mybot_urdf  # noqa: E402
from calib.estimators import LMOptions, calibrate  # noqa: E402
from calib.measurements.dataset import MeasurementSet  # noqa: E402
from calib.analysis.outliers import find_outliers, reject_outliers  # noqa: E402
from calib.model.rig import Rig, load_rig  # noqa: E402
from calib.measurements.simulation import make_errors, sample_poses  # noqa: E402


@dataclass(frozen=True)
class Trial:
    """One seeded data set."""

    clean: MeasurementSet
    dirty: MeasurementSet
    moved: np.ndarray  # flat indices (pose * L + beam) of the displaced spots
    q_test: np.ndarray
    true_test: np.ndarray
    dk_true: np.ndarray


def make_trial(rig: Rig, seed: int, n_cal: int, n_test: int, fraction: float, low: float, high: float) -> Trial:
    rng = np.random.default_rng(seed)
    dk_true = make_errors(rig, "paper")
    q = sample_poses(rig, n_cal + n_test, rng, dk_true=dk_true)
    true = laser_screen(rig).spots(q, dk_true)
    noisy = true[:n_cal] + rig.setup.noise.sample(rng, true[:n_cal].shape)
    clean = MeasurementSet(rig.joint_names, rig.frame_names, q[:n_cal], noisy)
    flat = noisy.reshape(-1, 2).copy()
    k = int(round(fraction * len(flat)))
    moved = np.sort(rng.choice(len(flat), k, replace=False))
    angle = rng.uniform(0.0, 2 * np.pi, k)
    flat[moved] += np.c_[np.cos(angle), np.sin(angle)] * rng.uniform(low, high, k)[:, None]
    dirty = replace(clean, spots=flat.reshape(noisy.shape))
    return Trial(clean, dirty, moved, q[n_cal:], true[n_cal:], dk_true)


def held_out_mm(rig: Rig, trial: Trial, dk: np.ndarray) -> float:
    """Mean distance between the model's spots and the true spots on the test poses [mm]."""
    return 1e3 * float(np.linalg.norm(laser_screen(rig).spots(trial.q_test, dk, check=False) - trial.true_test, axis=-1).mean())


def methods(rig: Rig) -> dict[str, Callable[[Trial], np.ndarray]]:
    """Name -> estimate of dk from a trial."""
    sigma = rig.setup.noise.sigma
    robust = lambda loss: (lambda t: calibrate(rig, t.dirty, options=LMOptions(loss=loss), sigma=sigma).estimate)  # noqa: E731
    return {
        "least squares, clean data (baseline)": lambda t: calibrate(rig, t.clean).estimate,
        "least squares": lambda t: calibrate(rig, t.dirty).estimate,
        "huber": robust("huber"),
        "soft_l1": robust("soft_l1"),
        "cauchy": robust("cauchy"),
        "huber, sigma unknown (f_scale 3 mm)": lambda t: calibrate(rig, t.dirty, options=LMOptions(loss="huber")).estimate,
        "rejection from least squares": lambda t: reject_outliers(rig, t.dirty).result.estimate,
        "rejection from huber": lambda t: reject_outliers(rig, t.dirty, options=LMOptions(loss="huber"),
                                                         sigma=sigma).result.estimate,
    }


def detection(rig: Rig, trial: Trial) -> tuple[int, int, int]:
    """(true outliers found, false alarms, misses) of find_outliers after a Huber fit."""
    result = calibrate(rig, trial.dirty, options=LMOptions(loss="huber"), sigma=rig.setup.noise.sigma)
    found = {o.pose * len(rig.frame_names) + rig.frame_names.index(o.beam) for o in find_outliers(result, trial.dirty).outliers}
    truth = set(trial.moved.tolist())
    return len(found & truth), len(found - truth), len(truth - found)


def study(rig: Rig, seeds: int, n_cal: int, n_test: int, fraction: float, low: float, high: float):
    table = methods(rig)
    errors = {name: [] for name in table}
    times = {name: 0.0 for name in table}
    hits = np.zeros(3, dtype=int)
    for seed in range(seeds):
        trial = make_trial(rig, seed, n_cal, n_test, fraction, low, high)
        for name, estimate in table.items():
            start = time.perf_counter()
            errors[name].append(held_out_mm(rig, trial, estimate(trial)))
            times[name] += time.perf_counter() - start
        if fraction > 0:
            hits += detection(rig, trial)
    return {k: np.array(v) for k, v in errors.items()}, times, hits


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--poses", type=int, default=100, help="calibration poses per seed")
    parser.add_argument("--test-poses", type=int, default=200)
    parser.add_argument("--fraction", type=float, default=0.05, help="fraction of displaced spots (main table)")
    parser.add_argument("--low", type=float, default=0.020, help="smallest displacement [m]")
    parser.add_argument("--high", type=float, default=0.050, help="largest displacement [m]")
    parser.add_argument("--fractions", default="0,0.05,0.1,0.2", help="fractions of the sensitivity table")
    args = parser.parse_args()
    rig = load_rig(mybot_urdf())
    with single_thread():
        errors, times, hits = study(rig, args.seeds, args.poses, args.test_poses, args.fraction, args.low, args.high)
        base = errors["least squares, clean data (baseline)"]
        print(f"MyBot, {args.seeds} seeds, {args.poses} calibration and {args.test_poses} test poses, paper errors "
              f"and noise, {args.fraction:.0%} of spots displaced by {1e3 * args.low:g}-{1e3 * args.high:g} mm.\n")
        print("| Method | Held-out mean error [mm], mean over seeds | worst seed [mm] | ratio to clean, mean | "
              "ratio to clean, worst | time per fit [ms] |")
        print("|---|---|---|---|---|---|")
        for name, e in errors.items():
            ratio = e / base
            print(f"| {name} | {e.mean():.3f} | {e.max():.3f} | {ratio.mean():.2f} | {ratio.max():.2f} | "
                  f"{1e3 * times[name] / args.seeds:.0f} |")
        total = hits[0] + hits[2]
        print(f"\nOutlier list after the Huber fit (threshold 3.5 sigma, sigma from the residuals' MAD): "
              f"{hits[0]} of {total} displaced spots found, {hits[1]} false alarms, {hits[2]} missed "
              f"(all seeds together).\n")
        fractions = [float(f) for f in args.fractions.split(",")]
        shown = ["least squares", "huber", "cauchy", "rejection from least squares"]
        print("| Displaced spots | clean LS [mm] | " + " | ".join(f"{n} [mm] (ratio)" for n in shown) + " |")
        print("|---|---|" + "---|" * len(shown))
        for fraction in fractions:
            e, _, _ = study(rig, args.seeds, args.poses, args.test_poses, fraction, args.low, args.high)
            b = e["least squares, clean data (baseline)"]
            cells = " | ".join(f"{e[n].mean():.3f} ({(e[n] / b).mean():.2f})" for n in shown)
            print(f"| {fraction:.0%} | {b.mean():.3f} | {cells} |")


if __name__ == "__main__":
    main()
