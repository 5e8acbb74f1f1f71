"""The sockets kind on MUKCa's real Panda data: Jacobian, reader, gauge, a held-out split, the written URDF."""

from __future__ import annotations

import json
import logging

import numpy as np
import pinocchio as pin
import pytest
from fd import assert_jacobian_matches_fd
from socket_helpers import simulated_sockets
from typer.testing import CliRunner

from calib.analysis.base_parameters import base_columns, null_directions
from calib.analysis.gauge import _projected_robot_block
from calib.cli import app
from calib.errors import InputError, MeasurementFileError
from calib.estimators import Prior
from calib.estimators.problem import Problem
from calib.measurements.kinds import kind_of, read_data, sockets
from calib.measurements.mukca import read_mukca
from calib.model.bundled import mukca_panda_dir
from calib.model.rig import load_rig
from calib.model.setup_file import parse_setup_text
from calib.model.urdf_writer import calibrated_urdf
from calib.runs.kinds import fit

FOLDER = mukca_panda_dir()
SETUP = (FOLDER / "mukca_panda.toml").read_text()


@pytest.fixture(scope="module")
def rig():
    logging.disable(logging.WARNING)  # the shipped URDF references meshes that are not shipped
    yield load_rig(FOLDER / "mukca_panda.urdf", FOLDER / "mukca_panda.toml")
    logging.disable(logging.NOTSET)


@pytest.fixture(scope="module")
def data():
    return read_mukca(FOLDER / "panda_3")


@pytest.fixture(scope="module")
def split(rig, data):
    """Train on five placements, hold out 'backcenter'."""
    train = data.of_placements([p for p in data.placements if p != "backcenter"])
    return fit(rig, train), data.of_placements(["backcenter"])


def test_jacobian_matches_finite_differences(rig, data):
    """J over [dk; socket centres] (point rows and distance rows) matches central differences to 1e-6."""
    rng = np.random.default_rng(3)
    part = data.subset(rng.choice(len(data), 40, replace=False))
    part = part.subset(np.argsort(part.placement, kind="stable"))
    obs = sockets.SocketObservation(rig, data)
    x = np.concatenate([rng.normal(0, 1e-3, len(rig.parameters)), obs.nuisance.initial + rng.normal(0, 1e-3, len(obs.nuisance))])
    p = len(rig.parameters)
    assert_jacobian_matches_fd(obs, x, p)
    assert obs.n_data == 3 * len(data) + len(data.placements)


def test_nominal_figures_match_mukca(rig, data):
    """The nominal URDF leaves 3.3-3.9 mm RMS and a median distance error near 0.8 mm, as MUKCa reports."""
    figures = sockets.evaluate_placements(rig, data, np.zeros(len(rig.parameters)))
    rms = [f.consistency_rms for f in figures]
    assert len(figures) == 6 and 3.3e-3 < min(rms) and max(rms) < 3.9e-3
    assert 0.6e-3 < np.median([f.distance_error for f in figures]) < 1.0e-3


def test_gauge_base_rotations_are_small_but_not_null(split):
    """Base translations are exactly null once the centres are free; base rotations are ~1e-3 σmax, not 0."""
    ratio = split[0].selection.gauge_sigma_ratio
    for axis in "xyz":
        assert ratio[f"panda_joint1.{axis}"] < 1e-12
    for angle in ("alpha", "beta", "theta"):
        assert 1e-4 < ratio[f"panda_joint1.{angle}"] < 1e-2
    assert not any(name.startswith("panda_joint1.") for name in split[0].rig.parameters.names)


def test_projected_block_is_the_explicit_projection(rig, data):
    """The (p + k)-row R22 of one QR has the column norms, singular values, base set and null directions of the
    explicitly projected (m, p) robot block, on the real Jacobian with every candidate parameter."""
    problem = Problem(rig, data.of_placements(data.placements[:3]))
    _, J = problem.evaluate(problem.x0)
    A, p = J * problem.scale(0.010, np.deg2rad(1.0)), problem.n_robot
    Q = np.linalg.qr(A[:, p:])[0]
    explicit = A[:, :p] - Q @ (Q.T @ A[:, :p])
    R22, s_all = _projected_robot_block(A, p)
    assert R22.shape == (p, p)
    np.testing.assert_allclose(s_all, np.linalg.svd(A, compute_uv=False), rtol=1e-12, atol=1e-15 * s_all[0])
    norms = np.linalg.norm(explicit, axis=0)
    np.testing.assert_allclose(np.linalg.norm(R22, axis=0), norms, rtol=0, atol=1e-13 * norms.max())
    s, s_ref = np.linalg.svd(R22, compute_uv=False), np.linalg.svd(explicit, compute_uv=False)
    np.testing.assert_allclose(s, s_ref, rtol=0, atol=1e-13 * s_ref[0])
    rank = int(np.sum(s_ref > 1e-8 * s_all[0]))
    assert 20 < rank < p
    cols = base_columns(R22, rank, "ordered", rig.parameters)
    assert cols == base_columns(explicit, rank, "ordered", rig.parameters)
    names = rig.parameters.names
    assert [d.describe() for d in null_directions(R22, cols, names)] == \
        [d.describe() for d in null_directions(explicit, cols, names)]


