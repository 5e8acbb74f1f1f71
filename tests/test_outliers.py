"""Outliers: found after a robust fit, named by pose, file line and beam, and
removed by iterative rejection."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib.errors import IdentifiabilityError
from calib.estimators import LMOptions, calibrate
from calib.measurements.dataset import read_measurements, write_measurements
from calib.analysis.outliers import THRESHOLD, find_outliers, outliers_in, reject_outliers, robust_sigma
from calib.measurements.simulation import simulate


def displace(spots: np.ndarray, rng: np.random.Generator, fraction: float = 0.05,
             low: float = 0.020, high: float = 0.050) -> tuple[np.ndarray, np.ndarray]:
    """Move ``fraction`` of the spots by ``low``-``high`` m in a random direction; (spots, flat indices moved)."""
    out = spots.copy()
    flat = out.reshape(-1, 2)
    k = int(round(fraction * len(flat)))
    idx = np.sort(rng.choice(len(flat), k, replace=False))
    angle = rng.uniform(0, 2 * np.pi, k)
    flat[idx] += np.c_[np.cos(angle), np.sin(angle)] * rng.uniform(low, high, k)[:, None]
    return out, idx


@pytest.fixture(scope="module")
def contaminated(mybot):
    """100 MyBot poses with the paper's errors and noise, 5 % of spots moved by 20-50 mm (seeded)."""
    rng = np.random.default_rng(3)
    sim = simulate(mybot, 100, rng)
    spots, moved = displace(sim.measurements.spots, rng)
    return sim, replace(sim.measurements, spots=spots), moved


