"""The poses and plane kinds on the UR10: Jacobians, noise-free round trips, bad input; a points run end to end."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from fd import assert_jacobian_matches_fd
from typer.testing import CliRunner

from calib.analysis.gauge import without_gauge
from calib.cli import app
from calib.errors import MeasurementFileError
from calib.estimators import calibrate
from calib.measurements.kinds import plane, points, poses, read_data
from calib.model.bundled import example_robot_data_dir, robots_dir
from calib.model.rig import load_rig
from calib.model.transforms import xyz_rpy_matrix

UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
DATA = __import__("pathlib").Path(__file__).parent / "data"
OFFSET = np.array([0.01, -0.02, 0.11])
"""The actual touching point in its link [m]."""
PLANES = {"table": (np.array([0.0, 0.0, 1.0]), 0.1), "wall": (np.array([1.0, 0.0, 0.0]), 0.6),
          "slope": (np.array([0.0, 0.6, 0.8]), 0.5)}


def _q(rig, rng, n):
    lo, hi = rig.sampling_ranges.T
    return rng.uniform(lo, hi, (n, len(lo)))


def _errors(rig, rng):
    return rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(1))


@pytest.fixture(scope="module")
def pose_case():
    rig = load_rig(UR10, DATA / "ur10_poses.toml")
    rng = np.random.default_rng(0)
    dk = _errors(rig, rng)
    data = poses.simulate(rig, _q(rig, rng, 120), dk, xyz_rpy_matrix([1.5, -0.4, 0.2], [0.1, 0.5, -1.0]),
                          xyz_rpy_matrix([0.01, 0.02, 0.05], [0.3, -0.1, 0.7]), rng)
    return rig, dk, data


@pytest.fixture(scope="module")
def plane_case():
    rig = load_rig(UR10, DATA / "ur10_plane.toml")
    rng = np.random.default_rng(1)
    dk = _errors(rig, rng)
    labels = np.array(list(PLANES))[np.arange(300) % 3]
    data = plane.simulate(rig, _q(rig, rng, 300), dk, OFFSET, PLANES, labels, rng)
    return rig, dk, data


def test_poses_jacobian(pose_case):
    """J over [dk; base-side; tool-side transforms], rotation rows through log3, matches finite differences."""
    rig, dk, data = pose_case
    obs = poses.observe(rig, data.subset(np.arange(10)))
    rng = np.random.default_rng(2)
    assert_jacobian_matches_fd(obs, np.concatenate([dk, obs.nuisance.initial + rng.normal(0, 1e-2, 12)]), len(dk))


def test_poses_round_trip(pose_case):
    """Noise-free, random errors on every origin: held-out poses reproduced to 1e-9 (m and weighted rad)."""
    rig, _, data = pose_case
    train, test = data.subset(np.arange(100)), data.subset(np.arange(100, 120))
    full = without_gauge(rig)
    result = calibrate(full, train, "lm")
    held = poses.observe(full, train).held_out(test)
    assert np.abs(result.residuals).max() < 1e-9
    assert np.abs(held.evaluate(result.dk, result.nuisance_estimate)[0]).max() < 1e-9


def test_plane_jacobian(plane_case):
    """J over [dk; point offset; 3 per plane] matches finite differences."""
    rig, dk, data = plane_case
    obs = plane.observe(rig, data.subset(np.arange(30)))
    rng = np.random.default_rng(3)
    assert_jacobian_matches_fd(obs, np.concatenate([dk, obs.nuisance.initial + rng.normal(0, 1e-2, len(obs.nuisance))]), len(dk))


def test_plane_simulation_touches_its_planes(plane_case):
    """Every simulated pose puts the actual point on its plane (plain forward kinematics); most poses make it."""
    rig, dk, data = plane_case
    oMl = rig.model.tool_placements(data.q, dk)[:, 0]
    point = oMl[:, :3, :3] @ OFFSET + oMl[:, :3, 3]
    normal = np.array([PLANES[label][0] for label in data.plane])
    distance = np.array([PLANES[label][1] for label in data.plane])
    assert np.abs(np.einsum("ni,ni->n", normal, point) - distance).max() < 1e-12
    assert len(data) > 200 and set(data.plane) == set(PLANES)


def test_plane_round_trip(plane_case):
    """Noise-free, three planes: held-out distances come back to 1e-9 m."""
    rig, _, data = plane_case
    n_train = int(0.8 * len(data))
    train, test = data.subset(np.arange(n_train)), data.subset(np.arange(n_train, len(data)))
    full = without_gauge(rig)
    result = calibrate(full, train, "lm")
    held = plane.observe(full, train).held_out(test)
    assert np.abs(result.residuals).max() < 1e-9
    assert np.abs(held.evaluate(result.dk, result.nuisance_estimate)[0]).max() < 1e-9
    normals = {label: n for label, n in zip(plane.observe(full, train).labels,
                                            plane.observe(full, train).normals(result.nuisance_estimate)[0])}
    assert len(normals) == 3


def test_non_unit_quaternion_is_refused(tmp_path, pose_case):
    """A quaternion of norm 1.1 names the file, its line and the qw column."""
    rig, _, data = pose_case
    text = data.subset(np.arange(3)).to_csv().splitlines()
    cells = text[2].split(",")
    cells[-4:] = [repr(1.1 * float(c)) for c in cells[-4:]]
    text[2] = ",".join(cells)
    path = tmp_path / "poses.csv"
    path.write_text("\n".join(text) + "\n")
    with pytest.raises(MeasurementFileError) as err:
        read_data(path, rig)
    assert err.value.line == 3 and err.value.column == "qw" and err.value.path == path


def test_poses_file_round_trip(tmp_path, pose_case):
    """A poses file written by PoseSet.to_csv reads back the same poses (1e-15)."""
    rig, _, data = pose_case
    path = tmp_path / "poses.csv"
    path.write_text(data.subset(np.arange(5)).to_csv())
    back = read_data(path, rig)
    np.testing.assert_allclose(back.poses, data.poses[:5], atol=1e-15)


def test_plane_with_too_few_poses(tmp_path, plane_case):
    """A plane touched by fewer than 4 poses names its first line and the plane column."""
    rig, _, data = plane_case
    part = data.subset(np.arange(15))
    labels = part.plane.copy()
    labels[5] = "lonely"
    path = tmp_path / "plane.csv"
    path.write_text(plane.PlaneSet(part.joint_names, part.q, labels).to_csv())
    with pytest.raises(MeasurementFileError) as err:
        read_data(path, rig)
    assert err.value.line == 7 and err.value.column == "plane"


def test_points_run_writes_marker_link(tmp_path):
    """`calib run --test` on simulated tracker data: held-out residual ~0, results.json nuisance in SI, and the
    calibrated URDF's marker link, loaded by plain Pinocchio, sits where the tracker saw the marker."""
    rig = load_rig(UR10, robots_dir() / "ur10_points" / "ur10_points.toml")
    rng = np.random.default_rng(5)
    tracker = xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0])
    data = points.simulate(rig, _q(rig, rng, 200), _errors(rig, rng), tracker, np.array([[0.03, -0.02, 0.08]]), rng)
    train, test = tmp_path / "train.csv", tmp_path / "test.csv"
    train.write_text(data.subset(np.arange(150)).to_csv())
    test.write_text(data.subset(np.arange(150, 200)).to_csv())
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["run", "--urdf", str(UR10), "--setup", str(robots_dir() / "ur10_points" /
                                      "ur10_points.toml"), "--measurements", str(train), "--test", str(test),
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "results.json").read_text())
    assert next(f for f in next(iter(doc["sets"].values()))["figures"] if f["set"] == "testing" and f["model"] == "calibrated")["max_mm"] < 5e-3  # noise-free: what is left is the weak prior's pull (~1 µm)
    marker = {n["name"]: n for n in doc["nuisance"]}
    assert marker["marker.m1.z"]["unit"] == "m" and abs(marker["marker.m1.z"]["estimate"]) < 1.0
    model = pin.buildModelFromXML(next(out.glob("*_calibrated.urdf")).read_text())
    frame = model.getFrameId("m1")
    assert frame < model.nframes
    pdata = model.createData()
    nu = {n["name"]: n["estimate"] for n in doc["nuisance"]}
    obs = points.PointObservation(rig, data.subset(np.arange(150)))
    T = obs.root_M_tracker(np.array([nu[f"tracker.{k}"] for k in ("x", "y", "z", "alpha", "beta", "theta")] + [0] * 3))
    for q, m in zip(data.q[150:155], data.points[150:155, 0]):
        pin.forwardKinematics(model, pdata, q)
        p = pin.updateFramePlacement(model, pdata, frame).translation
        assert np.linalg.norm(T[:3, :3] @ m + T[:3, 3] - p) < 1e-3


