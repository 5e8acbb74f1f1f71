"""`calib import mukca`: the whole folder, or a training and a held-out part of it."""

from __future__ import annotations

import re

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


def test_one_placement_is_singular(tmp_path):
    """Importing one placement says "1 placement", not "1 placements"."""
    result = CliRunner().invoke(app, ["import", "mukca", str(FOLDER), "--out", str(tmp_path / "one.csv"),
                                      "--placements", "backleft"])
    assert result.exit_code == 0 and "1 placement: backleft" in result.output, result.output


@pytest.mark.parametrize("shipped", [True, False])
def test_missing_meshes_warn_once_and_never_for_the_shipped_robot(tmp_path, shipped):
    """`calib run` on MUKCa's Panda (its meshes are not shipped) warns about them once when the URDF is a user's
    copy (load and 3-D scene included), and not at all for the robot calib ships."""
    import shutil

    folder = mukca_panda_dir()
    if not shipped:
        folder = tmp_path / "copy"
        shutil.copytree(mukca_panda_dir(), folder, ignore=shutil.ignore_patterns("panda_3"))
    runner = CliRunner()
    data = tmp_path / "two.csv"
    assert runner.invoke(app, ["import", "mukca", str(FOLDER), "--out", str(data),
                               "--placements", "backleft,frontright"]).exit_code == 0
    result = runner.invoke(app, ["run", "--urdf", str(folder / "mukca_panda.urdf"), "--setup",
                                 str(folder / "mukca_panda.toml"), "--measurements", str(data),
                                 "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    warnings = re.findall(r"mesh files? not found|without its meshes", " ".join(result.output.split()))
    assert len(warnings) == (0 if shipped else 1), result.output


def test_a_bom_is_dropped_like_every_other_reader(tmp_path):
    """A hole file saved with a UTF-8 BOM imports exactly as without it."""
    import shutil

    src = mukca_panda_dir() / "panda_3"
    copy = tmp_path / "data"
    for placement in ("backleft", "frontright"):
        shutil.copytree(src / placement, copy / placement)
    hole = copy / "backleft" / "hole_0.csv"
    hole.write_bytes(b"\xef\xbb\xbf" + hole.read_bytes())
    with_bom, plain = read_mukca(copy), read_mukca(src).of_placements(["backleft", "frontright"])
    assert len(with_bom) == len(plain) and (with_bom.q == plain.q).all()
