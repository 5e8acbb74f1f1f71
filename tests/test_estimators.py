"""Estimators by round trips: simulate with known errors, estimate, compare."""

from __future__ import annotations

import numpy as np
import pytest

from calib.analysis.accuracy import distance_stats, predicted_mean
from calib.estimators import EKFOptions, OnlineOptions, Prior, Problem, calibrate
from calib.estimators.ekf import information_step, literal_step
from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.noise import NoiseModel
from calib.measurements.simulation import simulate

CLEAN = NoiseModel("none")
PAPER_NOISE = NoiseModel("uniform", 0.002)


@pytest.mark.parametrize("n", [30, 50, 70, 100, 150])
def test_lse_exact_recovery(mybot, n):
    """Noise-free, Gauss-Newton (eq. 14) recovers every dk to 1e-9 in at most 7 iterations."""
    sim = simulate(mybot, n, np.random.default_rng(n), errors="paper", noise=CLEAN)
    r = calibrate(mybot, sim.measurements, "lse")
    assert r.converged and r.stop_reason == "tolerance"
    assert np.abs(r.estimate - sim.dk_true).max() < 1e-9
    assert r.iterations <= 7


def test_damped_solver_where_gauss_newton_fails(mybot):
    """Seed 18, 10 poses: GN lands on a mirror solution (j7.theta + π), the damped LM recovers dk."""
    sim = simulate(mybot, 10, np.random.default_rng(18), errors="paper", noise=CLEAN)
    gn = calibrate(mybot, sim.measurements, "lse")
    assert np.abs(gn.estimate - sim.dk_true).max() > 1.0
    lm = calibrate(mybot, sim.measurements, "lm")
    assert lm.converged and np.abs(lm.estimate - sim.dk_true).max() < 1e-9


@pytest.mark.parametrize("seed", range(5))
def test_damped_solver_ten_poses(mybot, seed):
    """The default damped solver recovers every dk from 10 noise-free poses."""
    sim = simulate(mybot, 10, np.random.default_rng(seed), errors="paper", noise=CLEAN)
    r = calibrate(mybot, sim.measurements)
    assert r.method == "lm" and np.abs(r.estimate - sim.dk_true).max() < 1e-9


def test_ekf_literal_equals_information_form(mybot):
    """One step of eqs. (16)-(17) as written equals the O(n p²) information form to 1e-10."""
    sim = simulate(mybot, 6, np.random.default_rng(1), errors="paper", noise=PAPER_NOISE)
    problem = Problem(mybot, sim.measurements)
    e, J = problem.evaluate(np.zeros(34))
    P = 1e-4 * np.eye(34)
    Q = 1e-4 * np.eye(34)
    for _ in range(3):
        s1, P1 = literal_step(P, J, e, 1e-4, Q)
        s2, P2 = information_step(P, J, e, 1e-4, Q)
        assert np.abs(s1 - s2).max() < 1e-10 * max(1.0, np.abs(s1).max())
        assert np.abs(P1 - P2).max() < 1e-10
        P = P1


def test_ekf_literal_run_matches(mybot):
    """Whole EKF runs in both forms give the same estimate and iteration count."""
    sim = simulate(mybot, 8, np.random.default_rng(2), errors="paper", noise=CLEAN)
    a = calibrate(mybot, sim.measurements, "ekf", options=EKFOptions(max_iterations=40))
    b = calibrate(mybot, sim.measurements, "ekf", options=EKFOptions(max_iterations=40, form="literal"))
    assert a.iterations == b.iterations == 40
    assert np.abs(a.estimate - b.estimate).max() < 1e-10


@pytest.mark.parametrize("n", [30, 50, 100, 150])
def test_ekf_paper_settings_noise_free(mybot, n):
    """With Q = R = 1e-4 I the EKF reaches the true dk to 1e-5, in many more iterations than LSE."""
    sim = simulate(mybot, n, np.random.default_rng(n), errors="paper", noise=CLEAN)
    r = calibrate(mybot, sim.measurements, "ekf")
    assert r.converged and r.stop_reason == "tolerance"
    assert np.abs(r.estimate - sim.dk_true).max() < 1e-5
    assert r.iterations > 20


def test_ekf_fixed_point_is_least_squares(mybot):
    """With noise, the converged EKF equals the least-squares estimate (to well below its sigma)."""
    sim = simulate(mybot, 50, np.random.default_rng(5), errors="paper", noise=PAPER_NOISE)
    lm = calibrate(mybot, sim.measurements, "lm", sigma=PAPER_NOISE.sigma)
    ekf = calibrate(mybot, sim.measurements, "ekf", sigma=PAPER_NOISE.sigma)
    assert ekf.converged
    assert np.all(np.abs(ekf.estimate - lm.estimate) < 0.01 * lm.std)


def test_online_ekf_agrees_with_batch(mybot):
    """Fed one pose at a time, the online EKF ends within its sigma of the batch MAP estimate."""
    sim = simulate(mybot, 60, np.random.default_rng(6), errors="paper", noise=PAPER_NOISE)
    prior = Prior.from_spec(mybot)
    online = calibrate(mybot, sim.measurements, "online-ekf", sigma=PAPER_NOISE.sigma, prior=prior)
    batch = calibrate(mybot, sim.measurements, "lm", sigma=PAPER_NOISE.sigma, prior=prior)
    assert online.extra["history"].shape == (60, 34)
    assert np.all(np.abs(online.estimate - batch.estimate) < online.std)
    # uncertainty shrinks as poses come in
    assert np.all(online.extra["std_history"][-1] < online.extra["std_history"][5])


