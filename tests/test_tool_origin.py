"""The ``tool`` origin a chain appends when the measured link hangs from a movable joint (iCub's ``l_hand``, under
the revolute ``l_wrist_yaw``): the truth URDF of `calib simulate` and the calibrated URDF of `calib run` write it as
the fixed link ``tool`` of the measured link, and the frames a kind places on the link hang from it.

Plain Pinocchio FK of ``data.truth.urdf`` at the file's joint values, with the truth JSON's nuisance in the
``tool`` frame, gives back the noise-free simulated measurements to 1e-9 m (points and poses); the ``l_hand`` frame
itself does not (the random errors on ``tool`` are millimetres). A calibration from noisy data gives a calibrated
URDF whose frame (``m1``, ``tracked_frame``) is the truth URDF's at 30 other poses to a few σ.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.errors import UrdfError
from calib.measurements.kinds import read_data
from calib.measurements.kinds.points import rigid_fit
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig, tool_is_appended
from calib.model.urdf_writer import calibrated_urdf

from fk_helpers import placements as fk_placements

ICUB = example_robot_data_dir() / "icub_description/robots/icub.urdf"
POINTS = """[chain]
base = "chest"

[measurement]
kind = "points"
markers = { m1 = "l_hand" }
offsets = { m1 = [0.0, 0.0, 0.03] }
sigma = 0.0001
"""
POSES = """[chain]
base = "chest"

[measurement]
kind = "poses"
tool_link = "l_hand"
tool = { xyz = [0.01, -0.02, 0.05], rpy = [0.1, -0.2, 0.3] }
sigma = 0.0001
sigma_angle = 0.0005

[parameters]
preset = "full"
"""
SIGMA = 1e-4


def invoke(*args) -> str:
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result.output


def placements(urdf: Path, frame: str, base: str, q: np.ndarray, names) -> np.ndarray:
    """(n, 4, 4) ``base_M_frame`` by plain Pinocchio FK of ``urdf`` at ``q`` (n, len(names)) of the joints ``names``
    (the others at their neutral value)."""
    return fk_placements(urdf, frame, q, names, base=base)


def simulate(folder: Path, setup: str, noise: bool, poses: int = 40) -> tuple[Path, Path]:
    path = folder / "s.toml"
    path.write_text(setup)
    invoke("simulate", "--urdf", ICUB, "--setup", path, "--poses", poses, "--errors", "random", "--seed", 1,
           *(() if noise else ("--noise", 0)), "--out", folder / "d.csv")
    return path, folder / "d.csv"


def _setup_file(text: str, folder: Path) -> Path:
    path = folder / "s.toml"
    path.write_text(text)
    return path


def test_the_hand_hangs_from_a_movable_joint(tmp_path):
    """The case: l_hand's own joint is revolute, so the chain ends at the appended tool origin."""
    rig = load_rig(ICUB, _setup_file(POINTS, tmp_path))
    assert tool_is_appended(rig) and rig.origins[-1].joint == "tool" and "tool" not in rig.robot.links
    assert {f"tool.{k}" for k in ("x", "y", "z", "alpha", "beta", "theta")} <= set(rig.parameters.names)


def test_truth_urdf_gives_back_noise_free_points(tmp_path):
    """Points: the truth URDF's ``tool`` frame with the truth's marker offset, mapped by the truth's tracker pose,
    is every measured marker to 1e-9 m; the l_hand frame with the same offset misses by millimetres."""
    setup, csv = simulate(tmp_path, POINTS, noise=False)
    rig = load_rig(ICUB, setup)
    truth = json.loads((tmp_path / "d.truth.json").read_text())
    assert truth["tool_frame"] == {"link": "tool", "fixed_to": "l_hand"}
    data = read_data(csv, rig)
    tracker = np.array(truth["nuisance"]["root_M_tracker"])
    offset = np.r_[truth["nuisance"]["offsets"]["m1"], 1.0]
    errors = {}
    for frame in ("tool", "l_hand"):
        M = placements(tmp_path / "d.truth.urdf", frame, "chest", data.q, rig.joint_names)
        seen = (np.linalg.inv(tracker) @ M @ offset)[:, :3]
        errors[frame] = np.abs(seen - data.points[:, 0]).max()
    assert errors["tool"] < 1e-9, errors
    assert errors["l_hand"] > 1e-3, errors


def test_truth_urdf_gives_back_noise_free_poses(tmp_path):
    """Poses: the truth URDF's ``tool`` frame times the truth's ``link_M_tool``, seen from the truth's measuring
    frame, is every measured pose to 1e-9 (m and rotation-matrix entries)."""
    setup, csv = simulate(tmp_path, POSES, noise=False, poses=20)
    rig = load_rig(ICUB, setup)
    truth = json.loads((tmp_path / "d.truth.json").read_text())
    data = read_data(csv, rig)
    base, tool = (np.array(truth["nuisance"][k]) for k in ("root_M_base", "link_M_tool"))
    errors = {}
    for frame in ("tool", "l_hand"):
        M = placements(tmp_path / "d.truth.urdf", frame, "chest", data.q, rig.joint_names)
        errors[frame] = np.abs(np.linalg.inv(base) @ M @ tool - data.poses).max()
    assert errors["tool"] < 1e-9, errors
    assert errors["l_hand"] > 1e-3, errors


