"""Identifiability analysis, base parameters, the analyze CLI, and the MAP prior."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.analysis.identifiability import AnalysisOptions, analyze, observability_indices, require_identifiable, scaled_jacobian
from calib.analysis.base_parameters import write_base_setup
from calib.cli import app
from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.bundled import mybot_urdf
from calib.errors import IdentifiabilityError, SetupError
from calib.files import OutputExists
from calib.estimators import Prior, calibrate
from calib.model.noise import NoiseModel
from calib.model.rig import load_rig
from calib.model.setup_file import PriorSpec
from calib.measurements.simulation import sample_poses, simulate

DEG = np.pi / 180


@pytest.fixture(scope="module")
def q150(mybot):
    return sample_poses(mybot, 150, np.random.default_rng(0))


@pytest.fixture(scope="module")
def full(mybot):
    """The generic 48-parameter model in the paper's additive-Euler error model (the null space below is its)."""
    return mybot.with_parameters(mybot.parameter_set("full", error_model="euler"))


def direction(rig, coefficients: dict[str, float]) -> np.ndarray:
    """A unit vector in scaled units from ``{name: coefficient}``."""
    v = np.zeros(len(rig.parameters))
    for name, c in coefficients.items():
        v[rig.parameters.index(name)] = c
    return v / np.linalg.norm(v)


# ------------------------------------------------------------------ rank and null space
def test_paper_selection_has_full_rank(mybot, q150):
    """The paper's 34 parameters have full rank on 150 random measurable poses; j7.theta ~ lm.theta is the weak pair."""
    report = analyze(mybot, q150)
    assert report.rank == 34 and report.identifiable and report.unidentifiable == ()
    assert np.isfinite(report.condition_number) and report.condition_number > 100
    a, b, rho = report.correlated[0]
    assert {a, b} == {"j7.theta", "lm.theta"} and rho < -0.99
    assert report.base == mybot.parameters.names and report.redundant == ()


def test_generic_model_rank_and_named_null_space(full, q150):
    """The generic 48-parameter MyBot model has rank 34; the analysis names the joint-axis redundancies."""
    report = analyze(full, q150)
    assert report.n_parameters == 48 and report.rank == 34 and len(report.null_space) == 14
    named = [set(d.names) for d in report.null_space]
    # a joint's theta error and the next origin's rotation about the same z axis; a shift along the axis
    for pair in ({"j1.theta", "j2.beta"}, {"j1.y", "j2.z"}, {"j7.theta", "lm.theta"}):
        assert any(pair <= names for names in named), pair
    assert "j1.x" not in report.unidentifiable and "j1.theta" in report.unidentifiable


def test_analytic_null_vectors_lie_in_the_null_space(full, q150):
    """Directions derived by hand (Rz(c) moved across joints 1 and 7) leave every spot unchanged."""
    A = scaled_jacobian(full, q150)
    by_hand = [
        direction(full, {"j1.theta": 1.0, "j2.beta": 1.0}),  # Rz(c) Rx(-90) = Rx(-90) Ry(c) at joint 2
        direction(full, {"j1.y": 1.0, "j2.z": -1.0}),  # z1 = +Y0: shift along joint 1's axis
        direction(full, {"j7.theta": 1.0, "lm.theta": -1.0, "lm.y": -0.05 * DEG / 0.010}),
    ]
    for v in by_hand:
        assert np.linalg.norm(A @ v) < 1e-10 * np.linalg.norm(A, 2)
    # and a direction that is not redundant is seen
    assert np.linalg.norm(A @ direction(full, {"j1.theta": 1.0, "j2.beta": -1.0})) > 1e-2 * np.linalg.norm(A, 2)


def test_adding_one_redundant_parameter_is_caught(mybot, q150):
    """Adding j2.beta to the paper's set makes exactly j1.theta and j2.beta unidentifiable."""
    rig = mybot.with_parameters(mybot.parameter_set("custom", mybot.parameters.names + ("j2.beta",)))
    report = analyze(rig, q150)
    assert report.rank == 34 and set(report.unidentifiable) == {"j1.theta", "j2.beta"}
    assert report.redundant in (("j2.beta",), ("j1.theta",)) and len(report.null_space) == 1
    with pytest.raises(IdentifiabilityError) as e:
        require_identifiable(report)
    assert e.value.unidentifiable == report.redundant and e.value.min_poses is None


