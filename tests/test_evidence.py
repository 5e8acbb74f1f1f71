"""The prior's scale from the data (calib.estimators.evidence): the fixed point is the evidence's stationary point,
it follows the size of the true errors and keeps noise-free fits exact."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from calib.errors import InputError, SetupError
from calib.estimators.evidence import evidence_terms
from calib.estimators.problem import Problem
from calib.measurements.kinds import points
from calib.model.bundled import example_robot_data_dir, robots_dir
from calib.model.prior import Prior
from calib.model.rig import load_rig
from calib.model.setup_file import load_setup
from calib.model.transforms import xyz_rpy_matrix
from calib.report.results_json import calibration_results
from calib.runs.kinds import SIGMA_FLOOR, KindRunOptions, fit
from calib.runs.run import calibrate_kind

TRACKER = xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0])
OFFSET = np.array([[0.03, -0.02, 0.08]])
EVIDENCE = KindRunOptions(prior_scale="evidence")


@pytest.fixture(scope="module")
def ur10():
    return load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                    robots_dir() / "ur10_points" / "ur10_points.toml")


def _tracked(rig, n: int, half_width: tuple[float, float], sigma: float, seed: int):
    """``n`` + 40 simulated marker positions of the UR10, errors uniform in ±(metres, degrees)."""
    rng = np.random.default_rng(seed)
    lo, hi = rig.sampling_ranges.T
    q = rng.uniform(lo, hi, (n + 40, len(lo)))
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(half_width[0], np.deg2rad(half_width[1]))
    data = points.simulate(rig, q, dk, TRACKER, OFFSET, rng, sigma=sigma)
    return data.subset(np.arange(n)), data.subset(np.arange(n, n + 40))


def test_fixed_point_is_where_the_linearised_evidence_is_stationary(ur10):
    """15 poses at 0.5 mm, errors of 2 mm / 0.2 deg: at the chosen (λ, σ) the log evidence of the problem
    linearised at the estimate has its maximum over λ (σ fixed) and over σ (λ fixed) within 3 %."""
    train, _ = _tracked(ur10, 15, (0.002, 0.2), 5e-4, 3)
    cal = fit(ur10, train, EVIDENCE)
    scale, sigma = cal.prior_scale.value, cal.sigma
    assert cal.prior_scale.rule == "evidence" and cal.sigma_estimate.source == "evidence" and scale < 0.5
    problem = Problem(cal.rig, train)
    prior = Prior.from_spec(cal.rig)
    x, p = cal.result.estimate, problem.n_robot
    column_scale = problem.scale(0.01, math.radians(1))
    cost, H, g = problem.data_normal_equations(x, column_scale)
    terms = evidence_terms(H, g, cost, problem.n_data, p, prior.root_matrix, column_scale, prior.root_matrix @ x[:p])
    factors = np.exp(np.linspace(-0.5, 0.5, 2001))
    best_scale = scale * factors[np.argmax(terms.log_evidence(scale * factors, np.full_like(factors, sigma)))]
    best_sigma = sigma * factors[np.argmax(terms.log_evidence(np.full_like(factors, scale), sigma * factors))]
    assert best_scale == pytest.approx(scale, rel=0.03) and best_sigma == pytest.approx(sigma, rel=0.03)
    assert 0 < cal.prior_scale.effective_parameters <= cal.selection.rank


def test_scale_follows_the_true_errors(ur10):
    """40 poses at 0.1 mm: errors uniform in ±10 mm / 1 deg, ±2 mm / 0.2 deg and ±0.5 mm / 0.05 deg (standard
    deviations 0.577, 0.115 and 0.029 of the setup's 10 mm / 1 deg) give λ within 30 % of those ratios
    (measured over 20 draws each: medians 0.595, 0.116, 0.0289)."""
    for seed, (width, ratio) in enumerate(((0.010, 0.577), (0.002, 0.115), (0.0005, 0.0289))):
        train, _ = _tracked(ur10, 40, (width, 1e3 * width / 10), 1e-4, 20 + seed)
        assert fit(ur10, train, EVIDENCE).prior_scale.value == pytest.approx(ratio, rel=0.3)


def test_noise_free_data_stay_exact(ur10):
    """Noise-free, 100 poses: σ falls to its floor, λ stays bounded, and 40 held-out positions are reproduced
    with every estimate fixed to 1e-9 m."""
    train, test = _tracked(ur10, 100, (0.010, 1.0), 0.0, 7)
    run = calibrate_kind(ur10, train, EVIDENCE, test=test)
    assert run.only.calibration.sigma == pytest.approx(SIGMA_FLOOR * 1e-4)
    assert 0.1 < run.calibration.prior_scale.value < 10
    held = next(f.figures for f in run.figures if f.set == "testing" and f.model == "calibrated")
    assert held["max_mm"] < 1e-6
    # with the prior in the normal equations the covariance is finite, σ at its floor or not: what the data do
    # not see keeps about the prior's variance (λ times 10 mm / 1 deg), not an infinite one
    std = np.sqrt(np.diag(run.calibration.result.covariance))
    assert np.all(np.isfinite(std)) and std.max() < 2 * run.calibration.prior_scale.value * 0.010


def test_setup_key_option_and_results(tmp_path, ur10):
    """`[prior] scale` is checked and read; a bad option is refused; results.json states λ and the scales it
    gave, in the setup prior's meaning."""
    bad = tmp_path / "bad.toml"
    bad.write_text('[measurement]\nkind = "points"\nmarkers = { m1 = "wrist_3_link" }\n[prior]\nscale = "auto"\n')
    with pytest.raises(SetupError) as error:
        load_setup(bad)
    assert error.value.key == "prior.scale"
    with pytest.raises(InputError):
        KindRunOptions(prior_scale="auto")
    train, test = _tracked(ur10, 20, (0.002, 0.2), 2e-4, 5)
    doc = json.loads(json.dumps(calibration_results(calibrate_kind(ur10, train, EVIDENCE, test=test))))
    entry = doc["prior_scale"]
    assert entry["rule"] == "evidence" and entry["length_sigma_m"] == pytest.approx(0.010 * entry["value"])
    assert entry["angle_sigma_rad"] == pytest.approx(math.radians(1.0) * entry["value"])
    setup_run = calibration_results(calibrate_kind(ur10, train, KindRunOptions(prior_scale="setup")))
    assert setup_run["prior_scale"]["value"] == 1.0 and setup_run["prior_scale"]["rule"] == "setup"
