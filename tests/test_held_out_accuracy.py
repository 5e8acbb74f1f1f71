"""The Cramér–Rao prediction of a held-out figure (calib.analysis.held_out_accuracy) against a Monte Carlo on a
simulated kind with nuisance parameters: a tracked marker on the UR10 (tracker pose and marker offset unknown)."""

from __future__ import annotations

import numpy as np

from calib.analysis.held_out_accuracy import predicted_rms
from calib.measurements.kinds import observe, points
from calib.model.bundled import example_robot_data_dir, robots_dir
from calib.model.rig import load_rig
from calib.model.transforms import xyz_rpy_matrix
from calib.runs.kinds import KindRunOptions, item_distances
from calib.runs.run import calibrate_kind

UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"


def test_predicted_held_out_rms_matches_a_monte_carlo():
    """Over 20 noisy trials of the same poses, the mean squared held-out RMS (every estimate fixed, and the
    held-out tracker refitted with the robot fixed) is within 12 % of the squared Cramér–Rao prediction
    (60 coordinates a trial: the squared RMS of one trial spreads by about 18 %, of 20 by about 4 %; measured: 0.99 and 1.01 over 30)."""
    rig = load_rig(UR10, robots_dir() / "ur10_points" / "ur10_points.toml")
    rng = np.random.default_rng(11)
    lo, hi = rig.sampling_ranges.T
    q = rng.uniform(lo, hi, (60, len(lo)))
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.005, np.deg2rad(0.5))
    tracker = xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0])
    offsets = np.array([[0.03, -0.02, 0.08]])
    sigma = 5e-4
    options = KindRunOptions(sigma=sigma)
    measured, predicted = {"fixed": [], "refit": []}, {"fixed": [], "refit": []}
    for _ in range(20):
        data = points.simulate(rig, q, dk, tracker, offsets, rng, sigma=sigma)
        train, test = data.subset(np.arange(40)), data.subset(np.arange(40, 60))
        run = calibrate_kind(rig, train, options, test=test)
        row = next(f.figures for f in run.figures if f.set == "testing" and f.model == "calibrated")
        measured["fixed"].append((row["rms_mm"] / 1e3) ** 2)
        predicted["fixed"].append((row["predicted_rms_mm"] / 1e3) ** 2)
        r = run.result
        held = observe(run.base, test)  # its own tracker pose and offset, refitted with the robot fixed
        nu = held.fit_nuisance(r.dk)
        d = item_distances(held.data_residual(held.evaluate(r.dk, nu)[0]), len(test))
        measured["refit"].append(np.mean(d**2))
        predicted["refit"].append(predicted_rms(held, r.dk, nu, r.covariance, sigma, d.size, refit=True) ** 2)
    for case in ("fixed", "refit"):
        ratio = np.mean(measured[case]) / np.mean(predicted[case])
        assert abs(ratio - 1) < 0.12, (case, ratio)
    # the refit figure is smaller: 6 of the 60 coordinates go to the refitted tracker pose and offset
    assert np.mean(predicted["refit"]) < np.mean(predicted["fixed"])