@pytest.mark.parametrize("with_prior", [False, True])
def test_structured_normal_equations_equal_the_dense_ones(rig, data, with_prior):
    """``Problem.normal_equations`` from the centres' structure equals (J S)ᵀ(J S) and (J S)ᵀe of the dense J,
    with the pairs' distance rows and without them, at a point off the nominal."""
    rng = np.random.default_rng(3)
    part = data.of_placements(data.placements[:2])
    for with_distances in (True, False):
        problem = Problem(rig, part, prior=Prior.from_spec(rig) if with_prior else None,
                          sigma=2e-4 if with_prior else None)
        if not with_distances:
            problem.observation = sockets.SocketObservation(rig, part, with_distances=False)
            problem.n_data = problem.observation.n_data
        assert bool(problem.observation.pairs) == with_distances
        scale = problem.scale(0.010, np.deg2rad(1.0))
        x = problem.x0 + scale * rng.normal(size=problem.n_parameters)
        e, J = problem.evaluate(x)
        A = J * scale
        cost, H, g = problem.normal_equations(x, scale)
        H_ref = A.T @ A
        np.testing.assert_allclose(H, H_ref, rtol=0, atol=1e-12 * np.abs(H_ref).max())
        np.testing.assert_allclose(g, A.T @ e, rtol=0, atol=1e-12 * np.abs(A.T @ e).max())
        assert cost == pytest.approx(float(e @ e), rel=1e-12)


def test_held_out_placement_improves(split):
    """Trained on five placements, the held-out one drops from 3.8 mm to below 0.3 mm RMS, 0.70 to below 0.1 mm."""
    cal, held = split
    nominal = sockets.evaluate_placements(cal.rig, held, np.zeros(len(cal.rig.parameters)))[0]
    after = sockets.evaluate_placements(cal.rig, held, cal.result.dk)[0]
    assert cal.result.converged
    assert after.consistency_rms < 0.3e-3 < 3.5e-3 < nominal.consistency_rms
    assert after.distance_error < 0.1e-3 < nominal.distance_error


def test_calibrated_urdf_in_plain_pinocchio(split):
    """The written URDF, parsed by Pinocchio alone, puts ball_link where the estimator does (1e-12 m)."""
    cal, held = split
    model = pin.buildModelFromXML(calibrated_urdf(cal.rig, cal.result.dk))
    pdata, frame = model.createData(), model.getFrameId("ball_link")
    points = []
    for q in held.q:
        pin.forwardKinematics(model, pdata, np.concatenate([q, np.zeros(model.nq - 7)]))
        points.append(pin.updateFramePlacement(model, pdata, frame).translation.copy())
    obs = sockets.SocketObservation(cal.rig, held, with_distances=False)
    np.testing.assert_allclose(np.array(points), obs.points(cal.result.dk), atol=1e-12, rtol=0)
    ball = calibrated_urdf(cal.rig, cal.result.dk)
    assert 'name="ball_joint"' in ball


def test_problem_has_nuisance_columns(rig, data):
    """The estimators' Problem spans [robot errors; 3 coordinates per socket and placement]."""
    problem = Problem(rig, data)
    assert problem.n_parameters == len(rig.parameters) + 3 * 12
    assert problem.names[-1] == "socket.frontright.1.z"
    e, J = problem.evaluate(problem.x0)
    assert J.shape == (len(e), problem.n_parameters)


