"""The normal-equations LM stops at a minimum reached to rounding, where every further step is rejected.

Before, only an accepted step could end the run: at such a minimum the damping doubled on every rejected step
until it overflowed (``inf * 0`` in ``mu I``: RuntimeWarning "invalid value encountered in multiply"), then the
steps were NaN until ``max_iterations`` (seen on TALOS cross-validation folds and, with another Cholesky, on
MUKCa's data with σ fixed).
"""

from __future__ import annotations

import logging
import warnings

import numpy as np
import pytest

from calib.analysis.gauge import base_prior, select_base
from calib.estimators.lm_normal import NormalLMOptions, normal_lm
from calib.estimators.problem import Problem
from calib.measurements.mukca import read_mukca
from calib.model.bundled import mukca_panda_dir
from calib.model.rig import load_rig


@pytest.fixture(scope="module")
def mukca_problem():
    logging.disable(logging.WARNING)  # the shipped URDF names meshes that are not shipped
    try:
        folder = mukca_panda_dir()
        rig = load_rig(folder / "mukca_panda.urdf", folder / "mukca_panda.toml")
        train = read_mukca(folder / "panda_3")
        train = train.of_placements(train.placements[1:])
        selection = select_base(rig, train)
    finally:
        logging.disable(logging.NOTSET)
    return Problem(selection.rig, train, prior=base_prior(selection), sigma=2e-4)


def test_restart_at_the_minimum_stops_at_once_without_warnings(mukca_problem):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        first = normal_lm(mukca_problem, sigma=2e-4)
        again = normal_lm(mukca_problem, NormalLMOptions(ftol=1e-15, xtol=1e-15), sigma=2e-4, x0=first.estimate)
    assert first.converged and again.converged, (first.message, again.message)
    assert again.iterations < 20, again.message  # before: max_iterations (200), through an overflowed damping
    assert np.all(np.isfinite(again.estimate))
    assert again.cost_history[-1] <= first.cost_history[-1] * (1 + 1e-12)
    np.testing.assert_allclose(again.estimate, first.estimate, atol=1e-7)  # flat combinations drift by nm


def test_damping_bound_stops_a_run_that_no_step_improves(mukca_problem):
    """Tolerances of 0 leave only the damping's bound to end a run at the minimum: it ends, with no NaN."""
    x = normal_lm(mukca_problem, sigma=2e-4).estimate  # [dk; nuisance]
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        result = normal_lm(mukca_problem, NormalLMOptions(ftol=0.0, xtol=0.0, gtol=0.0, max_iterations=500),
                           sigma=2e-4, x0=x)
    assert result.stop_reason in ("solver", "no_progress") and result.iterations < 500, result.message
    assert np.all(np.isfinite(result.estimate))



def test_covariance_from_the_runs_normal_equations_is_the_jacobians(mukca_problem):
    """The result's covariance, taken from the run's last normal equations, equals the one from the tall Jacobian
    at the estimate (prior rows included: the run's last matrix is taken one Gauss-Newton step before the estimate,
    a step whose decrement is below dtol = 1e-10 of the cost; standard deviations to 1e-5, 4e-6 on MUKCa's data),
    and the evidence's one run ends at its own fixed point."""
    from calib.estimators.evidence import EvidenceRule
    from calib.estimators.result import covariance

    result = normal_lm(mukca_problem, sigma=2e-4)
    _, J = mukca_problem.evaluate(result.estimate)
    C = covariance(J, 2e-4)
    np.testing.assert_allclose(result.covariance, C, rtol=1e-5, atol=1e-6 * np.abs(C).max())
    np.testing.assert_allclose(result.std, np.sqrt(np.diag(C))[: len(result.std)], rtol=1e-5)
    rule = EvidenceRule(mukca_problem.prior, 2e-7, 2e-4)
    tuned = normal_lm(mukca_problem, sigma=2e-4, retune=rule)
    assert tuned.converged and 0 < rule.updates and 0.01 < rule.scale < 1
    problem = mukca_problem.with_sigma(tuned.sigma)
    scale = problem.scale(0.010, np.deg2rad(1.0))
    again = rule(problem, tuned.estimate, *problem.data_normal_equations(tuned.estimate, scale), scale)
    assert again is None  # λ and σ at the end give themselves back within 1 %
