"""`calib simulate` writes the files it wrote before one set became a stack of one.

``tests/data/simulate_golden/`` holds what `calib simulate --seed 3` wrote at main 951484b (before
`calib.measurements.simulated`): the measurement file and truth JSON of a one-set spots, sockets, points, plane,
poses and flush setup and of a two-set setup (spots + points, ``--errors random``), and the lines of each truth URDF
that differ from the nominal URDF (``truth_urdf_edits.json``). Since then the symbols of a chain's last origin
read that joint's name (``δαball_joint``) where 951484b wrote the laser module's ``LM`` for every kind. The text must be the same and every number the same
to 1e-12 (relative; the last digit of a float may depend on the machine's BLAS). The truth URDFs' ``rpy`` are
the roll-pitch-yaw triples nearest the nominal URDF's (:func:`calib.model.transforms.rpy_near`): in
``truth_urdf_edits.json`` the origins at pitch near ±90° or yaw near π are the same rotations (to 1e-15) as the ones
951484b wrote on :func:`~calib.model.transforms.matrix_rpy`'s branch.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir, mybot_urdf

ROOT = Path(__file__).parent
GOLDEN = ROOT / "data" / "simulate_golden"
UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
CASES = {  # case: (URDF, setup, poses, extra flags, files beside data.csv)
    "spots": (mybot_urdf(), None, 6, (), ("spots.csv",)),
    "sockets": (mukca_panda_dir() / "mukca_panda.urdf", None, 12, (), ("sockets.csv",)),
    "points": (UR10, ROOT.parent / "robots/ur10_points/ur10_points.toml", 6, (), ("points.csv",)),
    "plane": (UR10, ROOT / "data/ur10_plane.toml", 12, (), ("plane.csv",)),
    "poses": (UR10, ROOT / "data/ur10_poses.toml", 6, (), ("poses.csv",)),
    "flush": (UR10, GOLDEN / "flush.toml", 12, (), ("flush.csv",)),
    "two": (mybot_urdf(), GOLDEN / "two.toml", 6, ("--errors", "random"), ("two.laser.csv", "two.tracker.csv")),
}
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def same_text(got: str, want: str, rtol: float = 1e-12) -> bool:
    """The same text, every number equal to ``rtol`` (relative; 1e-15 absolute near zero)."""
    if NUMBER.sub("#", got) != NUMBER.sub("#", want):
        return False
    pairs = zip(NUMBER.findall(got), NUMBER.findall(want))
    return all(abs(float(a) - float(b)) <= rtol * abs(float(b)) + 1e-15 for a, b in pairs)


def test_same_text_sees_a_changed_digit():
    """The comparison fails on a changed number, a changed word and a missing line."""
    text = "# noise gauss:0.0001\n1.23456789012,-0.5\n"
    assert same_text(text, text)
    assert not same_text(text.replace("1.23456789012", "1.23456789013"), text)
    assert not same_text(text.replace("gauss", "uniform"), text)
    assert not same_text(text.splitlines()[0], text)


@pytest.mark.parametrize("case", list(CASES))
def test_simulate_writes_the_files_it_wrote_before(case, tmp_path):
    """Same seed, same files: the measurement file(s), the truth JSON (its ``truth_urdf`` and file names aside:
    the same stem) and the truth URDF's edited lines."""
    urdf, setup, poses, extra, files = CASES[case]
    args = ["simulate", "--urdf", urdf, *(["--setup", setup] if setup else []), "--poses", poses, "--seed", 3,
            *extra, "--out", tmp_path / f"{case}.csv"]
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    for name in (*files, f"{case}.truth.json"):
        assert same_text((tmp_path / name).read_text(), (GOLDEN / name).read_text()), name
    edits = json.loads((GOLDEN / "truth_urdf_edits.json").read_text())[case]
    lines = [b for a, b in zip(urdf.read_text().splitlines(), (tmp_path / f"{case}.truth.urdf").read_text().splitlines())
             if a != b]
    assert len(lines) == len(edits) and all(same_text(a, b) for a, b in zip(lines, edits))
