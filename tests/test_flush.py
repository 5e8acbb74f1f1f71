"""The flush kind on TALOS standing on its left sole (FIGAROH's table-contact data, tests/data/figaroh_talos).

Jacobian against finite differences on the reversed chain; FIGAROH's registration-only training figure
reproduced; a simulated round trip (poses moved flush on a known table by the actual robot) recovers the
robot's joint offsets and the contact tilts, and transfers to other poses exactly.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest
from fd import assert_jacobian_matches_fd

from calib.errors import MeasurementFileError, SetupError
from calib.measurements.figaroh import read_figaroh
from calib.measurements.kinds import flush, read_data
from calib.model.rig import load_rig
from calib.model.setup_file import parse_setup_text
from calib.runs.kinds import KindRunOptions
from calib.runs.run import calibrate_kind

DATA = Path(__file__).parent / "data" / "figaroh_talos"
URDF = DATA / "talos_full_v2.urdf"
SETUP = DATA / "talos_left.toml"
ARM = tuple(f"arm_left_{k}_joint" for k in range(1, 7))
"""arm_left_7's offset is about the contact frame's y axis: exactly the tilt cy, so it is left out."""
AXIS_KIND = {0: "alpha", 1: "beta", 2: "theta"}


@pytest.fixture(scope="module")
def rig():
    logging.getLogger("calib").setLevel(logging.ERROR)  # the URDF's meshes are not shipped
    return load_rig(URDF, SETUP)


@pytest.fixture(scope="module")
def real(rig, tmp_path_factory):
    """FIGAROH's left_train.csv through the importer."""
    path = tmp_path_factory.mktemp("talos") / "left.csv"
    path.write_text(read_figaroh(DATA / "left_train.csv").to_csv())
    return read_data(path, rig)


def _offsets_rig(rig, joints=ARM):
    """The rig with one joint offset per joint (the local-model rotation about its axis)."""
    names = tuple(f"{j}.{AXIS_KIND[int(np.argmax(np.abs(rig.robot.joints[j].axis)))]}" for j in joints)
    return rig.with_parameters(rig.parameter_set("custom", names, error_model="local"))


def test_jacobian_matches_finite_differences(rig):
    """J over [dk; tilts; two planes] matches central differences on the reversed chain, all 114 errors."""
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.4, 0.4, (10, len(rig.joints)))
    data = flush.FlushSet(rig.joint_names, q, np.array(["t"] * 6 + ["u"] * 4))
    obs = flush.observe(rig, data)
    x = np.concatenate([rng.normal(0, 3e-3, len(rig.parameters)), obs.nuisance.initial +
                        rng.normal(0, 2e-2, len(obs.nuisance))])
    assert obs.nuisance.names[:2] == ("contact.cx", "contact.cy") and len(obs.nuisance) == 8
    assert_jacobian_matches_fd(obs, x, len(rig.parameters))


def test_registration_only_reproduces_figaroh(rig, real):
    """Nominal robot, table and contact tilts fitted: height RMS 13.434 mm, FIGAROH's published training figure."""
    obs = flush.observe(rig, real)
    zero = np.zeros(len(rig.parameters))
    figures = obs.figures(zero, obs.fit_nuisance(zero))
    assert len(real) == 21 and real.planes == ("table",)
    assert abs(1e3 * figures.height_rms - 13.434) < 0.005


def _truth(rig):
    rng = np.random.default_rng(5)
    offsets = _offsets_rig(rig)
    dk = rng.uniform(-1, 1, len(offsets.parameters)) * np.deg2rad(0.3)
    tilts = np.deg2rad([0.4, -0.3])
    table = {"table": (np.array([0.01, 0.02, 1.0]) / np.linalg.norm([0.01, 0.02, 1.0]), 0.72)}
    return offsets, dk, tilts, table


