"""Joint elasticity: gravity torques from the URDF's inertias, and compliances recovered by a round trip.

On FIGAROH's TIAGo (points, base at the root) and TALOS (held at its left sole, a reversed chain).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from calib.errors import SetupError
from calib.measurements.kinds import observe, points
from calib.model.gravity import GravityModel
from calib.model.rig import load_rig
from calib.model.setup_file import parse_setup_text
from calib.model.transforms import xyz_rpy_matrix
from calib.runs.kinds import KindRunOptions
from calib.runs.run import calibrate_kind

DATA = Path(__file__).parent / "data"
TIAGO = DATA / "figaroh_tiago"
TALOS = DATA / "figaroh_talos"
ELASTIC = ("arm_2_joint", "arm_3_joint", "arm_4_joint")
"""arm_1 turns about the vertical: no gravity torque, no compliance to see."""


@pytest.fixture(autouse=True)
def quiet():
    logging.getLogger("calib").setLevel(logging.ERROR)  # the URDFs' meshes are not shipped


def _tiago(extra: str = ""):
    text = (TIAGO / "tiago.toml").read_text() + extra
    return load_rig(TIAGO / "tiago_48_schunk.urdf", parse_setup_text(text, TIAGO / "tiago.toml"))


def test_fixed_base_torques_are_pinocchios_generalized_gravity():
    """Held at the URDF root, the torques are computeGeneralizedGravity of the fixed-base model."""
    rig = _tiago()
    model = pin.buildModelFromUrdf(str(rig.robot.path))
    data = model.createData()
    q = np.random.default_rng(0).uniform(rig.lower, rig.upper, (3, len(rig.joints)))
    ours = GravityModel(rig.robot.path, rig.base, rig.joint_names, np.array([0, 0, -9.81])).torques(q)
    for i in range(len(q)):
        config = pin.neutral(model)
        for name, value in zip(rig.joint_names, q[i]):
            config[model.joints[model.getJointId(name)].idx_q] = value
        g = pin.computeGeneralizedGravity(model, data, config)
        theirs = [g[model.joints[model.getJointId(name)].idx_v] for name in rig.joint_names]
        assert np.abs(ours[i] - theirs).max() < 1e-9
    assert np.abs(ours).max() > 1.0  # the arm has weight


def test_held_at_the_sole_torques_are_the_potential_energy_gradient():
    """TALOS held at its left sole: τ_j = dV/dq_j, V the potential energy in the sole frame (central differences)."""
    setup = parse_setup_text('[measurement]\nkind = "points"\nmarkers = { m = "gripper_left_base_link" }\n'
                             '[chain]\nbase = "left_sole_link"\n')
    rig = load_rig(TALOS / "talos_full_v2.urdf", setup)
    gravity = np.array([0.0, 0.0, -9.81])
    model = GravityModel(rig.robot.path, rig.base, rig.joint_names, gravity)
    m, d = model.model, model.model.createData()
    mass = sum(inertia.mass for inertia in m.inertias)

    def energy(q):
        config = pin.neutral(m)
        for name, value in zip(rig.joint_names, q):
            config[m.joints[m.getJointId(name)].idx_q] = value
        com = pin.centerOfMass(m, d, config)
        pin.framesForwardKinematics(m, d, config)
        return -mass * gravity @ (d.oMf[model.base].inverse().act(com))

    q = np.random.default_rng(1).uniform(-0.3, 0.3, len(rig.joints))
    tau = model.torques(q)[0]
    h = 1e-6
    fd = [(energy(q + h * e) - energy(q - h * e)) / (2 * h) for e in np.eye(len(q))]
    assert np.abs(tau - fd).max() < 1e-5 * np.abs(fd).max()
    assert np.abs(tau[:6]).max() > 50.0  # the stance leg carries the whole body


def test_round_trip_recovers_compliances():
    """Points simulated at q - c ⊙ τ(q) with c = 2e-3..6e-3 rad/Nm; estimated beside the errors within 5 %."""
    rig = _tiago(f"\n[parameters]\nelasticity = {list(ELASTIC)!r}\n".replace("'", '"'))
    rng = np.random.default_rng(2)
    lo, hi = rig.sampling_ranges.T
    q = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), (80, len(lo)))
    truth = np.array([2e-3, 4e-3, 6e-3])
    tau = GravityModel(rig.robot.path, rig.base, rig.joint_names, rig.setup.chain.gravity).torques(q)
    columns = [rig.joint_names.index(name) for name in ELASTIC]
    q_link = q.copy()
    q_link[:, columns] -= tau[:, columns] * truth
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.001, np.deg2rad(0.1))
    measured = points.simulate(rig, q_link, dk, xyz_rpy_matrix([0.3, 0.1, 0.8], [0.1, 0.0, 0.4]),
                               np.array([[0.02, 0.0, 0.05]]), rng, sigma=1e-5)
    data = points.PointSet(rig.joint_names, measured.markers, q, measured.points)
    run = calibrate_kind(rig, data, KindRunOptions(use_prior=False))
    estimate = run.result.nuisance_estimate[-3:]
    assert run.result.nuisance.names[-3:] == tuple(f"elasticity.{j}" for j in ELASTIC)
    assert np.all(np.abs(estimate / truth - 1) < 0.05), estimate
    assert run.result.nuisance.units[-1] == "rad/Nm"
    from calib.report.run_tables import report_tables

    table = next(t for t in report_tables(run) if t.title == "Joint compliances")
    assert [row[0] for row in table.rows] == list(ELASTIC)
    plain = calibrate_kind(_tiago(), data, KindRunOptions(use_prior=False))
    registration = [r.figures for r in (run.figures[0], plain.figures[0])]  # no compliance in the baseline
    assert run.figures[0].model == "registration only" and registration[0] == registration[1]


def test_compliance_jacobian_matches_finite_differences():
    """The compliance columns agree with central differences of the whole residual."""
    rig = _tiago('\n[parameters]\nelasticity = ["arm_2_joint"]\n')
    rng = np.random.default_rng(3)
    lo, hi = rig.sampling_ranges.T
    q = rng.uniform(lo, hi, (10, len(lo)))
    data = points.simulate(rig, q, np.zeros(len(rig.parameters)), np.eye(4), np.zeros((1, 3)), rng)
    obs = observe(rig, data)
    nu = obs.nuisance.initial.copy()
    nu[-1] = 3e-3
    dk = np.zeros(len(rig.parameters))
    _, J = obs.evaluate(dk, nu)
    h = 1e-5
    up, down = nu.copy(), nu.copy()
    up[-1] += h
    down[-1] -= h
    fd = -(obs.evaluate(dk, up)[0] - obs.evaluate(dk, down)[0]) / (2 * h)
    assert np.abs(J[:, -1] - fd).max() < 1e-6 * np.abs(fd).max()


def test_unknown_elastic_joint_is_named():
    """A joint off the chain in parameters.elasticity is refused naming the key."""
    rig = _tiago('\n[parameters]\nelasticity = ["head_1_joint"]\n')
    data = points.PointSet(rig.joint_names, ("bl",), np.zeros((1, len(rig.joints))), np.zeros((1, 1, 3)))
    with pytest.raises(SetupError, match="parameters.elasticity"):
        observe(rig, data)


def test_rank_rule_sees_talos_directions_with_and_without_compliances():
    """One cross-validation fold of TALOS's table contacts (16 postures, 48 rows). Of the 39 directions a tracker of
    the contact would see, the data see 24 whatever the 114 parameters do besides (what no tracker sees, such as the
    last links' angles that the tilts see, may come along for free); the 15 others are not seen at all (infinite
    std: the prior keeps them at nominal), so the fold is accepted with a warning and nothing is refused. The 15
    compliances, nuisance beside the table and the tilts, take 15 more of the data's rank: 9 left, 30 not seen,
    returned (not dropped by a reduced SVD)."""
    import tempfile
    from dataclasses import replace

    from calib.analysis.gauge import unseen_directions
    from calib.measurements.figaroh import read_figaroh
    from calib.measurements.kinds import read_data
    from calib.runs.kinds import refuse_unseen

    folder = Path(__file__).parent / "data" / "figaroh_talos"
    rig = load_rig(folder / "talos_full_v2.urdf", folder / "talos_left.toml")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "left.csv"
        path.write_text(read_figaroh(folder / "left_train.csv").to_csv())
        data = read_data(path, rig)
    held = np.sort(np.random.default_rng(0).permutation(len(data))[0::5])
    fold = data.subset(np.setdiff1d(np.arange(len(data)), held))
    plain = unseen_directions(rig, fold)
    assert len(plain) == 15 and all(np.isinf(d.std) for d in plain)
    assert plain[0].reference_rank == 39 and plain[0].rank == 24
    assert refuse_unseen(rig, fold) == plain  # returned for the report, not refused
    elastic = replace(rig, setup=replace(rig.setup, elasticity=rig.joint_names))
    blind = unseen_directions(elastic, fold)
    assert len(blind) == 30 and all(np.isinf(d.std) for d in blind) and blind[0].rank == 9