def test_robust_sigma_ignores_outliers(rng):
    """The MAD-based sigma of Gaussian residuals with 5 % huge outliers is within 10 % of the true sigma."""
    e = rng.normal(0.0, 1e-3, (500, 3, 2))
    e.reshape(-1)[rng.choice(e.size, e.size // 20, replace=False)] += 0.05
    assert robust_sigma(e) == pytest.approx(1e-3, rel=0.1)
    assert np.sqrt(np.mean(e**2)) > 5e-3  # the plain RMS is ruined


def test_robust_fit_flags_exactly_the_moved_spots(mybot, contaminated):
    """After a Huber fit the outlier list is exactly the displaced spots, with their pose, beam and size."""
    sim, data, moved = contaminated
    result = calibrate(mybot, data, options=LMOptions(loss="huber"), sigma=mybot.setup.noise.sigma)
    report = find_outliers(result, data)
    found = {o.pose * len(mybot.frame_names) + mybot.frame_names.index(o.beam) for o in report.outliers}
    assert found == set(moved.tolist())
    for o in report.outliers:
        assert 15.0 < o.distance_mm < 55.0 and o.sigmas > THRESHOLD and o.line is None
    assert [o.distance for o in report.outliers] == sorted((o.distance for o in report.outliers), reverse=True)
    assert report.sigma_estimated and report.sigma == pytest.approx(mybot.setup.noise.sigma, rel=0.35)


def test_clean_data_has_no_outliers(mybot):
    """A fit of clean data (the paper's uniform 2 mm noise) reports no outlier."""
    sim = simulate(mybot, 60, np.random.default_rng(11))
    assert len(find_outliers(calibrate(mybot, sim.measurements), sim.measurements)) == 0


def test_outliers_carry_file_lines(mybot, contaminated, tmp_path):
    """Outliers of data read from a file carry the line of their pose in that file."""
    _, data, moved = contaminated
    path = write_measurements(tmp_path / "m.csv", data.subset(np.arange(40)), comments=["a", "b"])
    back = read_measurements(path, mybot)
    result = calibrate(mybot, back, options=LMOptions(loss="cauchy"), sigma=mybot.setup.noise.sigma)
    report = find_outliers(result, back)
    assert len(report) == np.count_nonzero(moved < 40 * len(mybot.frame_names))
    for o in report.outliers:
        assert o.line == o.pose + 4  # two comments and the header come first
        assert report.rows()[0].keys() == {"pose", "line", "beam", "residual_mm", "sigmas"}


def test_rejection_drops_the_bad_poses_and_recovers(mybot, contaminated):
    """Iterative rejection from plain least squares drops exactly the poses with a moved spot and beats least squares."""
    sim, data, moved = contaminated
    outcome = reject_outliers(mybot, data)
    assert outcome.stable and outcome.rounds >= 2
    assert set(outcome.rejected.tolist()) == set((moved // len(mybot.frame_names)).tolist())
    assert len(outcome.kept) + len(outcome.rejected) == len(data)
    ls = calibrate(mybot, data)
    err = lambda dk: np.linalg.norm(dk - sim.dk_true)  # noqa: E731
    assert err(outcome.result.estimate) < 0.5 * err(ls.estimate)
    assert len(outcome.outliers) == len(moved)  # the final fit still sees every moved spot


def test_rejection_refuses_to_drop_everything(mybot, contaminated):
    """When rejection would leave fewer than ceil(p / 2L) poses it raises, naming the minimum."""
    _, data, _ = contaminated
    with pytest.raises(IdentifiabilityError) as e:
        reject_outliers(mybot, data, threshold=0.01)
    assert e.value.min_poses == 6 and "at least 6" in e.value.format()


def test_outliers_in_checks_its_arguments(mybot, contaminated):
    """Residuals of the wrong shape and a non-positive threshold are refused."""
    _, data, _ = contaminated
    with pytest.raises(ValueError, match="shape"):
        outliers_in(np.zeros((3, 3, 2)), data)
    with pytest.raises(ValueError, match="threshold"):
        outliers_in(np.zeros(data.spots.shape), data, threshold=0.0)


def test_one_sigma_with_outliers(mybot, contaminated):
    """With 5 % moved spots, a calibration run's single σ (report, threshold, covariance) stays near the true noise,
    where the fit's plain RMS is inflated several times; its standard deviations scale with it."""
    from calib.runs.kinds import KindRunOptions
    from calib.runs.run import calibrate_kind

    _, data, moved = contaminated
    run = calibrate_kind(mybot, data, KindRunOptions(loss="huber", use_prior=False))
    plain = calibrate(mybot, data, options=LMOptions(loss="huber"))
    assert plain.sigma > 3 * mybot.setup.noise.sigma
    assert run.only.calibration.sigma == run.outliers.sigma == pytest.approx(mybot.setup.noise.sigma, rel=0.15)
    assert run.result.std == pytest.approx(plain.std * run.result.sigma / plain.sigma, rel=0.05)
    assert {o.pose for o in run.outliers.poses} == {int(m) // len(mybot.frame_names) for m in moved}
    assert all(o.item in mybot.frame_names for o in run.outliers.poses)


def test_the_run_rejects_the_moved_spots(mybot, contaminated):
    """calib run's --reject on laser spots (calibrate_kind, reject=True): the rejected poses are exactly those with
    a moved spot, the fit of the rest has σ near the true noise, and the report's lines name them."""
    from calib.runs.kinds import KindRunOptions
    from calib.runs.run import calibrate_kind

    _, data, moved = contaminated
    run = calibrate_kind(mybot, data, KindRunOptions(reject=True))
    bad = {int(m) // len(mybot.frame_names) for m in moved}
    assert set(run.rejection.rejected.tolist()) == bad and run.rejection.stable
    assert len(run.data) == len(data) - len(bad) and len(run.outliers) == 0
    assert run.only.calibration.sigma == pytest.approx(mybot.setup.noise.sigma, rel=0.15)


def test_the_run_rejects_outlying_marker_poses():
    """The same rejection on a kind with nuisance parameters (a tracked marker on the UR10, tracker pose and offset
    estimated): 4 of 60 poses moved by 20 mm are rejected, with at most one good pose (beyond 3.5 σ in 3-D: 0.7 %
    of good poses); without --reject the fit is pulled (its σ several times the true 0.2 mm)."""
    from calib.measurements.kinds import points
    from calib.model.bundled import example_robot_data_dir, robots_dir
    from calib.model.rig import load_rig
    from calib.model.transforms import xyz_rpy_matrix
    from calib.runs.kinds import KindRunOptions
    from calib.runs.run import calibrate_kind

    rig = load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                   robots_dir() / "ur10_points" / "ur10_points.toml")
    rng = np.random.default_rng(4)
    lo, hi = rig.sampling_ranges.T
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.005, np.deg2rad(0.5))
    data = points.simulate(rig, rng.uniform(lo, hi, (60, len(lo))), dk, xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, 0, 1]),
                           np.array([[0.03, -0.02, 0.08]]), rng, sigma=2e-4)
    bad = np.array([5, 17, 33, 48])
    measured = data.points.copy()  # (n, markers, 3) in the tracker frame [m]
    measured[bad] += 0.020 / np.sqrt(3)
    data = replace(data, points=measured)
    plain = calibrate_kind(rig, data)
    assert plain.only.calibration.sigma > 3 * 2e-4
    run = calibrate_kind(rig, data, KindRunOptions(reject=True))
    rejected = set(run.rejection.rejected.tolist())
    assert set(bad.tolist()) <= rejected and len(rejected) <= len(bad) + 1, rejected
    assert run.only.calibration.sigma == pytest.approx(2e-4, rel=0.2)
