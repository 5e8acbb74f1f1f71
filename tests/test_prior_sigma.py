"""The prior on the physical errors and σ from the data: MUKCa's real Panda (leave one placement out), the
UR10 tracker noise-free (exact through the written URDF), the base set's marginal prior, the robust loss."""

from __future__ import annotations

import logging

import numpy as np
import pinocchio as pin
import pytest

from calib.analysis.gauge import base_prior, select_base, without_gauge
from calib.estimators import LMOptions, Prior
from calib.estimators.lm import levenberg_marquardt
from calib.estimators.problem import Problem
from calib.measurements.kinds import points, sockets
from calib.measurements.mukca import read_mukca
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir, robots_dir
from calib.model.rig import load_rig
from calib.model.transforms import xyz_rpy_matrix
from calib.model.urdf_writer import calibrated_urdf, with_fixed_links
from calib.runs.kinds import SIGMA_FLOOR, KindRunOptions, fit

TRACKER = xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0])
OFFSET = np.array([[0.03, -0.02, 0.08]])


@pytest.fixture(scope="module")
def mukca():
    logging.disable(logging.WARNING)  # the shipped URDF references meshes that are not shipped
    folder = mukca_panda_dir()
    yield load_rig(folder / "mukca_panda.urdf", folder / "mukca_panda.toml"), read_mukca(folder / "panda_3")
    logging.disable(logging.NOTSET)


@pytest.fixture(scope="module")
def ur10():
    return load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                    robots_dir() / "ur10_points" / "ur10_points.toml")


def _held_out_rms(rig, data, options: KindRunOptions) -> np.ndarray:
    """(6,) held-out consistency RMS [m] of each placement, trained on the five others."""
    out = []
    for test in data.placements:
        cal = fit(rig, data.of_placements([p for p in data.placements if p != test]), options)
        out.append(sockets.evaluate_placements(cal.rig, data.of_placements([test]), cal.result.dk)[0].consistency_rms)
    return np.array(out)


def test_mukca_leave_one_out_with_defaults(mukca):
    """Defaults (base set, the physical prior's marginal, σ from the residuals): median held-out RMS <= 0.216 mm,
    and every candidate with the physical prior gives the same held-out figures (to 1 µm)."""
    rig, data = mukca
    default = _held_out_rms(rig, data, KindRunOptions())
    every = _held_out_rms(rig, data, KindRunOptions(selection="all"))
    print("held-out RMS [mm]", np.round(default * 1e3, 4), "median", np.median(default) * 1e3)
    assert np.median(default) <= 0.216e-3
    assert np.abs(default - every).max() < 1e-6


def test_mukca_sigma_is_estimated_and_reported(mukca):
    """σ comes from the residuals (the setup's 0.2 mm is the start), the training RMS per coordinate over the
    redundancy: the rows less the nuisance and the γ directions the data determine (at the setup's prior, γ at
    λ = 1, a little below the rank: the prior decides the rest); with the prior's scale from the data (the
    default) the same rule at the chosen λ; ``fixed_sigma`` keeps the setup's."""
    rig, data = mukca
    train = data.of_placements(data.placements[1:])
    cal = fit(rig, train, KindRunOptions(prior_scale="setup"))
    est = cal.sigma_estimate
    e = np.asarray(cal.result.residuals).ravel()
    rows = Problem(cal.rig, train).n_data
    pair_rows = rows - e.size
    gamma = cal.prior_scale.effective_parameters
    assert cal.prior_scale.rule == "setup" and cal.prior_scale.value == 1.0
    assert cal.selection.rank - 3 < gamma < cal.selection.rank
    assert est.source == "estimated" and est.setup == 2e-4 and est.dof == round(rows - 3 * 10 - gamma)
    observation = Problem(cal.rig, train).observation
    full = observation.evaluate(cal.result.dk, cal.result.nuisance_estimate)[0]
    assert pair_rows == len(observation.pairs)
    assert cal.sigma == pytest.approx(np.sqrt(full @ full / est.dof), rel=0.02)
    assert 0.5e-4 < cal.sigma < 1.9e-4
    chosen = fit(rig, train)
    assert chosen.sigma_estimate.source == "evidence" and chosen.prior_scale.rule == "evidence"
    full = observation.evaluate(chosen.result.dk, chosen.result.nuisance_estimate)[0]
    gamma = chosen.prior_scale.effective_parameters
    assert chosen.sigma == pytest.approx(np.sqrt(full @ full / (rows - 3 * 10 - gamma)), rel=0.02)
    assert chosen.sigma_estimate.dof == round(rows - 3 * 10 - gamma)
    fixed = fit(rig, train, KindRunOptions(fixed_sigma=True))
    assert fixed.sigma == 2e-4 and fixed.sigma_estimate.source == "setup"