def test_too_few_poses_give_min_poses(mybot, q150):
    """Four poses (24 rows) give rank at most 24 of 34, and the error says 6 poses are needed at least."""
    report = analyze(mybot, q150[:4])
    assert report.rank <= 24 and report.min_poses == 6 and len(report.null_space) == 34 - len(report.base)
    with pytest.raises(IdentifiabilityError) as e:
        require_identifiable(report)
    assert e.value.min_poses == 6


def test_observability_indices_definitions():
    """O1-O5 follow Sun & Hollerbach's formulas on known singular values, and vanish when deficient."""
    o = observability_indices(np.array([4.0, 2.0, 1.0]), n_poses=4)
    assert o.o1 == pytest.approx(2.0 / 2.0) and o.o2 == pytest.approx(0.25) and o.o3 == pytest.approx(1.0)
    assert o.o4 == pytest.approx(0.25) and o.o5 == pytest.approx(1.0 / 1.75)
    assert observability_indices(np.array([4.0, 2.0, 0.0]), n_poses=4).o1 == 0.0


def test_more_poses_raise_the_smallest_singular_value(mybot, q150):
    """O3 grows with the number of poses: 150 poses see every direction better than 20 of them."""
    assert analyze(mybot, q150).indices.o3 > analyze(mybot, q150[:20]).indices.o3


# ------------------------------------------------------------------ base parameters
@pytest.mark.parametrize("method", ["ordered", "qr"])
def test_generic_base_set_is_34_identifiable(mybot, full, q150, method):
    """Both rules reduce MyBot's generic model to 34 parameters with full rank on other poses."""
    report = analyze(full, q150, options=AnalysisOptions(base_method=method))
    assert len(report.base) == 34
    base_rig = mybot.with_parameters(mybot.parameter_set("custom", report.base))
    other = sample_poses(mybot, 60, np.random.default_rng(7))
    assert analyze(base_rig, other).rank == 34


def test_ordered_base_set_is_the_papers(mybot, full, q150):
    """The ordered rule (D-H kinds first) recovers exactly the paper's 34-parameter selection."""
    assert analyze(full, q150).base == mybot.parameters.names


def test_base_setup_file_round_trip(mybot, full, q150, tmp_path):
    """The written setup loads, selects the base set, keeps the rest, and is not overwritten without force."""
    names = analyze(full, q150, options=AnalysisOptions(base_method="qr")).base
    out = tmp_path / "base.toml"
    write_base_setup(full, names, out, comments=["test"])
    rig = load_rig(mybot_urdf(), out)
    assert rig.parameters.names == names and rig.setup.preset == "custom"
    assert laser_screen(rig).screen.size.tolist() == laser_screen(mybot).screen.size.tolist()
    with pytest.raises(OutputExists):
        write_base_setup(full, names, out)
    with pytest.raises(SetupError):
        write_base_setup(full, ("j1.x", "j9.q"), tmp_path / "bad.toml")


# ------------------------------------------------------------------ CLI
def run_cli(*args: str):
    return CliRunner().invoke(app, list(args), catch_exceptions=False)


@pytest.mark.parametrize("full_model", [False, True])
def test_cli_matches_api(mybot, full, tmp_path, full_model):
    """`calib analyze --poses N --seed S --json` reports what analyze() gives on the same poses."""
    out = tmp_path / "r.json"
    args = ["analyze", "--poses", "40", "--seed", "3", "--json", str(out)] + (["--full"] * full_model)
    result = run_cli(*args)
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    rig = mybot.with_parameters(mybot.parameter_set("full")) if full_model else mybot
    api = analyze(rig, sample_poses(rig, 40, np.random.default_rng(3)))
    assert doc["rank"] == api.rank and doc["n_parameters"] == api.n_parameters
    np.testing.assert_allclose(doc["singular_values"], api.singular_values, rtol=1e-10, atol=1e-14)
    assert doc["unidentifiable"] == list(api.unidentifiable) and doc["base_parameters"] == list(api.base)
    assert (doc["condition_number"] is None) == (not np.isfinite(api.condition_number))


