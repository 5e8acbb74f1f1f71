"""`calib init --kind K --link L`: a starter setup for every measurement kind measured at a link, which loads, and
with which `calib simulate` and `calib run` work on a robot no other starter names."""

from __future__ import annotations

import json
import tomllib

import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.measurements.kinds import KINDS, kind_named
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig

UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
LINKED = sorted(k for k in KINDS if kind_named(k).CHAIN_END is not None)


def invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.mark.parametrize("kind", LINKED)
def test_every_linked_kind_gets_a_starter_that_loads(kind, tmp_path):
    """The setup names the link with the kind's own key, gives the kind's keys, and loads as a rig of that kind."""
    out = tmp_path / f"{kind}.toml"
    r = invoke("init", "--urdf", UR10, "--kind", kind, "--link", "tool0", "--out", out)
    assert r.exit_code == 0, r.output
    assert f"wrote {out}" in " ".join(r.output.split())
    table = tomllib.loads(out.read_text())["measurement"]
    assert table["kind"] == kind
    end = kind_named(kind).CHAIN_END
    assert (table[end] == {"m1": "tool0"}) if end == "markers" else (table[end] == "tool0")
    rig = load_rig(UR10, out)
    assert rig.kind == kind and rig.setup.measurement.link == "tool0"


@pytest.mark.parametrize("kind", ["points", "sockets"])
def test_init_simulate_run(kind, tmp_path):
    """points and sockets (with the starter's known distance): simulate 40 poses, calibrate: exit 0, the calibrated
    robot fits its data better than the nominal one."""
    setup, data = tmp_path / "s.toml", tmp_path / "d.csv"
    assert invoke("init", "--urdf", UR10, "--kind", kind, "--link", "tool0", "--out", setup).exit_code == 0
    made = invoke("simulate", "--urdf", UR10, "--setup", setup, "--poses", 40, "--out", data)
    assert made.exit_code == 0, made.output
    r = invoke("run", "--urdf", UR10, "--setup", setup, "--measurements", data, "--out", tmp_path / "out")
    assert r.exit_code == 0, r.output
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    rows = {(row["set"], row["model"]): row for row in next(iter(results["sets"].values()))["figures"]}
    before = rows[("calibration", "registration only")]["rms_mm"]
    after = rows[("calibration", "calibrated")]["rms_mm"]
    assert after < before / 5, (before, after)


def test_the_laser_options_and_a_missing_link_are_refused(tmp_path):
    """--mount, --axis, --standoff place a laser module: refused with another kind, naming the flag; --link is
    needed; an unknown kind or link names its flag with the closest; nothing is written."""
    out = tmp_path / "x.toml"
    cases = [(["--kind", "points", "--mount", "tool0"], "--mount"), (["--kind", "points"], "--link"),
             (["--kind", "pointz", "--link", "tool0"], "--kind"), (["--kind", "points", "--link", "tool1"], "--link"),
             (["--link", "tool0", "--mount", "tool0"], "--link")]
    for args, flag in cases:
        r = invoke("init", "--urdf", UR10, *args, "--out", out)
        text = " ".join(r.output.split())
        assert r.exit_code == 2 and "Traceback" not in r.output and f"key '{flag}'" in text, (args, r.output)
        assert not out.exists()
    assert "Did you mean 'points'?" in " ".join(invoke("init", "--urdf", UR10, "--kind", "pointz", "--link",
                                                       "tool0", "--out", out).output.split())


def test_a_joint_at_its_two_pi_limit_is_radians_and_degrees_are_still_refused(tmp_path):
    """A UR10 joint's limits are ±2π: a pose at the limit (as inverse kinematics leaves it, -6.28318530818) is
    read as radians; 90 (degrees) is still refused as degrees, naming its line and column."""
    from calib.errors import MeasurementFileError
    from calib.measurements.kinds import read_data

    setup = tmp_path / "s.toml"
    assert invoke("init", "--urdf", UR10, "--kind", "points", "--link", "tool0", "--out", setup).exit_code == 0
    rig = load_rig(UR10, setup)
    head = ",".join(rig.joint_names) + ",m1_x,m1_y,m1_z\n"
    at_limit = tmp_path / "limit.csv"
    at_limit.write_text(head + "1.72,-2.89,-2.88,-6.28318530818,3.94,5.19,2.07,0.26,-0.53\n")
    assert read_data(at_limit, rig).q[0, 3] == pytest.approx(-6.28318530818)
    degrees = tmp_path / "degrees.csv"
    degrees.write_text(head + "1.72,-2.89,-2.88,90.0,3.94,5.19,2.07,0.26,-0.53\n")
    with pytest.raises(MeasurementFileError, match="looks like degrees") as error:
        read_data(degrees, rig)
    assert error.value.line == 2 and error.value.column == "wrist_1_joint"
