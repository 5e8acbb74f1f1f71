"""`calib import mukca`: the whole folder, or a training and a held-out part of it."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.measurements.mukca import read_mukca
from calib.model.bundled import mukca_panda_dir

FOLDER = mukca_panda_dir() / "panda_3"


def _placements(path):
    lines = [line for line in path.read_text().splitlines() if line and not line.startswith("#")]
    return {line.split(",")[-2] for line in lines[1:]}, len(lines) - 1


def test_placements_and_exclude_split_the_folder(tmp_path):
    """--exclude and --placements write complementary files whose poses add up to the folder's."""
    runner = CliRunner()
    train, test = tmp_path / "train.csv", tmp_path / "test.csv"
    assert runner.invoke(app, ["import", "mukca", str(FOLDER), "--out", str(train), "--exclude", "backcenter"]).exit_code == 0
    assert runner.invoke(app, ["import", "mukca", str(FOLDER), "--out", str(test), "--placements", "backcenter"]).exit_code == 0
    (train_labels, n_train), (test_labels, n_test) = _placements(train), _placements(test)
    every = read_mukca(FOLDER)
    assert test_labels == {"backcenter"} and train_labels == set(every.placements) - {"backcenter"}
    assert n_train + n_test == len(every)


@pytest.mark.parametrize("flag", ["--placements", "--exclude"])
def test_unknown_placement_exits_2_and_writes_nothing(tmp_path, flag):
    """A placement the folder does not have is named, with the ones it has; no file is written."""
    out = tmp_path / "x.csv"
    result = CliRunner().invoke(app, ["import", "mukca", str(FOLDER), "--out", str(out), flag, "nowhere"])
    assert result.exit_code == 2 and "'nowhere'" in result.output and "backcenter" in result.output
    assert not out.exists()