@pytest.mark.parametrize("setup, header, row, where", [
    ("ur10_points", "m1_x,m1_y", "0.1,0.2", ":2"),                      # missing column m1_z (header line 2)
    ("ur10_poses", "x,y,z,qx,qy,qz,qw", "0.1,0.2,0.3,0,0,0,2", ":3"),  # quaternion of norm 2 (line 3)
    ("ur10_plane", "plane", "table", ":3"),                           # one pose on the plane (line 3)
])
def test_bad_files_exit_2(tmp_path, setup, header, row, where):
    """Through the CLI, a bad file of each kind ends with exit code 2, naming the file and line, writing nothing."""
    setup_path = robots_dir() / "ur10_points" / "ur10_points.toml" if setup == "ur10_points" else DATA / f"{setup}.toml"
    joints = "shoulder_pan_joint,shoulder_lift_joint,elbow_joint,wrist_1_joint,wrist_2_joint,wrist_3_joint"
    path = tmp_path / "bad.csv"
    path.write_text(f"# a comment\n{joints},{header}\n0,-1,1,0,1,0,{row}\n")
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["run", "--urdf", str(UR10), "--setup", str(setup_path), "--measurements",
                                      str(path), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert f"{path}{where}" in result.output.replace("\n", "") and not out.exists()


def test_unknown_link_exits_2(tmp_path):
    """A point_link that is not in the URDF ends with exit code 2 and names the key."""
    path = tmp_path / "bad.toml"
    path.write_text((DATA / "ur10_plane.toml").read_text().replace('point_link = "tool0"', 'point_link = "tool9"'))
    result = CliRunner().invoke(app, ["run", "--urdf", str(UR10), "--setup", str(path), "--measurements",
                                      str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and "measurement.point_link" in result.output.replace("\n", "")


def test_unseen_test_plane_is_refused_before_the_fit(tmp_path, plane_case, monkeypatch):
    """A --test file on a plane the calibration file lacks exits 2 naming its line, and no fit is started."""
    import calib.runs.kinds

    rig, _, data = plane_case
    train, test = tmp_path / "train.csv", tmp_path / "test.csv"
    train.write_text(data.subset(np.arange(60)).to_csv())
    part = data.subset(np.arange(60, 66))
    labels = np.array(["ceiling"] * len(part))
    test.write_text(plane.PlaneSet(part.joint_names, part.q, labels).to_csv())

    def no_fit(*args, **kwargs):
        raise AssertionError("the fit started")

    monkeypatch.setattr(calib.runs.kinds, "fit", no_fit)
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["run", "--urdf", str(UR10), "--setup", str(DATA / "ur10_plane.toml"),
                                      "--measurements", str(train), "--test", str(test), "--out", str(out)])
    assert result.exit_code == 2, result.output
    text = result.output.replace("\n", "")
    assert f"{test}:2" in text and "plane 'ceiling' is not a plane of the calibration file" in text
    assert not out.exists()
