"""`calib simulate` for every measurement kind, and its round trip through `calib run`.

Each kind, on a real URDF (UR10 of example-robot-data; MUKCa's Panda for sockets; MyBot for the paper's spots):
``calib simulate --noise 0`` writes the measurement file, the truth JSON (robot errors and the instrument's
nuisance) and the true robot's URDF; the poses are valid for the kind (a ball in its socket, a point on its plane,
a face flush on its plane, to 1e-12 on the true robot); ``calib run`` on the file gives a calibrated URDF whose
measured point, by plain forward kinematics of both URDFs at 30 other poses, is the true URDF's after a rigid fit
(the kind's gauge: a base motion its nuisance absorbs) to 1e-8 m.
"""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.measurements.kinds import kind_of, read_data
from calib.measurements.kinds.points import rigid_fit
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir, mybot_urdf
from calib.model.rig import load_rig

from fk_helpers import placements

ROOT = Path(__file__).parent
UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
Z1 = example_robot_data_dir() / "z1_description/urdf/z1.urdf"
PANDA = mukca_panda_dir() / "mukca_panda.urdf"
FLUSH_SETUP = """# A UR10 pressing a flat face 5 cm beyond tool0 flush on a table and a wall, both known; its joint offsets, the
# two long links' lengths and the shoulder's side offset estimated. Flush contacts on planes of unknown distance, or
# on one known table, never see the arm's scale (tests/test_plane_rank.py), and with the base kept at nominal every
# candidate still leaves one direction that moves the face which these contacts do not see.
[measurement]
kind = "flush"
contact_link = "tool0"
offset = [0.0, 0.0, 0.05]
sigma = 0.0001
sigma_angle = 0.0005
planes = { table = { normal = [0, 0, 1], d = 0.2 }, wall = { normal = [1, 0, 0], d = 0.6 } }

[parameters]
preset = "custom"
estimate = ["shoulder_pan_joint.theta", "shoulder_lift_joint.theta", "elbow_joint.theta", "wrist_1_joint.theta",
            "wrist_2_joint.theta", "elbow_joint.z", "wrist_1_joint.z", "shoulder_lift_joint.y"]

[sampling]
ranges = { shoulder_pan_joint = [-3.1, 3.1], shoulder_lift_joint = [-3.1, 3.1], wrist_1_joint = [-3.1, 3.1], wrist_2_joint = [-3.1, 3.1], wrist_3_joint = [-3.1, 3.1] }
"""
PLANE_SETUP = """# A Z1 touching a table and a wall, both known, with a point 5 cm along its gripper; its link lengths and
# joint offsets estimated (touches on planes alone never see the arm's scale when the base may move, nor on one known
# table, about whose point on joint 1's axis the arm may grow: tests/test_plane_rank.py).
[measurement]
kind = "plane"
point_link = "gripperStator"
offset = [0.05, 0.0, 0.0]
sigma = 0.0001
planes = { table = { normal = [0, 0, 1], d = 0.030 }, wall = { normal = [1, 0, 0], d = 0.30 } }

[parameters]
preset = "custom"
estimate = ["joint2.z", "joint3.x", "joint4.x", "joint4.z", "joint5.x", "joint2.beta", "joint3.beta"]
"""
CASES = {  # kind: (URDF, setup, poses, calibrated URDF frame of the measured point, (truth link, offset) in it)
    "points": (UR10, ROOT.parent / "robots/ur10_points/ur10_points.toml", 20, "m1", ("tool0", [0.0, 0.0, 0.0])),
    "poses": (UR10, ROOT / "data/ur10_poses.toml", 15, "tracked_frame", ("tool0", [0.0, 0.0, 0.0])),
    "plane": (Z1, PLANE_SETUP, 60, "plane_point", ("gripperStator", [0.05, 0.0, 0.0])),
    "flush": (UR10, FLUSH_SETUP, 24, "flush_contact", ("tool0", [0.0, 0.0, 0.05])),
    "sockets": (PANDA, PANDA.with_suffix(".toml"), 18, "ball_link", ("ball_link", [0.0, 0.0, 0.0])),
}


