"""The nuisance geometry of each kind reproduces its observation's residuals, and the kinds' run is typed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.measurements.kinds import plane, points, poses, sockets
from calib.measurements.kinds.geometry import geometry
from calib.measurements.mukca import read_mukca
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir, robots_dir
from calib.model.rig import load_rig
from calib.model.transforms import xyz_rpy_matrix
from calib.report.outputs import calibration_outputs
from calib.runs.kinds import HeldOutResiduals, PlacementRow
from calib.runs.run import calibrate_kind

UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
DATA = Path(__file__).parent / "data"


def _case(setup: Path, seed: int):
    rig = load_rig(UR10, setup)
    rng = np.random.default_rng(seed)
    lo, hi = rig.sampling_ranges.T
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(1))
    return rig, rng, dk, rng.uniform(lo, hi, (30, len(lo)))


def test_points_geometry_maps_measurements_like_the_residual():
    """root_M_tracker · m - (R_l offset + t_l) is the observation's residual, at random nuisance values."""
    rig, rng, dk, q = _case(robots_dir() / "ur10_points" / "ur10_points.toml", 0)
    data = points.simulate(rig, q, dk, xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0]),
                           np.array([[0.03, -0.02, 0.08]]), rng, sigma=1e-4)
    obs = points.observe(rig, data)
    nu = obs.nuisance.initial + rng.normal(0, 0.05, len(obs.nuisance))
    g = geometry(obs, nu)
    oMl = rig.model.tool_placements(data.q, dk)[:, 0]
    predicted = oMl[:, :3, :3] @ g.offsets["m1"] + oMl[:, :3, 3]
    M = g.root_M_tracker
    np.testing.assert_allclose(data.points[:, 0] @ M[:3, :3].T + M[:3, 3] - predicted,
                               obs.data_residual(obs.evaluate(dk, nu)[0])[:, 0], atol=1e-12)


def test_poses_geometry_gives_the_position_residual():
    """(root_M_base · measured - root_M_link · link_M_tool) positions are the observation's position rows."""
    rig, rng, dk, q = _case(DATA / "ur10_poses.toml", 1)
    data = poses.simulate(rig, q, dk, xyz_rpy_matrix([1.5, -0.4, 0.2], [0.1, 0.5, -1.0]),
                          xyz_rpy_matrix([0.01, 0.02, 0.05], [0.3, -0.1, 0.7]), rng, sigma=1e-4, sigma_angle=1e-3)
    obs = poses.observe(rig, data)
    nu = obs.nuisance.initial + rng.normal(0, 0.05, 12)
    g = geometry(obs, nu)
    A = g.root_M_base @ data.poses
    B = rig.model.tool_placements(data.q, dk)[:, 0] @ g.link_M_tool
    np.testing.assert_allclose(A[:, :3, 3] - B[:, :3, 3], obs.data_residual(obs.evaluate(dk, nu)[0])[:, :3],
                               atol=1e-12)


def test_plane_and_sockets_geometry():
    """plane: d - n · p is the residual, n of unit length; sockets: the centres are the nuisance values in order."""
    rig, rng, dk, q = _case(DATA / "ur10_plane.toml", 2)
    labels = np.array(["a", "b"])[np.arange(30) % 2]
    data = plane.PlaneSet(rig.joint_names, q, labels)
    obs = plane.observe(rig, data)
    nu = obs.nuisance.initial + rng.normal(0, 0.05, len(obs.nuisance))
    g = geometry(obs, nu)
    oMl = rig.model.tool_placements(data.q, dk)[:, 0]
    p = oMl[:, :3, :3] @ g.offsets["point"] + oMl[:, :3, 3]
    expected = np.array([g.planes[label][1] - g.planes[label][0] @ pi for label, pi in zip(labels, p)])
    np.testing.assert_allclose(expected, obs.evaluate(dk, nu)[0], atol=1e-12)
    assert all(abs(np.linalg.norm(n) - 1) < 1e-12 for n, _ in g.planes.values())
    mukca = load_rig(mukca_panda_dir() / "mukca_panda.urdf", mukca_panda_dir() / "mukca_panda.toml")
    part = read_mukca(mukca_panda_dir() / "panda_3").of_placements(["backleft"])
    socket_obs = sockets.observe(mukca, part)
    nu = rng.normal(size=len(socket_obs.nuisance))
    g = geometry(socket_obs, nu)
    np.testing.assert_array_equal(g.centres[("backleft", "1")], nu[3:6])
    with pytest.raises(TypeError):
        geometry(object(), nu)


def test_kind_run_is_typed_and_its_json_holds_the_geometry():
    """A points run: held-out residuals as a typed figure (m), the JSON in mm, its geometry the run's; a sockets run:
    per-placement rows."""
    rig, rng, dk, _ = _case(robots_dir() / "ur10_points" / "ur10_points.toml", 3)
    lo, hi = rig.sampling_ranges.T
    data = points.simulate(rig, rng.uniform(lo, hi, (120, len(lo))), dk,
                           xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0]), np.array([[0.03, -0.02, 0.08]]), rng)
    run = calibrate_kind(rig, data.subset(np.arange(100)), test=data.subset(np.arange(100, 120)))
    assert isinstance(run.testing, HeldOutResiduals) and run.calibration_figures is None
    assert run.testing.poses == 20 and run.testing.max < 5e-6  # noise-free: the weak prior's pull
    doc = calibration_outputs(run).results
    assert next(f for f in next(iter(doc["sets"].values()))["figures"] if f["set"] == "testing" and f["model"] == "calibrated")["max_mm"] == pytest.approx(1e3 * run.testing.max)
    np.testing.assert_allclose(doc["geometry"]["root_M_tracker"], run.geometry.root_M_tracker)
    with pytest.raises(AttributeError):
        run.testing.max = 0.0  # frozen
    mukca = load_rig(mukca_panda_dir() / "mukca_panda.urdf", mukca_panda_dir() / "mukca_panda.toml")
    part = read_mukca(mukca_panda_dir() / "panda_3").of_placements(["backleft", "frontright"])
    run = calibrate_kind(mukca, part)
    assert all(isinstance(r, PlacementRow) for r in run.calibration_figures) and run.testing is None
    assert [r.placement for r in run.calibration_figures] == ["backleft", "frontright"]
