"""Laser spots and a tracker in one calibration of MyBot, against the spots alone (docs/fusion.md).

Each trial draws one truth (every one of the paper's 34 errors uniform within 10 mm / 1 deg), 20 poses whose
three beams hit the screen (spots with the paper's uniform ±2 mm noise) and 20 OTHER poses at which a tracker
sees a marker on the laser module (0.1 mm Gaussian noise per coordinate; the tracker's pose and the marker's
offset unknown). It calibrates the spots alone (:func:`calib.runs.fit.fit`) and both sets together
(:func:`calib.runs.fit.fit_stack`: the same fit, each set's σ and the prior's scale from the data), and measures how far the
calibrated laser frames are from the true ones by plain forward kinematics at 40 fresh poses
(:func:`calib.analysis.frame_error.frame_error`), beside the Cramér-Rao prediction of that error from the
fit's covariance (:func:`calib.analysis.frame_error.predicted_frame_error`).

Usage:
    PYTHONPATH=. python scripts/fusion_study.py [--trials 100]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from calib.analysis.frame_error import frame_error, predicted_frame_error  # noqa: E402
from calib.measurements.kinds import points  # noqa: E402
from calib.measurements.simulation import sample_poses, simulate  # noqa: E402
from calib.measurements.stack import SetsData, build_stack  # noqa: E402
from calib.model.bundled import mybot_urdf  # noqa: E402
from calib.model.setup_file import parse_setup_text  # noqa: E402
from calib.model.transforms import xyz_rpy_matrix  # noqa: E402
from calib.model.urdf import load_robot  # noqa: E402
from calib.runs.fit import fit, fit_stack  # noqa: E402

SETUP = """
[module]
frame = "laser_module"
lasers = ["l1", "l2", "l3"]

[screen]
center = [0.3, -0.2]
size = [3.0, 3.0]

[parameters]
preset = "paper"

[noise]
model = "uniform"
half_width = 0.002

[measurement.laser]
kind = "spots"

[measurement.tracker]
kind = "points"
markers = { m1 = "laser_module" }
offsets = { m1 = [0.0, 0.0, 0.05] }
sigma = 0.0001
"""
"""The paper's rig, and a tracker marker 5 mm (nominal 50 mm) off the laser module's origin."""
TRACKER = xyz_rpy_matrix(np.array([0.5, -0.3, 0.2]), np.array([0.1, -0.2, 0.3]))
"""The true tracker pose in the screen frame (unknown to the calibration)."""
OFFSET = np.array([[0.002, -0.001, 0.052]])
"""The true marker offset in the module frame [m] (the setup says [0, 0, 0.05])."""
TRACKER_SIGMA = 0.0001
"""The tracker's noise per coordinate [m]."""


@dataclass(frozen=True)
class Trial:
    """One trial's laser-frame errors [m]: fused (measured, predicted) and spots alone (measured, predicted)."""

    fused: float
    fused_predicted: float
    spots: float
    spots_predicted: float


def trial(stack, fresh: np.ndarray, seed: int, n_poses: int = 20) -> Trial:
    """One truth, its spots and tracker sets, both calibrations, their laser-frame errors at ``fresh`` poses."""
    rng = np.random.default_rng(seed)
    rig, tracker = stack.rigs["laser"], stack.rigs["tracker"]
    dk = rng.uniform(-1, 1, len(stack.parameters)) * stack.parameters.scale(0.010, np.deg2rad(1.0))
    true = stack.split(dk)
    spots = simulate(rig, n_poses, rng, errors=true["laser"]).measurements
    q = sample_poses(rig, n_poses, rng)  # other poses: the tracker sees the module wherever the arm is
    marker = points.simulate(tracker, q, true["tracker"], TRACKER, OFFSET, rng, sigma=TRACKER_SIGMA)
    cal = fit_stack(stack, SetsData({"laser": spots, "tracker": marker}))
    laser = cal.set_result("laser")
    p = len(laser.parameters)
    one = fit(rig, spots)
    return Trial(frame_error(rig, fresh, laser.dk, true["laser"]),
                 predicted_frame_error(rig, fresh, laser.dk, laser.covariance[:p, :p]),
                 frame_error(rig, fresh, one.result.dk, true["laser"]),
                 predicted_frame_error(rig, fresh, one.result.dk, one.result.covariance[:p, :p]))


def fusion_trials(trials: int, first_seed: int = 100, fresh_poses: int = 40) -> list[Trial]:
    """``trials`` trials, seeds ``first_seed, first_seed + 1, ...``; fresh poses from seed 99."""
    stack = build_stack(load_robot(mybot_urdf()), parse_setup_text(SETUP))
    fresh = sample_poses(stack.rigs["laser"], fresh_poses, np.random.default_rng(99))
    return [trial(stack, fresh, first_seed + k) for k in range(trials)]


def rms(values) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def table(results: list[Trial]) -> str:
    """The Markdown table of docs/fusion.md: RMS over trials of the laser-frame error, measured and predicted."""
    rows = [("spots alone (20 poses)", [t.spots for t in results], [t.spots_predicted for t in results]),
            ("spots + tracker (20 + 20 poses)", [t.fused for t in results], [t.fused_predicted for t in results])]
    lines = ["| Calibration | Laser-frame error, RMS [mm] | Cramér-Rao prediction [mm] | Measured / predicted |",
             "|---|---|---|---|"]
    for name, measured, predicted in rows:
        lines.append(f"| {name} | {1e3 * rms(measured):.3f} | {1e3 * rms(predicted):.3f} | "
                     f"{rms(measured) / rms(predicted):.3f} |")
    better = np.mean([t.fused < t.spots for t in results])
    lines += ["", f"{len(results)} trials; the fused error is below the spots' alone in {100 * better:.0f} % of them."]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=100)
    args = parser.parse_args()
    start = time.perf_counter()
    results = fusion_trials(args.trials)
    print(table(results))
    print(f"\n({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