def test_calibrated_urdf_carries_the_tool_estimate(tmp_path):
    """calibrated_urdf of a dk with errors on tool: its ``tool`` frame is the model's measured frame to 1e-12 at 5
    poses; at nominal the frame is written at identity."""
    rig = load_rig(ICUB, _setup_file(POSES, tmp_path))
    dk = np.zeros(len(rig.parameters))
    for name, value in (("tool.x", 0.004), ("tool.z", -0.003), ("tool.alpha", 0.01), ("tool.theta", -0.02),
                        ("l_elbow.theta", 0.01)):
        dk[rig.parameters.index(name)] = value
    folder = tmp_path
    (folder / "c.urdf").write_text(calibrated_urdf(rig, dk))
    (folder / "n.urdf").write_text(calibrated_urdf(rig, np.zeros(len(rig.parameters))))
    q = np.random.default_rng(2).uniform(*rig.sampling_ranges.T, (5, len(rig.joints)))
    model = rig.model.tool_placements(q, dk)[:, 0]
    got = placements(folder / "c.urdf", "tool", "chest", q, rig.joint_names)  # the model's universe: the chain base
    assert np.abs(got - model).max() < 1e-12
    assert '<child link="tool"/>\n        <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>' in (folder / "n.urdf").read_text()


@pytest.mark.parametrize("kind", ["points", "poses"])
def test_calibration_recovers_the_truth_frame(kind, tmp_path):
    """Noisy data (σ = 0.1 mm): the calibrated URDF's frame (``m1`` on ``tool``; ``tracked_frame`` on ``tool``) is the
    truth URDF's (``tool`` with the truth's offset) at 30 other poses, after the kind's rigid fit, to 5 σ; the
    nominal robot is more than 5 mm off."""
    setup, csv = simulate(tmp_path, POINTS if kind == "points" else POSES, noise=True)
    invoke("run", "--urdf", ICUB, "--setup", setup, "--measurements", csv, "--out", tmp_path / "out")
    calibrated = tmp_path / "out" / "icub_calibrated.urdf"
    text = calibrated.read_text()
    frame = "m1" if kind == "points" else "tracked_frame"
    assert f'<joint name="{frame}_joint" type="fixed">\n        <parent link="tool"/>' in text
    rig = load_rig(ICUB, setup)
    truth = json.loads((tmp_path / "d.truth.json").read_text())["nuisance"]
    inside = np.r_[truth["offsets"]["m1"], 1.0] if kind == "points" else np.array(truth["link_M_tool"])[:, 3]
    q = np.random.default_rng(7).uniform(*rig.sampling_ranges.T, (30, len(rig.joints)))
    names = rig.joint_names
    true = (placements(tmp_path / "d.truth.urdf", "tool", "chest", q, names) @ inside)[:, :3]
    got = placements(calibrated, frame, "chest", q, names)[:, :3, 3]
    nominal = (placements(ICUB, "l_hand", "chest", q, names) @ inside)[:, :3]
    R, t = rigid_fit(got, true)
    error = np.linalg.norm(got @ R.T + t - true, axis=1).max()
    R, t = rigid_fit(nominal, true)
    assert np.linalg.norm(nominal @ R.T + t - true, axis=1).max() > 5e-3
    assert error < 5 * SIGMA, error


def test_a_urdf_link_named_tool_is_refused(tmp_path):
    """A URDF that already has a link 'tool' cannot take the appended origin's frame: UrdfError naming it."""
    urdf = tmp_path / "icub.urdf"
    urdf.write_text(ICUB.read_text().replace('</robot>', '<link name="tool"/><joint name="tool_j" type="fixed">'
                                             '<parent link="chest"/><child link="tool"/></joint></robot>'))
    with pytest.raises(UrdfError, match="'tool'"):
        load_rig(urdf, _setup_file(POINTS, tmp_path))


def test_truth_setup_places_a_setup_placed_module(tmp_path):
    """Laser spots with the module in the setup (the Panda of robots/panda): `calib simulate` writes d.truth.toml,
    the setup with the module's true placement; the truth URDF and that setup, with no errors, give back the
    noise-free spots to 1e-9 m (the nominal setup misses by millimetres)."""
    from calib.measurements.kinds.laser_screen import laser_screen

    urdf = example_robot_data_dir() / "panda_description/urdf/panda.urdf"
    setup = tmp_path / "panda.toml"
    setup.write_text((Path(__file__).parents[1] / "robots/panda/panda.toml").read_text())
    text = invoke("simulate", "--urdf", urdf, "--setup", setup, "--poses", 12, "--noise", 0, "--out", tmp_path / "d.csv")
    assert "d.truth.toml" in text
    assert json.loads((tmp_path / "d.truth.json").read_text())["truth_setup"] == "d.truth.toml"
    assert (tmp_path / "d.truth.toml").read_text().startswith("# Simulated by calib: module.xyz and module.rpy")
    data = read_data(tmp_path / "d.csv", load_rig(urdf, setup))
    errors = {}
    for name, rig_setup in (("truth", tmp_path / "d.truth.toml"), ("nominal", setup)):
        rig = load_rig(tmp_path / "d.truth.urdf", rig_setup)
        errors[name] = np.abs(laser_screen(rig).spots(data.q, np.zeros(len(rig.parameters))) - data.spots).max()
    assert errors["truth"] < 1e-9 and errors["nominal"] > 1e-3, errors