def test_cli_measurements_file(mybot, tmp_path):
    """--measurements analyses the file's poses; giving --poses as well is refused with exit code 2."""
    from calib.measurements.dataset import write_measurements

    sim = simulate(mybot, 12, np.random.default_rng(5), errors="paper", noise=NoiseModel("uniform", 0.002))
    path = tmp_path / "m.csv"
    write_measurements(path, sim.measurements)
    out = tmp_path / "r.json"
    assert run_cli("analyze", "--measurements", str(path), "--json", str(out)).exit_code == 0
    assert json.loads(out.read_text())["rank"] == analyze(mybot, sim.measurements.q).rank
    assert run_cli("analyze", "--measurements", str(path), "--poses", "5").exit_code == 2


def test_cli_base_setup(tmp_path):
    """`calib analyze --full --base-setup F` writes a 34-parameter setup; a second run needs --force."""
    out = tmp_path / "base.toml"
    assert run_cli("analyze", "--full", "--poses", "60", "--base-setup", str(out)).exit_code == 0
    assert len(load_rig(mybot_urdf(), out).parameters) == 34
    assert run_cli("analyze", "--full", "--poses", "60", "--base-setup", str(out)).exit_code == 2
    assert run_cli("analyze", "--full", "--poses", "60", "--base-setup", str(out), "--force").exit_code == 0
    assert run_cli("analyze", "--base-method", "svd").exit_code == 2


# ------------------------------------------------------------------ priors (MAP)
@pytest.fixture(scope="module")
def few_pose_data(mybot):
    noise = NoiseModel("uniform", 0.002)
    return simulate(mybot, 8, np.random.default_rng(1), errors="paper", noise=noise), noise


@pytest.mark.parametrize("method", ["lm", "lse"])
def test_map_estimate_is_stationary(mybot, few_pose_data, method):
    """With a prior, lm and lse stop where the MAP objective's gradient vanishes."""
    sim, noise = few_pose_data
    prior = Prior.from_spec(mybot)
    res = calibrate(mybot, sim.measurements, method, sigma=noise.sigma, prior=prior)
    spots, J = laser_screen(mybot).spots_and_jacobian(sim.measurements.q, res.estimate)
    r = (sim.measurements.spots - spots).ravel()
    data_grad = J.reshape(-1, 34).T @ r / noise.sigma**2
    grad = data_grad - (res.estimate - prior.mean) / prior.sigma**2
    assert res.converged
    assert np.max(np.abs(grad * prior.sigma)) < 1e-6 * np.max(np.abs(data_grad * prior.sigma))
    # the posterior covariance is tighter than the prior's
    assert np.all(res.std < prior.sigma)


def test_prior_makes_three_poses_solvable(mybot):
    """Three poses (18 equations, 34 unknowns) give a finite posterior only with the prior."""
    noise = NoiseModel("uniform", 0.002)
    sim = simulate(mybot, 3, np.random.default_rng(2), errors="paper", noise=noise)
    assert analyze(mybot, sim.measurements.q).rank <= 18
    prior = Prior.from_spec(mybot)
    res = calibrate(mybot, sim.measurements, "lm", sigma=noise.sigma, prior=prior)
    assert res.converged and np.all(np.isfinite(res.std)) and np.all(res.std <= prior.sigma + 1e-15)
    # in prior units, the 16 directions the data cannot see keep exactly the prior's variance
    eig = np.linalg.eigvalsh(res.covariance / np.outer(prior.sigma, prior.sigma))
    assert np.sum(eig > 1 - 1e-6) == 16 and eig[-1] < 1 + 1e-6


def test_prior_overrides(mybot):
    """[prior.sigma] overrides set one parameter's sigma; a name that is on no joint raises SetupError."""
    prior = Prior.from_spec(mybot, PriorSpec(overrides={"lm.x": 0.002, "j1.y": 0.5}))
    assert prior.sigma[mybot.parameters.index("lm.x")] == 0.002
    assert prior.sigma[mybot.parameters.index("j1.x")] == 0.010
    with pytest.raises(SetupError, match="j9.x"):
        Prior.from_spec(mybot, PriorSpec(overrides={"j9.x": 0.001}))