def _flush_poses(rig, real, seed: int, n: int):
    offsets, dk, tilts, table = _truth(rig)
    rng = np.random.default_rng(seed)
    start = real.q[rng.integers(0, len(real), n)] + rng.normal(0, 0.03, (n, len(rig.joints)))
    cols = tuple(rig.joint_names.index(j) for j in ("arm_left_4_joint", "arm_left_5_joint", "arm_left_6_joint"))
    return flush.flush_poses(offsets, start, dk, tilts, table, np.array(["table"] * n), cols, rng)


def test_simulated_poses_are_flush(rig, real):
    """flush_poses puts every pose's contact frame on the table: height, roll, pitch below 1e-12 on the truth."""
    offsets, dk, tilts, table = _truth(rig)
    data = _flush_poses(rig, real, 1, 20)
    assert len(data) >= 10
    residual = flush.simulate(offsets, data.q, dk, tilts, table, data.plane)[1]
    assert np.abs(residual).max() < 1e-12


def test_round_trip_recovers_offsets_and_tilts(rig, real):
    """Calibrated on simulated flush poses (25 of 40 reach the table): arm offsets and tilts to 1e-7 rad,
    the table to 1e-8, other poses flush to 1e-6 mm."""
    offsets, dk, tilts, table = _truth(rig)
    train, test = _flush_poses(rig, real, 2, 40), _flush_poses(rig, real, 3, 15)
    run = calibrate_kind(offsets, train, KindRunOptions(use_prior=False), test=test)
    assert run.converged
    estimate = dict(zip(run.base.parameters.names, run.result.dk))
    truth = dict(zip(offsets.parameters.names, dk))
    assert max(abs(estimate[name] - truth[name]) for name in estimate) < 1e-7
    assert np.abs(run.result.nuisance_estimate[:2] - tilts).max() < 1e-7
    normal, d = run.geometry.planes["table"]
    assert np.abs(normal - table["table"][0]).max() < 1e-8 and abs(d - table["table"][1]) < 1e-8
    transfer = next(row for row in run.figures if row.set == "testing: transfer")
    assert transfer.figures["height_rms_mm"] < 1e-6 and transfer.figures["roll_rms_deg"] < 1e-6
    assert run.geometry.frame == "left_sole_link"


def test_transfer_skips_unknown_planes_and_reregistered_refits(rig, real):
    """--test scores: transfer only on training planes (others counted), re-registered refits the planes."""
    obs = flush.observe(rig, real)
    zero = np.zeros(len(rig.parameters))
    nu = obs.fit_nuisance(zero)
    labels = np.where(np.arange(len(real)) < 5, "other", "table")
    test = flush.FlushSet(real.joint_names, real.q, labels)
    scores = obs.held_out_scores(test, zero, nu)
    assert scores["transfer"]["poses"] == 16 and scores["transfer"]["poses_without_a_training_plane"] == 5
    assert scores["re-registered"]["optimistic"] is True
    assert scores["re-registered"]["height_rms_mm"] <= 1e3 * obs.figures(zero, nu).height_rms + 1e-9


@pytest.mark.parametrize("key, value", [("sigma", "0"), ("sigma_angle", "-1"), ("offset", "[0, 0]"),
                                        ("size", "1")])
def test_bad_keys_are_named(key, value):
    """A bad or unknown flush key is refused naming it."""
    text = SETUP.read_text() + f"{key} = {value}\n"
    if key in ("sigma", "sigma_angle", "offset"):
        text = "\n".join(line for line in SETUP.read_text().splitlines() if not line.startswith(f"{key} ")) + \
            f"\n{key} = {value}\n"
    rig = load_rig(URDF, parse_setup_text(text, SETUP))
    with pytest.raises(SetupError, match=f"measurement.{key}"):
        flush.options(rig)


def test_a_plane_with_too_few_poses_is_refused(rig, real, tmp_path):
    """A plane touched by fewer than 4 poses names its first line."""
    data = flush.FlushSet(rig.joint_names, real.q[:3], np.array(["t"] * 3))
    path = tmp_path / "few.csv"
    path.write_text(data.to_csv())
    with pytest.raises(MeasurementFileError, match="plane 't' has 3 pose"):
        read_data(path, rig)