def test_import_and_run_cli(tmp_path, data):
    """`calib import mukca` then `calib run --test`: the same poses, held-out figures and SI nuisance in results.json."""
    runner = CliRunner()
    out = tmp_path / "all.csv"
    assert runner.invoke(app, ["import", "mukca", str(FOLDER / "panda_3"), "--out", str(out)]).exit_code == 0
    text = out.read_text().splitlines()
    header = next(line for line in text if not line.startswith("#"))
    assert header == ",".join([*data.joint_names, "placement", "socket"])
    rows = [line for line in text[text.index(header) + 1:]]
    train, test = tmp_path / "train.csv", tmp_path / "test.csv"
    train.write_text("\n".join([header] + [r for r in rows if ",backcenter," not in r]) + "\n")
    test.write_text("\n".join([header] + [r for r in rows if ",backcenter," in r]) + "\n")
    args = ["run", "--urdf", str(FOLDER / "mukca_panda.urdf"), "--setup", str(FOLDER / "mukca_panda.toml"),
            "--measurements", str(train), "--test", str(test), "--out", str(tmp_path / "out")]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    held = next(iter(doc["sets"].values()))["placements"]["testing"][0]
    assert held["placement"] == "backcenter" and held["calibrated"]["consistency_rms_mm"] < 0.3
    centres = [n for n in doc["nuisance"] if n["name"].startswith("socket.frontcenter.0.")]
    assert len(centres) == 3 and all(n["unit"] == "m" and 0 < n["std"] < 2e-2 for n in centres)
    assert doc["gauge"]["fixed_at_nominal"][0] == "panda_joint1.x"


def _write(tmp_path, rows: list[str], header: str | None = None):
    path = tmp_path / "s.csv"
    header = header or ",".join([f"panda_joint{i}" for i in range(1, 8)] + ["placement", "socket"])
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


Q = "0,0,0,-1.5,0,1.5,0"


@pytest.mark.parametrize("rows, header, line, column", [
    ([f"{Q},a,0", f"0.1,0,0,-1.5,0,1.5,0,a,0", f"0.2,0,0,-1.5,0,1.5,0,a,1"], None, 4, "socket"),
    ([f"{Q},a,0", "0.1,0,0,-1.5,0,1.5,0,a,0"], None, 2, "placement"),
    ([f"{Q},a"], ",".join([f"panda_joint{i}" for i in range(1, 8)] + ["placement"]), 1, None),
    ([f"{Q},a,"], None, 2, "socket"),
])
def test_bad_sockets_files(tmp_path, rig, rows, header, line, column):
    """A socket with one pose, a placement with one socket, a missing column, an empty label: file and line named."""
    with pytest.raises(MeasurementFileError) as err:
        read_data(_write(tmp_path, rows, header), rig)
    assert err.value.line == line and err.value.column == column and err.value.path is not None


@pytest.mark.parametrize("replace, key", [
    (('point_link = "ball_link"', 'point_link = "bal_link"'), "measurement.point_link"),
    (('distances = [["0", "1", 0.050]]', 'distances = [["0", "0", 0.050]]'), "measurement.distances"),
    (("sigma = 0.0002", "sigma = -1"), "measurement.sigma"),
    (("sigma = 0.0002", "sigma = 0.0002\nsgima = 1"), "measurement.sgima"),
    (("sigma = 0.0002", "sigma = 0.0002\ndistance_sigma = 0"), "measurement.distance_sigma"),
    (("sigma = 0.0002", 'sigma = 0.0002\ndistance_sigma = "1"'), "measurement.distance_sigma"),
    (('kind = "sockets"', 'kind = "socket"'), "measurement.kind"),
])
def test_bad_sockets_setups(tmp_path, replace, key):
    """An unknown point_link, a bad distance, sigma or key, an unknown kind: an InputError naming the key (the
    kind's name is the kinds' registry's to check, when the rig's kind is first asked)."""
    path = tmp_path / "bad.toml"
    path.write_text(SETUP.replace(*replace))
    with pytest.raises(InputError) as err:
        logging.disable(logging.WARNING)
        try:
            rig = load_rig(FOLDER / "mukca_panda.urdf", path)
            kind_of(rig)  # what every command asks first: the kind's name and chain end
            sockets.options(rig)
        finally:
            logging.disable(logging.NOTSET)
    assert err.value.key == key and err.value.path == path


def test_bad_input_exits_2(tmp_path):
    """Through the CLI a socket with a single pose ends with exit code 2 and a message naming file and line."""
    path = _write(tmp_path, [f"{Q},a,0", "0.1,0,0,-1.5,0,1.5,0,a,0", "0.2,0,0,-1.5,0,1.5,0,a,1"])
    result = CliRunner().invoke(app, ["run", "--urdf", str(FOLDER / "mukca_panda.urdf"), "--setup",
                                      str(FOLDER / "mukca_panda.toml"), "--measurements", str(path), "--out",
                                      str(tmp_path / "out")])
    assert result.exit_code == 2 and f"{path}:4" in result.output and not (tmp_path / "out").exists()


