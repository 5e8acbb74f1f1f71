"""Small promises a new user checked: an origin the data left alone keeps its text, a held-out file of another
robot is named, and an error message is never broken inside a word."""

from __future__ import annotations

import logging

import numpy as np
from typer.testing import CliRunner

from calib.cli import app
from calib.model.urdf_writer import UNCHANGED, calibrated_urdf, origin_edits


def test_rounding_sized_errors_leave_the_origin_as_written(mybot):
    """Errors of 1e-16 (a redundant parameter's estimate) rewrite nothing; 1e-9 rewrites that origin only."""
    dk = np.zeros(len(mybot.parameters))
    dk[0] = 1e-16
    assert origin_edits(mybot, dk) == []
    assert calibrated_urdf(mybot, dk) == calibrated_urdf(mybot, np.zeros_like(dk))
    dk[0] = 1e3 * UNCHANGED
    edits = origin_edits(mybot, dk)
    assert len(edits) == 1 and edits[0].joint == mybot.parameters.names[0].rsplit(".", 1)[0]


def test_a_held_out_file_of_another_robot_is_named(tmp_path, caplog):
    """MyBot spots with random errors: held-out poses simulated with another seed are another robot; the run
    warns, naming the file and how far the held-out RMS is above its prediction; the same robot's poses do not."""
    runner = CliRunner()
    for name, seed in (("train", 1), ("same", 1), ("other", 2)):
        poses = "30" if name == "train" else "10"
        args = ["simulate", "--poses", poses, "--seed", str(seed), "--errors", "random", "--out", str(tmp_path / f"{name}.csv")]
        assert runner.invoke(app, args).exit_code == 0
    # the "same" file: the first 10 poses of the same seed's robot are the training robot's
    for test, warned in (("same", False), ("other", True)):
        caplog.clear()
        logging.getLogger("calib").propagate = True
        with caplog.at_level(logging.WARNING, logger="calib"):
            result = runner.invoke(app, ["run", "--measurements", str(tmp_path / "train.csv"), "--test",
                                         str(tmp_path / f"{test}.csv"), "--out", str(tmp_path / f"out_{test}")])
        assert result.exit_code == 0, result.output
        text = " ".join(result.output.split()) + " ".join(r.getMessage() for r in caplog.records)
        assert ("times its Cramér-Rao prediction" in text) is warned, text[-600:]
        if warned:
            assert "other.csv" in text


def test_error_messages_are_not_broken_inside_words(tmp_path):
    """A CSV header error names the expected header; its long line stays whole (soft wrap)."""
    bad = tmp_path / "bad.csv"
    bad.write_text("j1,j2,j3,j4,j5,j6,j7_typo_in_a_long_joint_name,s1_x,s1_y,s2_x,s2_y,s3_x,s3_y\n0,0,0,0,0,0,0,0,0,0,0,0,0\n")
    result = CliRunner().invoke(app, ["run", "--measurements", str(bad), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "j7_typo_in_a_long_joint_name" in result.output


def test_prior_scale_flag(tmp_path):
    """`--prior-scale setup` keeps the setup's prior as given (λ = 1 in results.json); the default chooses λ from
    the data; a bad value exits 2 naming the flag."""
    import json
    from pathlib import Path

    folder = Path(__file__).parent / "data" / "figaroh_tiago"
    base = ["run", "--urdf", str(folder / "tiago_48_schunk.urdf"), "--setup", str(folder / "tiago.toml"),
            "--measurements", str(folder / "tiago_train_bl.csv")]
    runner = CliRunner()
    values = {}
    for scale in ("setup", None):
        out = tmp_path / f"out_{scale}"
        result = runner.invoke(app, base + ["--out", str(out)] + ([] if scale is None else ["--prior-scale", scale]))
        assert result.exit_code == 0, result.output
        values[scale] = json.loads((out / "results.json").read_text())["prior_scale"]["value"]
    assert values["setup"] == 1.0 and abs(values[None] - 1.0) > 0.1
    bad = runner.invoke(app, base + ["--out", str(tmp_path / "bad"), "--prior-scale", "huge"])
    assert bad.exit_code == 2 and "--prior-scale" in bad.output and "Traceback" not in bad.output
