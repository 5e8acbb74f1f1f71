"""Messages a user reads: a refused direction's predicted error, a bad plane entry, the did-you-mean of a name."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from calib.analysis.gauge import UnseenDirection
from calib.analysis.rank_rule import _seen_how
from calib.analysis.workspace_check import WorkspaceCheck
from calib.cli import app
from calib.errors import closest, suggest
from calib.model.bundled import example_robot_data_dir

UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
PLANE = (Path(__file__).parent / "data/ur10_plane.toml").read_text()


def test_a_direction_predicted_beyond_a_km_is_said_not_seen_and_normal_figures_stay():
    """A refused direction seen only through round-off: no 14-digit figure; a normal one keeps its mm."""
    huge = UnseenDirection((("j1.x", 1.0),), 3, 4, std=31149678605.058)
    assert _seen_how(huge) == "predicted above 1 km: not seen"
    assert _seen_how(UnseenDirection((("j1.x", 1.0),), 3, 4, std=0.0234)) == "predicted 23 mm"
    assert _seen_how(UnseenDirection((("j1.x", 1.0),), 3, 4, std=999.0)) == "predicted 999000 mm"
    check = WorkspaceCheck(correction=0.002, predicted=4.2e10, poses=100, seed=0)
    assert "above 1 km" in check.sentence() and "42000000000000" not in check.sentence()
    assert "0.5 mm" in WorkspaceCheck(correction=0.002, predicted=0.0005, poses=100, seed=0).sentence()


@pytest.mark.parametrize("plane, key, words", [
    ("{ normal = [0.0, 0.0, 1.0] }", "measurement.planes.table",
     "has no 'd' (its distance from the origin, d [m])"),
    ("{ d = 0.1 }", "measurement.planes.table", "has no 'normal' (its normal, normal = [x, y, z])"),
    ("{}", "measurement.planes.table", "has no 'normal' (its normal, normal = [x, y, z]) and no 'd'"),
    ("{ normal = [0.0, 1.0], d = 0.1 }", "measurement.planes.table.normal",
     "must be 3 finite numbers [x, y, z], not a list of 2"),
    ("{ normal = [0.0, 0.0, 0.0], d = 0.1 }", "measurement.planes.table.normal", "is zero"),
    ('{ normal = [0.0, 0.0, 1.0], d = "0.1" }', "measurement.planes.table.d", "must be a number [m], not a string"),
    ("{ normals = [0.0, 0.0, 1.0], d = 0.1 }", "measurement.planes.table.normals", "Did you mean 'normal'?"),
    ("0.1", "measurement.planes.table", "must be a table { normal = [x, y, z], d = metres }, not a number"),
])
def test_a_bad_plane_says_what_is_wrong_not_the_dict(tmp_path, plane, key, words):
    setup = tmp_path / "plane.toml"
    setup.write_text(PLANE.replace('kind = "plane"', f'kind = "plane"\nplanes = {{ table = {plane} }}'))
    r = CliRunner().invoke(app, ["simulate", "--urdf", str(UR10), "--setup", str(setup), "--poses", "20",
                                 "--out", str(tmp_path / "d.csv")])
    text = " ".join(r.output.split())
    assert r.exit_code == 2, r.output
    assert f"'{key}'" in text and words in text, text
    assert "{'" not in text and "Traceback" not in text


def test_a_look_alike_character_ranks_first_and_case_still_does():
    """``left_eO`` (letter O) is ``left_e0`` (digit zero) whatever the order of the names; case first as before."""
    names = ["left_e1", "left_e2", "left_e0", "right_e0"]
    assert closest("left_eO", names) == ["left_e0"]
    assert closest("Ieft_e1", names) == ["left_e1"]  # capital I for l
    assert suggest("left_eO", list(reversed(names))) == " Did you mean 'left_e0'?"
    assert closest("M1_X", ["m1_z", "m1_x"]) == ["m1_x"]
    assert closest("lazer", ["laser", "tracker"]) == ["laser"]
    assert closest("wrist", ["left_e0"]) == []