def test_spots_setup_still_parses_without_measurement_table():
    """A setup without [measurement] is the laser-spot kind, as before."""
    setup = parse_setup_text('[module]\nmount = "a"\nxyz = [0, 0, 0]\nlasers = ["l1"]\nlaser_rpy = [[0, 0, 0]]\n'
                             '[screen]\ncenter = [0, 0]\nsize = [1, 1]\n')
    assert setup.measurement.kind == "spots" and setup.module is not None


def test_normal_lm_matches_minpack(split):
    """The normal-equations LM of the run reaches MINPACK's minimum: same cost (1e-9) and held-out RMS (1e-8 m),
    with the run's prior (the physical prior's marginal on the base set, at the scale the run chose) weighed by the
    run's σ."""
    from calib.analysis.gauge import base_prior
    from calib.estimators import calibrate

    cal, held = split
    prior = base_prior(cal.selection).scaled(cal.prior_scale.value)
    train = read_mukca(FOLDER / "panda_3")
    train = train.of_placements([p for p in train.placements if p != "backcenter"])
    minpack = calibrate(cal.rig, train, "lm", sigma=cal.sigma, prior=prior)
    assert abs(minpack.cost_history[-1] - cal.result.cost_history[-1]) < 1e-9 * minpack.cost_history[-1]
    a = sockets.evaluate_placements(cal.rig, held, minpack.dk)[0].consistency_rms
    b = sockets.evaluate_placements(cal.rig, held, cal.result.dk)[0].consistency_rms
    assert abs(a - b) < 1e-8


def test_simulated_round_trip(rig):
    """Simulated sockets, noise-free, random errors on every origin: a held-out placement is reproduced to 1e-9 m."""
    from calib.runs.kinds import KindRunOptions

    dk, centres, data = simulated_sockets(rig, np.random.default_rng(0))
    assert np.abs(sockets.SocketObservation(rig, data).evaluate(dk, np.concatenate(
        [centres[g] for g in sockets.SocketObservation(rig, data).groups]))[0]).max() < 1e-11
    train, test = data.of_placements(["p0", "p1"]), data.of_placements(["p2"])
    nominal = sockets.evaluate_placements(rig, test, np.zeros(len(rig.parameters)))[0]
    cal = fit(rig, train, KindRunOptions(use_prior=False))
    after = sockets.evaluate_placements(cal.rig, test, cal.result.dk)[0]
    assert nominal.consistency_rms > 1e-4 and after.consistency_rms < 1e-9 and after.distance_error < 1e-9


def test_distance_rows_get_their_own_sigma(rig, data, tmp_path):
    """distance_sigma = sigma / 4 weighs each distance row 4 times (residual and Jacobian), the point rows as they
    were; the Jacobian still matches finite differences, and the default is sigma (weight 1)."""
    path = tmp_path / "distance_sigma.toml"
    path.write_text(SETUP.replace("sigma = 0.0002", "sigma = 0.0002\ndistance_sigma = 0.00005", 1))
    logging.disable(logging.WARNING)
    try:
        tight = load_rig(FOLDER / "mukca_panda.urdf", path)
    finally:
        logging.disable(logging.NOTSET)
    assert sockets.options(rig).distance_weight == 1.0 and sockets.options(tight).distance_weight == 4.0
    part = data.of_placements(data.placements[:2])
    plain, weighed = sockets.SocketObservation(rig, part), sockets.SocketObservation(tight, part)
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.normal(0, 1e-3, len(rig.parameters)), plain.nuisance.initial +
                        rng.normal(0, 1e-3, len(plain.nuisance))])
    p, n = len(rig.parameters), 3 * len(part)
    (e0, J0), (e1, J1) = plain.evaluate(x[:p], x[p:]), weighed.evaluate(x[:p], x[p:])
    np.testing.assert_array_equal(e1[:n], e0[:n])
    np.testing.assert_allclose(e1[n:], 4.0 * e0[n:], rtol=1e-12)
    np.testing.assert_allclose(J1[n:], 4.0 * J0[n:], rtol=1e-12)
    assert_jacobian_matches_fd(weighed, x, p)
    problem = Problem(tight, part)
    scale = problem.scale(0.010, np.deg2rad(1.0))
    e, J = problem.evaluate(x)
    cost, H, g = problem.normal_equations(x, scale)
    np.testing.assert_allclose(H, (J * scale).T @ (J * scale), rtol=0, atol=1e-12 * np.abs(H).max())