def test_base_prior_is_the_marginal_of_the_physical_prior(mukca):
    """On a base set the prior is ``Σ_b + K Σ_r Kᵀ`` (correlated), and K reproduces the dropped columns."""
    rig, data = mukca
    sel = select_base(rig, data)
    prior = base_prior(sel)
    physical = Prior.from_spec(sel.rig)
    C = np.linalg.inv(prior.information)
    assert np.all(np.diag(C) >= physical.sigma**2 * (1 - 1e-9))
    assert np.diag(C).max() > 4 * physical.sigma.max() ** 2  # some base parameters stand for large combinations
    free = without_gauge(rig)
    problem = Problem(free, data)
    _, J = problem.evaluate(problem.x0)
    b = [free.parameters.index(n) for n in sel.rig.parameters.names]
    r = [free.parameters.index(n) for n in sel.dependent]
    P = np.eye(len(J)) - J[:, len(free.parameters):] @ np.linalg.pinv(J[:, len(free.parameters):])
    A_b, A_r = P @ J[:, b], P @ J[:, r]
    assert np.linalg.norm(A_r - A_b @ sel.combination) < 1e-6 * np.linalg.norm(A_r)


def test_ur10_noise_free_defaults_give_the_true_robot_through_the_urdf(ur10):
    """Noise-free tracker data, 100 training poses, defaults: the written URDF (plain Pinocchio FK, the marker
    as its fixed link) reproduces 100 held-out true marker positions to 1e-6 m after a rigid fit; σ fell to
    its floor."""
    rng = np.random.default_rng(7)
    lo, hi = ur10.sampling_ranges.T
    q = rng.uniform(lo, hi, (200, len(lo)))
    dk = rng.uniform(-1, 1, len(ur10.parameters)) * ur10.parameters.scale(0.01, np.deg2rad(1))
    data = points.simulate(ur10, q, dk, TRACKER, OFFSET, rng)
    train, test = data.subset(np.arange(100)), data.subset(np.arange(100, 200))
    cal = fit(ur10, train)
    assert cal.sigma_estimate.source == "floor" and cal.sigma == pytest.approx(SIGMA_FLOOR * 1e-4)
    links = points.fixed_links(cal.rig, cal.result.nuisance_estimate)
    model = pin.buildModelFromXML(with_fixed_links(calibrated_urdf(cal.rig, cal.result.dk), links))
    pdata, frame = model.createData(), model.getFrameId("m1")
    predicted = []
    for qi in test.q:
        pin.framesForwardKinematics(model, pdata, qi)
        predicted.append(pdata.oMf[frame].translation.copy())
    predicted, true = np.array(predicted), test.points[:, 0]
    a, b = predicted - predicted.mean(0), true - true.mean(0)  # Kabsch: the rigid fit of URDF root to tracker
    U, _, Vt = np.linalg.svd(a.T @ b)
    D = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    residual = a @ (U @ D @ Vt) - b
    print("largest held-out gap after a rigid fit [m]", np.abs(residual).max())
    assert np.linalg.norm(residual, axis=1).max() <= 1e-6


def test_robust_loss_leaves_the_prior_rows_alone(ur10):
    """soft_l1 with a prior: the prior's rows get least squares (weight 1 in the loss), the data rows the loss.

    The optimum then satisfies the gradient condition of ``Σ rho(e_data) + ||prior rows||²``: checked at the
    solution with the loss's own weights."""
    rng = np.random.default_rng(3)
    lo, hi = ur10.sampling_ranges.T
    q = rng.uniform(lo, hi, (40, len(lo)))
    dk = rng.uniform(-1, 1, len(ur10.parameters)) * ur10.parameters.scale(0.01, np.deg2rad(1))
    data = points.simulate(ur10, q, dk, TRACKER, OFFSET, rng, sigma=1e-4)
    full = without_gauge(ur10)
    sigma = 2e-3  # a strong prior (σ / σ_prior = 0.2), so that its rows are large
    problem = Problem(full, data, prior=Prior.from_spec(full), sigma=sigma)
    f_scale = 1e-4
    result = levenberg_marquardt(problem, LMOptions(loss="soft_l1", f_scale=f_scale), sigma=sigma)
    e, J = problem.evaluate(result.estimate)
    n = problem.n_data
    assert np.abs(e[n:]).max() > 10 * f_scale  # the prior's rows are far in the loss's tail
    w = np.ones_like(e)
    w[:n] = 1 / np.sqrt(1 + (e[:n] / f_scale) ** 2)  # soft_l1's rho'
    gradient = J.T @ (w * e) * problem.scale(0.01, np.deg2rad(1))
    assert np.abs(gradient).max() < 1e-6 * np.abs(J.T @ e * problem.scale(0.01, np.deg2rad(1))).max()
