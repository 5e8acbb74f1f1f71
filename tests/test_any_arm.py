"""Any arm, out of the box: calib init, simulate and run with default settings on four example-robot-data arms.

Each arm: ``calib init`` writes a starter setup, ``calib simulate`` measures it,
``calib run`` calibrates it; every command exits 0, and the held-out mean
distance between the calibrated URDF's spots and the true (noise-free) spots
is within 1.3x of the Cramér-Rao prediction of it, from the prediction of the held-out RMS that ``run``
reports (``predicted_rms_mm``: E|e|² per spot = 2 σ² of noise + the model error's mean square).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.analysis.auto_selection import load_calibration_rig
from calib.cli import app
from calib.measurements.dataset import read_measurements
from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig

ARMS = {  # name: (URDF under example-robot-data's robots/, mount link, poses)
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef", 60),
    "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", 60),
    "z1": ("z1_description/urdf/z1.urdf", "gripperStator", 60),
    "so101": ("so_arm_description/urdf/so101.urdf", "gripper_frame_link", 60),
}


def invoke(*args) -> str:
    result = CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


def held_out(urdf, setup, csv, out) -> tuple[float, float]:
    """(measured, predicted) RMS model error [mm] of the calibrated URDF's spots on the held-out poses."""
    results = json.loads((out / "results.json").read_text())
    rig, _ = load_calibration_rig(urdf, setup)
    truth = json.loads(csv.with_suffix(".truth.json").read_text())
    dk_true = rig.parameters.vector({p["name"]: p["true"] for p in truth["parameters"]})
    data = read_measurements(csv, rig)
    test = np.isin(data.lines, results["split"]["testing_lines"])
    q = data.q[test]
    stem = urdf.stem
    calibrated = load_rig(out / f"{stem}_calibrated.urdf", out / f"{stem}_calibrated.toml")
    distance = np.linalg.norm(laser_screen(calibrated).spots(q, check=False) - laser_screen(rig).spots(q, dk_true, check=False), axis=-1)
    spots = results["sets"]["spots"]
    row = next(r for r in spots["figures"] if r["set"] == "testing" and r["model"] == "calibrated")
    sigma_mm = 1e3 * spots["sigma"]["value_m"]
    predicted = np.sqrt(row["predicted_rms_mm"] ** 2 - 2 * sigma_mm**2)  # the noise's share taken out
    return 1e3 * float(np.sqrt(np.mean(distance**2))), float(predicted)


@pytest.mark.parametrize("arm", list(ARMS))
def test_init_simulate_run(arm, tmp_path):
    """init -> simulate -> run exit 0; held-out model error within 1.3x of the Cramér-Rao prediction."""
    path, mount, poses = ARMS[arm]
    urdf = example_robot_data_dir() / path
    setup, csv, out = tmp_path / f"{arm}.toml", tmp_path / f"{arm}.csv", tmp_path / "out"
    text = invoke("init", "--urdf", urdf, "--mount", mount, "--out", setup)
    assert "identifiable:" in text and "measurable:" in text
    invoke("simulate", "--urdf", urdf, "--setup", setup, "--poses", poses, "--out", csv)
    printed = invoke("run", "--urdf", urdf, "--setup", setup, "--measurements", csv, "--test-fraction", 0.2,
                     "--out", out)
    assert "preset auto:" in printed and "Unable to resolve" not in printed
    results = json.loads((out / "results.json").read_text())
    assert results["converged"] and results["parameter_selection"]["dropped"]
    assert "Parameters left out by preset auto" in (out / "report.md").read_text()
    measured, predicted = held_out(urdf, setup, csv, out)
    assert predicted / 1.3 < measured < 1.3 * predicted, (measured, predicted)


def test_base_setup_from_analyze_is_accepted_by_run(tmp_path):
    """SO-101: the base set `calib analyze --full --base-setup` writes on 30 poses, `calib run` accepts on 48
    (one rank rule; more poses only shrink the predicted standard deviations)."""
    path, mount, _ = ARMS["so101"]
    urdf = example_robot_data_dir() / path
    setup, base, csv = tmp_path / "so101.toml", tmp_path / "base.toml", tmp_path / "m.csv"
    invoke("init", "--urdf", urdf, "--mount", mount, "--out", setup)
    text = invoke("analyze", "--urdf", urdf, "--setup", setup, "--full", "--poses", 30, "--base-setup", base)
    # 4R + 6 = 26 for its five joints: the direction the nearly parallel axes almost see counts as redundant
    assert len(load_rig(urdf, base).parameters) == 26 and load_rig(urdf, base).parameters.error_model == "local"
    assert "rank rule:" in text
    invoke("simulate", "--urdf", urdf, "--setup", base, "--poses", 60, "--out", csv)
    invoke("run", "--urdf", urdf, "--setup", base, "--measurements", csv, "--out", tmp_path / "out")
