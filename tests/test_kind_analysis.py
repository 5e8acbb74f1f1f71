"""`calib analyze` for every measurement kind: rank after the gauge and the nuisance, and the Cramér-Rao prediction
of the kind's held-out figure, checked by Monte Carlo."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.analysis.design_analysis import analyze_case
from calib.measurements.stack import RigStack, SetsData
from calib.cli import app
from calib.estimators.problem import Problem
from calib.measurements.kinds import observe, plane, points
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir
from calib.model.rig import load_rig

ROOT = Path(__file__).parent
UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
PANDA = mukca_panda_dir() / "mukca_panda.urdf"
POINTS = ROOT.parent / "robots/ur10_points/ur10_points.toml"
PLANE = ROOT / "data/ur10_plane.toml"
FLUSH = """[measurement]
kind = "flush"
contact_link = "tool0"
offset = [0.0, 0.0, 0.05]

[parameters]
preset = "full"

[sampling]
ranges = { shoulder_pan_joint = [-3.1, 3.1], shoulder_lift_joint = [-3.1, 3.1], wrist_1_joint = [-3.1, 3.1], wrist_2_joint = [-3.1, 3.1], wrist_3_joint = [-3.1, 3.1] }
"""


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.mark.parametrize("kind, urdf, setup, poses, gauge, nuisance", [
    ("sockets", PANDA, PANDA.with_suffix(".toml"), 12, 6, 18),
    ("points", UR10, POINTS, 12, 12, 9),
    ("plane", UR10, PLANE, 24, 12, 12),  # one row per touch: 12 would all go to the nuisance
    ("flush", UR10, None, 12, 12, 11),
])
def test_analyze_every_kind(kind, urdf, setup, poses, gauge, nuisance, tmp_path):
    """`calib analyze --poses N --json` on each kind: the gauge dropped, the nuisance projected out, a rank no larger
    than the rows allow, a base set of that size, and a positive predicted held-out error."""
    logging.getLogger("calib").setLevel(logging.ERROR)
    if setup is None:
        setup = tmp_path / "flush.toml"
        setup.write_text(FLUSH)
    result = run("analyze", "--urdf", urdf, "--setup", setup, "--poses", poses, "--json", tmp_path / "a.json")
    assert result.exit_code == 0, result.output
    assert f"measurement kind {kind}" in result.output and "predicted held-out RMS model error" in result.output
    doc = json.loads((tmp_path / "a.json").read_text())
    assert doc["kind"] == kind and len(doc["gauge"]) == gauge and doc["n_nuisance"] == nuisance
    assert doc["n_parameters"] == doc["n_candidates"] - gauge and doc["n_poses"] == poses
    assert 0 < doc["rank"] <= min(doc["n_parameters"], doc["n_rows"] - nuisance)
    assert len(doc["base_parameters"]) == doc["rank"]
    assert doc["predicted"]["held_out_rms_m"] > 0 and doc["predicted"]["reference_poses"] == poses


def test_analyze_a_files_poses(tmp_path):
    """--measurements FILE analyses that file's poses and labels (a simulated sockets file)."""
    csv = tmp_path / "s.csv"
    assert run("simulate", "--urdf", PANDA, "--poses", 12, "--noise", 0, "--out", csv).exit_code == 0
    result = run("analyze", "--urdf", PANDA, "--measurements", csv, "--json", tmp_path / "a.json")
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "a.json").read_text())
    assert doc["n_poses"] == 12 and doc["kind"] == "sockets" and doc["n_rows"] == 3 * 12 + 3  # three pairs' distances


def analyze_kind(rig, data, reference=None):
    """:func:`analyze_case` on a stack of one set."""
    stack = RigStack.of(rig)
    return analyze_case(stack, SetsData({stack.names[0]: data}),
                        reference=None if reference is None else SetsData({stack.names[0]: reference}))


def test_planes_miss_the_scale_a_tracker_sees():
    """The same 60 poses, the same point: three planes with their distances estimated determine one direction fewer
    than a tracker of the point (the arm's overall scale)."""
    rp, rm = load_rig(UR10, PLANE), load_rig(UR10, POINTS)
    zero = np.zeros(len(rp.parameters))
    q = plane.sample_poses(rp, 60, np.random.default_rng(0))
    on_planes = analyze_kind(rp, plane.simulate_set(rp, q, zero, None, False)[0]).report
    tracked = analyze_kind(rm, points.simulate_set(rm, q, zero, None, False)[0]).report
    assert on_planes.parameters == tracked.parameters
    assert on_planes.rank == tracked.rank - 1


