"""Laser spots with a held-out file: `calib run --measurements A --test B` calibrates on every pose of A and
reports B's figures; --test with --test-fraction is refused."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from calib.cli import app
from calib.measurements.dataset import read_measurements
from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.rig import load_rig
from calib.model.bundled import mybot_urdf
from calib.runs.run import calibrate_kind


def test_spots_held_out_file(tmp_path):
    runner = CliRunner()
    train, test = tmp_path / "train.csv", tmp_path / "test.csv"
    for path, poses, seed in ((train, 40, 1), (test, 20, 2)):
        r = runner.invoke(app, ["simulate", "--poses", str(poses), "--seed", str(seed), "--out", str(path)])
        assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["run", "--measurements", str(train), "--test", str(test), "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    d = json.loads((tmp_path / "o" / "results.json").read_text())
    assert d["split"]["test_measurements"] == str(test) and len(d["split"]["testing_lines"]) == 20
    assert len(d["split"]["calibration_lines"]) == 40 and d["sets"]["spots"]["test_poses"] == 20
    rig = load_rig(mybot_urdf())
    run = calibrate_kind(rig, read_measurements(train, rig), test=read_measurements(test, rig))
    held = read_measurements(test, rig)
    after = np.linalg.norm(laser_screen(run.base).spots(held.q, run.result.dk, check=False) - held.spots, axis=-1)
    row = next(f.figures for f in run.figures if f.set == "testing" and f.model == "calibrated")
    assert run.testing.poses == 20
    assert np.allclose([row[f"{l}_mean_mm"] for l in rig.frame_names], 1e3 * after.mean(axis=0), rtol=1e-12)
    json_row = next(f for f in next(iter(d["sets"].values()))["figures"] if f["set"] == "testing" and f["model"] == "calibrated")
    assert json_row["l1_mean_mm"] == row["l1_mean_mm"] and json_row["predicted_rms_mm"] > 0
    r = runner.invoke(app, ["run", "--measurements", str(train), "--test", str(test), "--test-fraction", "0.2",
                            "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "not both" in r.output