def test_figures_units():
    """FlushFigures reports heights in mm and angles in degrees."""
    figures = flush.FlushFigures.of(np.array([[0.001, math.radians(1.0), 0.0], [-0.001, -math.radians(1.0), 0.0]]))
    doc = figures.as_dict()
    assert abs(doc["height_rms_mm"] - 1.0) < 1e-12 and abs(doc["roll_rms_deg"] - 1.0) < 1e-12


def _known_rig(rig, tmp_path, planes: str):
    """The TALOS rig whose setup adds ``[measurement] planes = {...}`` (known planes)."""
    text = SETUP.read_text().replace("[measurement]\n", f"[measurement]\nplanes = {planes}\n", 1)
    setup = tmp_path / "talos_known.toml"
    setup.write_text(text)
    return load_rig(URDF, setup)


def test_known_planes_jacobian_matches_finite_differences(rig, tmp_path):
    """Plane t fixed (no unknowns), plane u estimated with a prior on d and on its normal (3 rows)."""
    known = _known_rig(rig, tmp_path, "{ t = { normal = [0, 0, 1], d = 0.9 }, u = { normal = [0, 0.1, 1], d = 1.0, "
                                      "sigma_d = 0.002, sigma_normal = 0.01 } }")
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.4, 0.4, (10, len(known.joints)))
    data = flush.FlushSet(known.joint_names, q, np.array(["t"] * 6 + ["u"] * 4))
    obs = flush.observe(known, data)
    assert obs.nuisance.names == ("contact.cx", "contact.cy", "plane.u.a", "plane.u.b", "plane.u.d")
    assert obs.n_data == 30 + 3 and obs.data_residual(np.zeros(obs.n_data)).shape == (10, 3)
    x = np.concatenate([rng.normal(0, 3e-3, len(known.parameters)), obs.nuisance.initial +
                        rng.normal(0, 2e-2, len(obs.nuisance))])
    assert_jacobian_matches_fd(obs, x, len(known.parameters))
    e = obs.evaluate(x[:len(known.parameters)], x[len(known.parameters):])[0]
    nu = x[len(known.parameters):]
    assert np.isclose(e[30], 1e-3 / 0.002 * (1.0 - nu[4]))  # the prior row of d, weighed sigma / sigma_d


def test_round_trip_with_the_table_known(rig, real, tmp_path):
    """The table given at its true place (fixed): offsets and tilts recovered as with the table estimated."""
    offsets, dk, tilts, table = _truth(rig)
    n, d = table["table"]
    values = ", ".join(repr(float(v)) for v in n)
    known = _known_rig(rig, tmp_path, f"{{ table = {{ normal = [{values}], d = {float(d)!r} }} }}")
    known = known.with_parameters(known.parameter_set("custom", offsets.parameters.names, error_model="local"))
    train = _flush_poses(rig, real, 2, 40)
    run = calibrate_kind(known, flush.FlushSet(known.joint_names, train.q, train.plane), KindRunOptions(use_prior=False))
    assert run.converged and len(run.result.nuisance_estimate) == 2  # the tilts only
    estimate = dict(zip(run.base.parameters.names, run.result.dk))
    truth = dict(zip(offsets.parameters.names, dk))
    assert max(abs(estimate[name] - truth[name]) for name in estimate) < 1e-7
    assert np.abs(run.result.nuisance_estimate - tilts).max() < 1e-7
    normal, d_fit = run.geometry.planes["table"]
    assert np.allclose(normal, n, atol=1e-15) and d_fit == d