def test_online_ekf_stopping_rule(mybot):
    """With sigma thresholds, collection stops at the first pose after which all sigmas are below them."""
    sim = simulate(mybot, 80, np.random.default_rng(7), errors="paper", noise=PAPER_NOISE)
    opts = OnlineOptions(std_threshold_length=0.0015, std_threshold_angle=np.deg2rad(0.6))
    r = calibrate(mybot, sim.measurements, "online-ekf", sigma=PAPER_NOISE.sigma, options=opts)
    used = r.extra["poses_used"]
    assert r.stop_reason == "std_below" and used < 80
    limit = mybot.parameters.scale(0.0015, np.deg2rad(0.6))
    assert np.all(r.extra["std_history"][used - 1] < limit)
    assert not np.all(r.extra["std_history"][used - 2] < limit)


def test_result_fields(mybot):
    """Results carry std from the covariance, a stop reason, residuals per pose and beam, and timing."""
    sim = simulate(mybot, 30, np.random.default_rng(8), errors="paper", noise=PAPER_NOISE)
    r = calibrate(mybot, sim.measurements, "lse")
    assert r.residuals.shape == (30, 3, 2) and r.distances.shape == (30, 3)
    assert r.sigma_estimated and 0.7 * PAPER_NOISE.sigma < r.sigma < 1.3 * PAPER_NOISE.sigma
    assert r.std.shape == (34,) and np.all(r.std > 0) and r.wall_time > 0
    assert r.stop_reason in ("step", "cost") and r.converged
    # within 4 sigma of the truth for every parameter
    assert np.all(np.abs(r.estimate - sim.dk_true) < 4 * r.std)


def test_accuracy_matches_cramer_rao(mybot):
    """Held-out mean distance error is within 15% of the Cramér-Rao prediction (10 seeds, 30-100 poses)."""
    ratios = {n: [] for n in (30, 50, 70, 100)}
    for seed in range(10):
        sim = simulate(mybot, 150, np.random.default_rng(100 + seed), errors="paper", noise=PAPER_NOISE)
        for n in ratios:
            cal = sim.measurements.subset(np.arange(n))
            r = calibrate(mybot, cal, "lm", sigma=PAPER_NOISE.sigma)
            q_test = sim.measurements.q[n:]
            actual = distance_stats(laser_screen(mybot).spots(q_test, r.estimate, check=False), sim.true_spots[n:],
                                    mybot.frame_names).mean
            ratios[n].append((actual, predicted_mean(mybot, q_test, r.estimate, r.covariance)))
    for n, pairs in ratios.items():
        actual = np.mean([a for a, _ in pairs])
        predicted = np.mean([p for _, p in pairs])
        assert abs(actual / predicted - 1) < 0.15, (n, actual, predicted)


def test_robust_loss_resists_outliers(mybot):
    """With 5% of spots displaced by centimetres, huber keeps the estimate near the truth where LS does not."""
    sim = simulate(mybot, 100, np.random.default_rng(9), errors="paper", noise=PAPER_NOISE)
    rng = np.random.default_rng(10)
    spots = sim.measurements.spots.copy()
    bad = rng.choice(spots.shape[0] * 3, 15, replace=False)
    flat = spots.reshape(-1, 2)
    flat[bad] += rng.uniform(0.02, 0.05, (15, 1)) * rng.choice([-1, 1], (15, 2))
    from calib.estimators import LMOptions
    from calib.measurements.dataset import MeasurementSet
    dirty = MeasurementSet(mybot.joint_names, mybot.frame_names, sim.measurements.q, spots)
    ls = calibrate(mybot, dirty, "lm", sigma=PAPER_NOISE.sigma)
    hub = calibrate(mybot, dirty, "lm", sigma=PAPER_NOISE.sigma, options=LMOptions(loss="huber"))
    q = sim.measurements.q
    err = lambda r: np.linalg.norm(laser_screen(mybot).spots(q, r.estimate, check=False) - sim.true_spots, axis=-1).mean()
    assert err(hub) < 0.5 * err(ls)
    assert hub.extra["weights"].shape == (100, 3, 2)


def test_std_is_calibrated(mybot):
    """Across seeds, (estimate - truth) / std is standard normal: the reported sigmas are right."""
    z = []
    for seed in range(10):
        sim = simulate(mybot, 60, np.random.default_rng(300 + seed), errors="paper", noise=NoiseModel("gauss", 0.0005))
        r = calibrate(mybot, sim.measurements)  # sigma estimated from the residuals
        z.append((r.estimate - sim.dk_true) / r.std)
    z = np.concatenate(z)
    assert abs(z.mean()) < 0.15 and 0.85 < z.std() < 1.2
    assert np.mean(np.abs(z) > 2) < 0.1


def test_too_few_poses_give_infinite_std(mybot):
    """With 3 poses (18 equations, 34 unknowns) the reported std is infinite, not a meaningless finite number."""
    sim = simulate(mybot, 3, np.random.default_rng(11), errors="paper", noise=PAPER_NOISE)
    r = calibrate(mybot, sim.measurements, "lm", sigma=PAPER_NOISE.sigma)
    assert np.isinf(r.std).sum() >= 16
