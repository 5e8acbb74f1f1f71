"""The one fit (calib.runs.fit): several sets' σ from their own residuals, and one set as a stack of one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib.analysis.gauge import base_prior
from calib.estimators import Prior
from calib.estimators.evidence import evidence_terms
from calib.estimators.lm_normal import NormalLMOptions, normal_lm
from calib.estimators.problem import Problem
from calib.measurements.kinds import points, read_data
from calib.measurements.stack import RigStack, SetsData, build_stack
from calib.model.bundled import example_robot_data_dir, mybot_urdf, robots_dir
from calib.model.rig import load_rig
from calib.model.setup_file import load_setup, parse_setup_text
from calib.model.transforms import xyz_rpy_matrix
from calib.model.urdf import load_robot
from calib.runs.fit import KindRunOptions, fit, fit_stack
from test_stack import TWO_SETS, two_set_data

UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
UR10_SETUP = robots_dir() / "ur10_points" / "ur10_points.toml"
TRACKER = xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0])
OFFSET = np.array([[0.03, -0.02, 0.08]])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_sets_recover_their_own_noise(seed):
    """Spots with 0.1 mm and a tracker with 0.5 mm Gaussian noise (setup σ 1.15 mm and 0.1 mm: one start 11 times
    too large, the other 5 times too small), 60 poses each: each set's σ comes out within 12 % of its true noise
    (the estimate's own spread is about 1 / sqrt(2 r), 4-6 % here), the rule the evidence's."""
    stack = build_stack(load_robot(mybot_urdf()), parse_setup_text(TWO_SETS))
    _, data = two_set_data(stack, 60, np.random.default_rng(seed), 0.0001, 0.0005)
    cal = fit_stack(stack, data)
    assert cal.converged and cal.prior_scale.rule == "evidence"
    assert cal.sigmas["laser"].setup == pytest.approx(0.002 / np.sqrt(3)) and cal.sigmas["tracker"].setup == 1e-4
    assert cal.sigmas["laser"].value == pytest.approx(1e-4, rel=0.12)
    assert cal.sigmas["tracker"].value == pytest.approx(5e-4, rel=0.12)
    assert {s.source for s in cal.sigmas.values()} == {"evidence"}
    # each σ is its set's RSS over its redundancy, and the redundancies add up to the rows less γ and the nuisance
    e = cal.observation.set_data_residuals(cal.result.residuals)
    for name, s in cal.sigmas.items():
        assert s.value == pytest.approx(math.sqrt(np.sum(e[name] ** 2) / s.dof), rel=0.02)
    rows = cal.observation.n_data
    assert sum(s.dof for s in cal.sigmas.values()) == pytest.approx(
        rows - len(cal.result.nuisance) - cal.prior_scale.effective_parameters, abs=1.0)


@pytest.fixture(scope="module")
def ur10_case():
    rig = load_rig(UR10, UR10_SETUP)
    rng = np.random.default_rng(3)
    lo, hi = rig.sampling_ranges.T
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.002, np.deg2rad(0.2))
    data = points.simulate(rig, rng.uniform(lo, hi, (40, len(lo))), dk, TRACKER, OFFSET, rng, sigma=1e-4)
    return rig, data


def test_one_set_is_a_stack_of_one(ur10_case, tmp_path):
    """A single ``[measurement]`` (RigStack.of) and the same set as a named ``[measurement.NAME]`` table give the
    same fit bit for bit; and that fit is the plain one-set MAP at its σ and λ (the kind's own Problem, no
    stack), at MacKay's fixed point of the one-set evidence (calib.estimators.evidence.evidence_terms) to the
    rule's 1 % stopping tolerance."""
    rig, data = ur10_case
    one = fit(rig, data)
    text = UR10_SETUP.read_text().replace("[measurement]", "[measurement.tracker]")
    (tmp_path / "named.toml").write_text(text)
    stack = build_stack(load_robot(UR10), load_setup(tmp_path / "named.toml"))
    assert stack.names == ("tracker",) and RigStack.of(rig).names == ("points",)
    named = fit_stack(stack, SetsData({"tracker": data})).of("tracker")
    np.testing.assert_array_equal(named.result.estimate, one.result.estimate)
    assert named.sigma == one.sigma and named.prior_scale == one.prior_scale
    assert one.result.nuisance.names[0] == "tracker.x"  # one set's nuisance keeps the kind's own names
    # the plain one-set MAP at the fit's σ and λ, from the nominal robot
    lam, sigma = one.prior_scale.value, one.sigma
    prior = Prior.from_spec(one.rig) if one.selection.rig is not one.calibration.rig else base_prior(one.selection)
    plain = Problem(one.rig, data, prior=prior.scaled(lam), sigma=sigma)
    again = normal_lm(plain, NormalLMOptions(), sigma=sigma)
    scale = np.abs(one.result.estimate) + plain.scale(1e-6, 1e-6)
    assert np.max(np.abs(again.estimate - one.result.estimate) / scale) < 1e-6
    # MacKay's one-set equations at the estimate, by the evidence module's own kernel
    column = plain.scale(0.010, math.radians(1.0))
    cost, H, g = plain.data_normal_equations(one.result.estimate, column)
    p = plain.n_robot
    u = prior.root_matrix @ (one.result.dk - prior.mean)
    terms = evidence_terms(H, g, cost, plain.n_data, p, prior.root_matrix, column, u)
    gamma = terms.effective_parameters(lam, sigma)
    e = np.asarray(one.result.residuals).ravel()
    assert gamma == pytest.approx(one.prior_scale.effective_parameters, rel=0.01)
    assert math.sqrt(u @ u / gamma) == pytest.approx(lam, rel=0.02)
    assert math.sqrt(e @ e / (terms.n - gamma)) == pytest.approx(sigma, rel=0.02)
    assert one.sigma_estimate.dof == round(terms.n - gamma)


@pytest.mark.parametrize("options", [dict(), dict(prior_scale="setup"), dict(fixed_sigma=True), dict(sigma=2e-4),
                                     dict(loss="soft_l1"), dict(method="lse"), dict(method="ekf"),
                                     dict(method="online-ekf"), dict(use_prior=False)])
def test_every_option_gives_one_schema_for_one_set_and_two(options):
    """Every σ option, robust loss and method runs through the one fit for one set and for two, and reports per
    set a σ, its source and its redundancy, and one prior scale; the online EKF keeps the setup's σ and prior."""
    stack = build_stack(load_robot(mybot_urdf()), parse_setup_text(TWO_SETS))
    _, data = two_set_data(stack, 15, np.random.default_rng(4), 0.0005, 0.0001)
    opts = KindRunOptions(**options)
    for cal in (fit_stack(stack, data, opts), fit_stack(stack.subset(("laser",)), SetsData({"laser": data.sets["laser"]}), opts)):
        assert set(cal.sigmas) == set(cal.names) and cal.converged
        for name, s in cal.sigmas.items():
            assert s.value > 0 and s.dof > 0 and s.source
            assert cal.of(name).sigma == s.value
        if options.get("method") == "online-ekf":
            assert {s.source for s in cal.sigmas.values()} == {"setup (online EKF)"}
            assert cal.prior_scale.rule == "setup" and cal.prior_scale.value == 1.0
        elif "sigma" in options:
            assert {s.value for s in cal.sigmas.values()} == {2e-4}
        elif options.get("fixed_sigma"):
            assert {s.source for s in cal.sigmas.values()} == {"setup"}
        else:
            assert {s.source for s in cal.sigmas.values()} <= {"evidence", "estimated"}
        assert cal.prior_scale.rule == ("setup" if options.get("prior_scale") == "setup" or not options.get(
            "use_prior", True) or options.get("method") == "online-ekf" else "evidence")


@pytest.mark.parametrize("fixed_sigma", [False, True])
def test_data_the_nominal_robot_fits_exactly_are_calibrated_not_crashed(fixed_sigma, tmp_path):
    """Noise-free data of the nominal robot itself (a simulation with no errors, or a `calib poses` file whose
    measured columns hold the nominal predictions): the fit starts at its minimum, the σ rule still runs there (its
    degrees of freedom counted; before, NaN, and `calib run` raised a ValueError), σ falls to its floor (or stays at
    the setup's with --fixed-sigma), and the estimate stays at zero."""
    rig = load_rig(UR10, UR10_SETUP)
    from typer.testing import CliRunner

    from calib.cli import app

    path = tmp_path / "exact.csv"
    made = CliRunner().invoke(app, ["simulate", "--urdf", str(UR10), "--setup", str(UR10_SETUP), "--poses", "40",
                                    "--errors", "none", "--noise", "0", "--out", str(path)])
    assert made.exit_code == 0, made.output
    cal = fit(rig, read_data(path, rig), KindRunOptions(fixed_sigma=fixed_sigma))
    estimate = cal.sigma_estimate
    assert cal.result.converged and np.abs(cal.result.dk).max() < 1e-12
    # the rows less the nuisance (tracker pose and marker offset) and the γ robot directions the prior leaves
    assert 3 * 40 - 9 - len(cal.rig.parameters) <= estimate.dof <= 3 * 40 - 9, estimate
    assert (estimate.source == "setup") if fixed_sigma else (estimate.source == "floor"), estimate


def test_the_sigma_rule_settles_at_a_start_that_is_already_a_minimum():
    """normal_lm stopping at once on its gradient test (as at the exact start of noise-free nominal data, where the
    gradient is rounding) still lets the σ and prior-scale rule run at that point: its degrees of freedom are
    counted (NaN before, which `calib run` could not turn into an integer) and σ is re-chosen from the data."""
    from calib.estimators.evidence import EvidenceRule

    rig = load_rig(UR10, UR10_SETUP)
    rng = np.random.default_rng(6)
    dk = rng.normal(size=len(rig.parameters)) * rig.parameters.scale(1e-3, np.deg2rad(0.1))
    data = points.simulate_set(rig, points.sample_poses(rig, 30, rng), dk, rng, True)[0]
    prior = Prior.from_spec(rig)
    rule = EvidenceRule(prior, 1e-7, 1e-4)
    result = normal_lm(Problem(rig, data, prior=prior, sigma=1e-4), NormalLMOptions(gtol=1e30), sigma=1e-4,
                       retune=rule)
    assert result.iterations == 1  # no step taken: the gradient test stopped it at the start
    assert math.isfinite(rule.dof) and 0 < rule.dof < 3 * 30 and rule.updates >= 1
    assert result.sigma == pytest.approx(rule.sigma) and result.sigma != 1e-4