def test_predicted_held_out_error_matches_monte_carlo():
    """UR10 points, 20 poses at σ = 0.1 mm, the base set fitted by Gauss-Newton with the tracker pose and offset:
    the RMS model error on 20 other poses (their nuisance re-fitted) over 40 noise draws is within 15 % of the
    Cramér-Rao prediction (measured: 59.4 µm against 60.0 µm)."""
    rig = load_rig(UR10, POINTS)
    zero = np.zeros(len(rig.parameters))
    rng = np.random.default_rng(1)
    design = points.simulate_set(rig, points.sample_poses(rig, 20, rng), zero, rng, False)[0]
    reference = points.simulate_set(rig, points.sample_poses(rig, 20, rng), zero, rng, False)[0]
    analysis = analyze_kind(rig, design, reference=reference)
    base = rig.with_parameters(rig.parameter_set("custom", analysis.report.base, error_model=rig.parameters.error_model))
    squares = []
    for _ in range(40):
        noisy = points.simulate_set(rig, design.q, zero, rng, True)[0]
        problem = Problem(base, noisy)
        x = problem.x0.copy()
        for _ in range(4):
            e, J = problem.evaluate(x)
            x += np.linalg.lstsq(J, e, rcond=None)[0]
        dk = x[: len(base.parameters)]
        held_out = observe(base, reference)
        squares.append(np.mean(held_out.evaluate(dk, held_out.fit_nuisance(dk))[0] ** 2))
    measured = float(np.sqrt(np.mean(squares)))
    assert abs(measured / analysis.predicted_rms - 1) < 0.15, (measured, analysis.predicted_rms)


@pytest.mark.parametrize("args, key", [
    (["--poses", "5", "--measurements", "x.csv"], "--poses"),
    (["--poses", "5"], "measurement.planes"),  # 5 touches on 3 planes: fewer than 4 per plane
])
def test_bad_analyze_input_exits_2(args, key, tmp_path):
    result = run("analyze", "--urdf", UR10, "--setup", PLANE, *args)
    assert result.exit_code == 2, result.output
    assert key in result.output and "Traceback" not in result.output


def test_a_bad_measurement_file_exits_2(tmp_path):
    """A points file without its marker columns, analysed on a points setup: exit 2 naming the file."""
    bad = tmp_path / "bad.csv"
    bad.write_text("shoulder_pan_joint,shoulder_lift_joint,elbow_joint,wrist_1_joint,wrist_2_joint,wrist_3_joint\n"
                   "0,0,0,0,0,0\n")
    result = run("analyze", "--urdf", UR10, "--setup", POINTS, "--measurements", bad)
    assert result.exit_code == 2 and "bad.csv" in result.output and "Traceback" not in result.output


def _base_set_only(case_design, report, reference_design):
    """The held-out prediction from the base set's covariance alone (as if the directions the design leaves to the
    prior had no error)."""
    from calib.analysis.design_analysis import base_covariance

    cols, C = base_covariance(case_design, report)
    names = reference_design.rig.parameters.names
    B = np.column_stack([reference_design.A[:, names.index(n)] if n in names else np.zeros(len(reference_design.A))
                         for n in report.base])
    return float(np.sqrt(np.sum((B @ C) * B) / reference_design.n_rows))


def test_a_design_that_misses_directions_predicts_their_prior_share():
    """UR10 tracker, every candidate: five poses leave directions that 100 other poses see. Their held-out
    prediction counts those at the prior's scale (about a centimetre), where the base set alone predicted a tenth
    of a millimetre as if their errors did not exist; 100 poses see all that any pose sees, and the full preset's
    re-parameterisations (seen by no pose) add nothing to their prediction."""
    from calib.analysis.design_analysis import design, predicted_rms

    rig = load_rig(UR10, POINTS)
    rig = rig.with_parameters(rig.parameter_set("full"))
    stack = RigStack.of(rig)
    name = stack.names[0]
    zero = np.zeros(len(rig.parameters))
    rng = np.random.default_rng(4)
    reference = points.simulate_set(rig, points.sample_poses(rig, 100, rng), zero, None, False)[0]
    ref = design(stack, SetsData({name: reference}))
    figures = {}
    for n in (5, 100):
        data = SetsData({name: points.simulate_set(rig, points.sample_poses(rig, n, rng), zero, None, False)[0]})
        d, case = design(stack, data), analyze_case(stack, data)
        assert case.report.rank < len(d.rig.parameters)  # the full preset is redundant at any number of poses
        figures[n] = (predicted_rms(d, case.report, ref), _base_set_only(d, case.report, ref), case.report.rank)
    few, many = figures[5], figures[100]
    assert few[2] < many[2]
    assert few[0] > 5e-3 and few[1] < few[0] / 10, few
    assert many[0] < 1e-3 and many[0] == pytest.approx(many[1], rel=1e-6), many
