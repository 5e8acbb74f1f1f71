"""The rank rule of the kinds with nuisance: a Z1 (example-robot-data) touching one table is refused before the fit.

With every plane's distance estimated, one horizontal table leaves the arm's overall scale (its link lengths
together) seen so weakly that noise moves the fit along it: on the Z1 with 60 touches at 0.1 mm the calibrated
URDF came out 16 mm wrong away from the table where the nominal one is 4 mm wrong. The run must refuse, naming
that direction; three planes at different tilts (the UR10 case) see it and are accepted.
"""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

from calib.analysis.gauge import unseen_directions
from calib.cli import app
from calib.measurements.kinds import plane
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig

Z1 = example_robot_data_dir() / "z1_description/urdf/z1.urdf"
UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
DATA = __import__("pathlib").Path(__file__).parent / "data"
SETUP = """# A Z1 touching a table with a point of its gripper.
[measurement]
kind = "plane"
point_link = "gripperStator"
offset = [0.05, 0.0, 0.0]
sigma = 0.0001
"""


def _z1_table(tmp_path, n=60):
    """(rig, setup path, measurement file) of n touches on the table z = 30 mm, 0.1 mm noise, errors 2 mm / 0.2 deg."""
    setup = tmp_path / "z1_plane.toml"
    setup.write_text(SETUP)
    rig = load_rig(Z1, setup)
    rng = np.random.default_rng(0)
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.002, np.deg2rad(0.2))
    lo, hi = rig.sampling_ranges.T
    data = plane.simulate(rig, rng.uniform(lo, hi, (300, len(lo))), dk, np.array([0.05, 0.0, 0.0]),
                          {"table": (np.array([0.0, 0.0, 1.0]), 0.030)}, np.array(["table"] * 300), rng, 1e-4)
    inside = np.flatnonzero(np.all((data.q >= lo) & (data.q <= hi), axis=1))
    data = data.subset(inside[:n])
    path = tmp_path / "z1_plane.csv"
    path.write_text(data.to_csv())
    return rig, setup, path, data


def test_one_table_leaves_the_z1_scale_unseen(tmp_path):
    """The direction is the arm's link lengths along it, seen so weakly its predicted error exceeds 30 mm."""
    rig, _, _, data = _z1_table(tmp_path)
    assert len(data) == 60
    unseen = unseen_directions(rig, data)
    assert len(unseen) == 1
    names = [name for name, _ in unseen[0].terms]
    assert names[0] == "joint3.x" and {"joint4.x", "joint5.x"} <= set(names)
    assert unseen[0].std > 0.030 and unseen[0].rank == unseen[0].reference_rank - 1


def test_the_run_is_refused_before_the_fit(tmp_path):
    """`calib run` exits 2 naming the setup, the direction's members and the fixes; it writes nothing."""
    _, setup, csv, _ = _z1_table(tmp_path)
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["run", "--urdf", str(Z1), "--setup", str(setup), "--measurements", str(csv),
                                      "--out", str(out)])
    text = " ".join(result.output.split())
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert "cannot see 1 direction" in text and "joint3.x" in text and "joint4.x" in text
    assert "a second plane" in text and "smaller selection" in text
    assert not out.exists() or not any(out.iterdir())


def test_three_tilted_planes_see_every_direction():
    """The UR10 touching a table, a wall and a slope: no direction is refused."""
    rig = load_rig(UR10, DATA / "ur10_plane.toml")
    rng = np.random.default_rng(1)
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(1))
    lo, hi = rig.sampling_ranges.T
    planes = {"table": (np.array([0.0, 0.0, 1.0]), 0.1), "wall": (np.array([1.0, 0.0, 0.0]), 0.6),
              "slope": (np.array([0.0, 0.6, 0.8]), 0.5)}
    data = plane.simulate(rig, rng.uniform(lo, hi, (300, len(lo))), dk, np.array([0.01, -0.02, 0.11]), planes,
                          np.array(list(planes))[np.arange(300) % 3], rng, 1e-4)
    assert unseen_directions(rig, data) == ()