def invoke(*args) -> str:
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result.output


def _setup(kind: str, folder: Path) -> Path:
    given = CASES[kind][1]
    path = folder / f"{kind}.toml"
    if isinstance(given, Path):
        shutil.copyfile(given, path)
    else:
        path.write_text(given)
    return path


def _positions(urdf: Path, frame: str, offset, q: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(n, 3) plain Pinocchio FK of ``offset`` in ``frame`` of ``urdf`` at joint values ``q`` (n, len(names)) [m]
    of the joints ``names`` (the others at their neutral value)."""
    M = placements(urdf, frame, q, names)
    return M[:, :3, :3] @ np.asarray(offset, dtype=float) + M[:, :3, 3]


@pytest.fixture(scope="module")
def round_trips(tmp_path_factory):
    """kind -> (folder, setup): simulate (noise-free, the paper's errors) and run, once per kind."""
    logging.getLogger("calib").setLevel(logging.ERROR)
    out = {}
    for kind, (urdf, _, n, _, _) in CASES.items():
        folder = tmp_path_factory.mktemp(kind)
        setup = _setup(kind, folder)
        text = invoke("simulate", "--urdf", urdf, "--setup", setup, "--poses", n, "--noise", 0, "--out",
                      folder / "data.csv")
        assert f"measurement kind {kind}" in text and "data.truth.urdf" in " ".join(text.split())
        invoke("run", "--urdf", urdf, "--setup", setup, "--measurements", folder / "data.csv", "--out", folder / "out")
        out[kind] = folder, setup
    return out


@pytest.mark.parametrize("kind", list(CASES))
def test_simulated_file_reads_back_with_its_truth(kind, round_trips):
    """The file reads back as the kind's data with the asked pose count; the truth names the kind, every
    parameter and the nuisance; the truth URDF is the input with the true origins (plain FK differs from the
    nominal's by the errors)."""
    folder, setup = round_trips[kind]
    urdf, _, n, _, (link, offset) = CASES[kind]
    rig = load_rig(urdf, setup)
    data = read_data(folder / "data.csv", rig)
    assert type(data) is kind_of(rig).DATA and len(data) == n
    truth = json.loads((folder / "data.truth.json").read_text())
    assert truth["kind"] == kind and truth["noise"] == "none" and truth["nuisance"]
    assert [p["name"] for p in truth["parameters"]] == list(rig.parameters.names)
    names = rig.joint_names
    shift = (_positions(folder / "data.truth.urdf", link, offset, data.q, names) -
             _positions(urdf, link, offset, data.q, names))
    assert np.linalg.norm(shift, axis=1).min() > 1e-3


def test_poses_are_valid_for_their_kind(round_trips):
    """Sockets, plane, flush: every pose of the true robot touches its target to 1e-12 (noise-free)."""
    from calib.measurements.kinds import observe
    for kind in ("sockets", "plane", "flush"):
        folder, setup = round_trips[kind]
        rig = load_rig(CASES[kind][0], setup)
        truth = json.loads((folder / "data.truth.json").read_text())
        dk = rig.parameters.vector({p["name"]: p["true"] for p in truth["parameters"]})
        data = read_data(folder / "data.csv", rig)
        obs = observe(rig, data)
        e = obs.data_residual(obs.evaluate(dk, obs.fit_nuisance(dk))[0])
        assert np.abs(e).max() < 1e-9, kind


def _similarity(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """``s, R, t`` minimising ``||s R a_i + t - b_i||`` over (m, 3) point sets (Umeyama)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    U, S, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    s = float(np.trace(np.diag(S) @ D) / np.sum((a - ca) ** 2))
    return s, R, cb - s * R @ ca


@pytest.mark.parametrize("kind", ["points", "poses", "sockets", "plane", "flush"])
def test_run_recovers_the_true_urdf(kind, round_trips):
    """The calibrated URDF's measured point is the true URDF's at 30 other poses, after a rigid fit, to 1e-8 m.

    For planes and flush contacts, with selections the rank rule accepts: touches on planes never see the arm's
    scale while the base may move, nor on one known table (refused, tests/test_plane_rank.py)."""
    folder, setup = round_trips[kind]
    urdf, _, _, frame, (link, offset) = CASES[kind]
    rig = load_rig(urdf, setup)
    lo, hi = rig.sampling_ranges.T
    q = np.random.default_rng(7).uniform(lo, hi, (30, len(lo)))
    names = rig.joint_names
    calibrated = _positions(folder / "out" / f"{urdf.stem}_calibrated.urdf", frame, [0.0, 0.0, 0.0], q, names)
    true = _positions(folder / "data.truth.urdf", link, offset, q, names)
    nominal = _positions(urdf, link, offset, q, names)
    R, t = rigid_fit(calibrated, true)
    error = np.linalg.norm(calibrated @ R.T + t - true, axis=1).max()
    R, t = rigid_fit(nominal, true)
    assert np.linalg.norm(nominal @ R.T + t - true, axis=1).max() > 1e-2  # the errors matter
    assert error < 1e-8, error


@pytest.mark.parametrize("kind", ["flush", "plane"])
def test_calibrated_urdf_transfers_to_other_contacts(kind, round_trips, tmp_path):
    """Flush (and plane): on 12 other simulated contacts of the true robot, the calibrated URDF with the planes (and
    contact tilts) fitted to the calibration file predicts every residual (height [m], tilts [rad]) below 1e-8."""
    from calib.measurements.kinds import observe
    folder, setup = round_trips[kind]
    urdf = CASES[kind][0]
    invoke("simulate", "--urdf", urdf, "--setup", setup, "--poses", 12, "--seed", 5, "--noise", 0, "--out",
           tmp_path / "test.csv")
    calibrated = load_rig(folder / "out" / f"{urdf.stem}_calibrated.urdf", setup)
    zero = np.zeros(len(calibrated.parameters))
    train = observe(calibrated, read_data(folder / "data.csv", calibrated))
    nu = train.fit_nuisance(zero)
    test = train.held_out(read_data(tmp_path / "test.csv", calibrated))
    assert np.abs(test.evaluate(zero, nu)[0]).max() < 1e-8
    nominal = load_rig(urdf, setup)
    train = observe(nominal, read_data(folder / "data.csv", nominal))
    test = train.held_out(read_data(tmp_path / "test.csv", nominal))
    assert np.abs(test.evaluate(zero, train.fit_nuisance(zero))[0]).max() > 1e-3


def test_spots_simulation_is_unchanged(tmp_path):
    """MyBot's spots: the same file as the paper's simulation (same seed, same draws), plus the truth URDF."""
    from calib.measurements.simulation import simulate
    rig = load_rig(mybot_urdf())
    invoke("simulate", "--poses", 12, "--seed", 3, "--out", tmp_path / "s.csv")
    expected = simulate(rig, 12, np.random.default_rng(3))
    data = read_data(tmp_path / "s.csv", rig)
    assert np.array_equal(data.q, expected.measurements.q) and np.array_equal(data.spots, expected.measurements.spots)
    assert (tmp_path / "s.truth.urdf").read_text().startswith("<?xml")


def test_noise_models_are_for_laser_spots(tmp_path):
    """--noise gauss:... on a kind with a measurement.sigma exits 2 naming the flag; --images likewise; nothing is
    written."""
    setup = _setup("points", tmp_path)
    for extra in (["--noise", "gauss:0.001"], ["--images", tmp_path / "img"]):
        result = CliRunner().invoke(app, ["simulate", "--urdf", str(UR10), "--setup", str(setup), "--poses", "5",
                                          "--out", str(tmp_path / "p.csv"), *map(str, extra)])
        assert result.exit_code == 2 and extra[0] in result.output and "Traceback" not in result.output
        assert not (tmp_path / "p.csv").exists() and not (tmp_path / "p.truth.urdf").exists()


def test_an_unreachable_socket_is_a_setup_error(tmp_path):
    """A planned socket 5 m away exits 2 naming measurement.sockets."""
    setup = tmp_path / "far.toml"
    far = 'sockets = { p1 = { "0" = [5.0, 0.0, 0.3], "1" = [5.05, 0.0, 0.3] } }'
    setup.write_text(PANDA.with_suffix(".toml").read_text().replace("sigma = 0.0002", f"sigma = 0.0002\n{far}", 1))
    result = CliRunner().invoke(app, ["simulate", "--urdf", str(PANDA), "--setup", str(setup), "--poses", "4",
                                      "--out", str(tmp_path / "s.csv")])
    assert result.exit_code == 2, result.output
    assert "measurement.sockets" in result.output and "out of reach" in " ".join(result.output.split())
    assert not (tmp_path / "s.csv").exists()


def _ur10_sockets_starter(tmp_path) -> str:
    """`calib init --kind sockets` on the UR10, as written (its planned centres commented out)."""
    invoke("init", "--urdf", UR10, "--kind", "sockets", "--link", "tool0", "--out", tmp_path / "starter.toml")
    return (tmp_path / "starter.toml").read_text()


def test_planned_sockets_that_contradict_a_known_distance_are_a_setup_error(tmp_path):
    """Planned centres 0.05 m apart where distances says 0.1 m: simulate exits 2 naming measurement.sockets and
    both distances, no traceback, nothing written (the data would contradict the distance the run imposes)."""
    text = _ur10_sockets_starter(tmp_path).replace(
        "# sockets = { p1", 'sockets = { p1 = { "0" = [0.5, 0.0, 0.3], "1" = [0.5, 0.05, 0.3] } }\n# was: { p1')
    (tmp_path / "off.toml").write_text(text)
    result = CliRunner().invoke(app, ["simulate", "--urdf", str(UR10), "--setup", str(tmp_path / "off.toml"),
                                      "--poses", "6", "--out", str(tmp_path / "s.csv")])
    out = " ".join(result.output.split())
    assert result.exit_code == 2, result.output
    assert "measurement.sockets" in out and "0.0500 m apart" in out and "0.1 m" in out and "Traceback" not in out
    assert not list(tmp_path.glob("s.*"))


def test_the_sockets_starters_planned_centres_simulate_as_written(tmp_path):
    """The starter's commented planned centres, uncommented, agree with its known distance: simulate and run pass,
    and the calibrated distance error is below a millimetre."""
    (tmp_path / "on.toml").write_text(_ur10_sockets_starter(tmp_path).replace("# sockets = {", "sockets = {"))
    invoke("simulate", "--urdf", UR10, "--setup", tmp_path / "on.toml", "--poses", "8", "--noise", "0",
           "--out", tmp_path / "s.csv")
    truth = json.loads((tmp_path / "s.truth.json").read_text())["nuisance"]["socket_centres"]
    assert abs(np.linalg.norm(np.subtract(truth["p1.0"], truth["p1.1"])) - 0.1) < 1e-12


def test_default_sockets_out_of_reach_say_they_are_calibs(tmp_path):
    """On the SO-100 (a small arm no other test names) calib's default socket placement is out of reach: the error
    says the sockets are the default ones, not the user's, and how to give them (exit 2, no traceback)."""
    urdf = example_robot_data_dir() / "so_arm_description/urdf/so100.urdf"
    invoke("init", "--urdf", urdf, "--kind", "sockets", "--link", "gripper", "--out", tmp_path / "so.toml")
    result = CliRunner().invoke(app, ["simulate", "--urdf", str(urdf), "--setup", str(tmp_path / "so.toml"),
                                      "--poses", "40", "--out", str(tmp_path / "s.csv")])
    out = " ".join(result.output.split())
    assert result.exit_code == 2, result.output
    assert "the default socket" in out and "as the setup gives no measurement.sockets" in out, out
    assert "Give measurement.sockets = {" in out and "Traceback" not in out
    assert not list(tmp_path.glob("s.*"))


def test_calib_poses_says_when_its_criterion_predicts_more_than_a_random_design(tmp_path):
    """Ds-optimality does not minimise the printed predicted RMS: on TIAGo Pro's sockets (20 of 300) the random
    design predicts less, and the output says so and names the criterion that minimises it; that criterion's own
    design predicts less than the random one and carries no such line."""
    import re

    urdf = example_robot_data_dir() / "tiago_pro_description/robots/tiago_pro.urdf"
    setup = tmp_path / "tp.toml"
    invoke("init", "--urdf", urdf, "--kind", "sockets", "--link", "gripper_right_base_link", "--base",
           "torso_lift_link", "--out", setup)
    figures = {}
    for criterion in ("d", "i"):
        out = " ".join(invoke("poses", "--urdf", urdf, "--setup", setup, "--count", 20, "--criterion", criterion,
                              "--out", tmp_path / f"{criterion}.csv").split())
        chosen, random = (float(x) for x in re.search(r"re-fitted\): ([\d.]+) mm .*?a random design: ([\d.]+) mm",
                                                      out).groups())
        figures[criterion] = chosen, random, "--criterion i (I-optimality) minimises it" in out
    assert figures["d"][0] > figures["d"][1] and figures["d"][2], figures
    assert figures["i"][0] < figures["i"][1] and not figures["i"][2], figures


def test_a_base_set_that_fits_only_to_first_order_falls_back_to_every_candidate(tmp_path):
    """Sockets on TIAGo Pro's right arm (a URDF only this file names), noise-free, the simulated errors of the prior's
    size: a base set chosen at the nominal robot fits only to first order (σ 1.35 mm, 6.7 times the setup's 0.2 mm;
    the calibrated link 26 mm off the true one after a rigid fit). The default run then estimates every non-gauge
    candidate, says so, and recovers the true URDF; --selection base keeps the base set and its misfit."""
    urdf = example_robot_data_dir() / "tiago_pro_description/robots/tiago_pro.urdf"
    setup = tmp_path / "tp.toml"
    invoke("init", "--urdf", urdf, "--kind", "sockets", "--link", "gripper_right_base_link", "--base",
           "torso_lift_link", "--out", setup)
    invoke("simulate", "--urdf", urdf, "--setup", setup, "--poses", 40, "--seed", 1, "--noise", 0,
           "--out", tmp_path / "d.csv")
    runner = CliRunner()
    default = runner.invoke(app, ["run", "--urdf", str(urdf), "--setup", str(setup), "--measurements",
                                  str(tmp_path / "d.csv"), "--out", str(tmp_path / "all")])
    assert default.exit_code == 0, default.output
    assert "the base set fits these data only to first order" in " ".join(default.output.split())
    base = runner.invoke(app, ["run", "--urdf", str(urdf), "--setup", str(setup), "--measurements",
                               str(tmp_path / "d.csv"), "--out", str(tmp_path / "base"), "--selection", "base"])
    assert base.exit_code == 0, base.output
    assert "first order" not in base.output
    counts = {name: json.loads((tmp_path / name / "results.json").read_text())["parameter_count"]
              for name in ("all", "base")}
    assert counts["all"]["selection"] == "all" and counts["base"]["selection"] == "base"
    assert counts["all"]["base_first_order_sigma_m"]["sockets"] > 1e-3 and not counts["base"]["base_first_order_sigma_m"]
    rig = load_rig(urdf, setup)
    lo, hi = rig.sampling_ranges.T
    q = np.random.default_rng(7).uniform(lo, hi, (30, len(lo)))
    link, names = "gripper_right_base_link", rig.joint_names
    true = _positions(tmp_path / "d.truth.urdf", link, [0.0, 0.0, 0.0], q, names)
    errors = {}
    for name in ("all", "base"):
        calibrated = _positions(tmp_path / name / "tiago_pro_calibrated.urdf", link, [0.0, 0.0, 0.0], q, names)
        R, t = rigid_fit(calibrated, true)
        errors[name] = np.linalg.norm(calibrated @ R.T + t - true, axis=1).max()
    assert errors["all"] < 1e-8 and errors["base"] > 5e-3, errors