@pytest.mark.parametrize("ratio", [1.0, 5.0, 20.0])
def test_sigma_and_outliers_in_metres_of_equal_noise(tmp_path, ratio):
    """A UR10 flush on a known table and wall, 40 contacts at the setup's noise (0.1 mm, ``sigma_angle`` = ratio ×
    0.1 mm-equivalent rad): σ is estimated on the rows the fit weighs (the tilts times ``sigma / sigma_angle``),
    so it is the setup's within 25 % and no contact is an outlier at 3.5 σ, whatever the ratio; fused with a tracker
    the flush set keeps that σ (measured in radians, the tilts made σ follow the ratio: 0.44 mm at 5×)."""
    from calib.measurements.simulated import simulate_data
    from calib.measurements.stack import SetsData, build_stack
    from calib.model.bundled import example_robot_data_dir
    from calib.model.setup_file import load_setup
    from calib.model.urdf import load_robot
    from calib.runs.run import calibrate

    import test_kind_simulation as cases

    ur10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
    text = cases.FLUSH_SETUP.replace("sigma_angle = 0.0005", f"sigma_angle = {1e-4 * ratio}")
    setup = tmp_path / "flush.toml"
    setup.write_text(text)
    rig = load_rig(ur10, setup)
    data = simulate_data(rig, 40, np.random.default_rng(3), errors="paper", noise=True).one.data
    run = calibrate_kind(rig, data)
    assert run.only.calibration.sigma == pytest.approx(1e-4, rel=0.25)
    assert len(run.only.outliers.poses) <= 1
    fused = tmp_path / "fused.toml"
    body = text.split("[parameters]")[0].replace("[measurement]", "[measurement.touch]")
    fused.write_text(body + '[measurement.tracker]\nkind = "points"\nmarkers = { m1 = "tool0" }\nsigma = 0.0001\n'
                     + "[parameters]" + text.split("[parameters]")[1])
    stack = build_stack(load_robot(ur10), load_setup(fused))
    sim = simulate_data(stack, 40, np.random.default_rng(4), errors="paper", noise=True)
    fused_run = calibrate(stack, sim.data)
    assert fused_run.sets["touch"].calibration.sigma == pytest.approx(1e-4, rel=0.3)


def test_the_refused_scale_hint_writes_the_datas_planes(tmp_path):
    """A UR10 pressing flush on a table and a wall whose distances the setup does not give: the run is refused as the
    overall scale (every candidate estimated), and its hint writes both planes as the setup's ``planes`` key at the
    nominal robot's estimate (valid TOML, near the planes the contacts were simulated on: z = 0.2 m, x = 0.6 m)."""
    import re
    import tomllib

    from test_kind_simulation import FLUSH_SETUP, UR10
    from typer.testing import CliRunner

    from calib.cli import app

    known = tmp_path / "known.toml"
    known.write_text(FLUSH_SETUP)
    unknown = tmp_path / "unknown.toml"
    body = FLUSH_SETUP.replace(
        "planes = { table = { normal = [0, 0, 1], d = 0.2 }, wall = { normal = [1, 0, 0], d = 0.6 } }\n", "")
    unknown.write_text(body.split("[parameters]")[0] + '[parameters]\npreset = "full"\n[sampling]' +
                       body.split("[sampling]")[1])  # every candidate: the selection can write the scale
    runner = CliRunner()
    made = runner.invoke(app, ["simulate", "--urdf", str(UR10), "--setup", str(known), "--poses", "24", "--seed", "2",
                               "--out", str(tmp_path / "data.csv")])
    assert made.exit_code == 0, made.output
    result = runner.invoke(app, ["run", "--urdf", str(UR10), "--setup", str(unknown), "--measurements",
                                 str(tmp_path / "data.csv"), "--out", str(tmp_path / "out")])
    text = " ".join(result.output.split())
    assert result.exit_code == 2 and "Traceback" not in result.output, result.output
    assert "overall scale" in text
    found = re.search(r"measurement\.planes = (\{ table = \{[^}]*\}, wall = \{[^}]*\} \})", text)
    assert found, text
    planes = tomllib.loads(f"planes = {found.group(1)}")["planes"]
    assert abs(planes["table"]["d"] - 0.2) < 0.02 and abs(planes["wall"]["d"] - 0.6) < 0.02
    assert np.allclose(planes["table"]["normal"], [0, 0, 1], atol=0.02)
    assert np.allclose(planes["wall"]["normal"], [1, 0, 0], atol=0.02)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
