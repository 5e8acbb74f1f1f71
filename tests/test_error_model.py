"""The two error models: the paper's additive Euler angles and the gimbal-free local correction."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.analysis.identifiability import analyze
from calib.errors import SetupError
from calib.measurements.kinds.laser_screen import laser_screen
from calib.measurements.simulation import sample_poses
from calib.model.rig import load_rig
from calib.model.setup_file import parse_setup_text
from calib.model.transforms import homogeneous, matrix_rpy, origin_matrix, rot, rpy_matrix
from calib.model.urdf import load_robot
from calib.model.urdf_writer import calibrated_setup, calibrated_urdf

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="module")
def gimbal():
    """A 4R chain with origins at pitch +90 deg, -90 deg and Ry(pi), and the module at pitch exactly 90 deg."""
    return load_rig(DATA / "gimbal.urdf", DATA / "gimbal.toml")


def test_defaults_local_for_auto_and_full_euler_for_paper(gimbal, mybot):
    """Any URDF but MyBot defaults to preset auto (full, local); MyBot keeps the paper's Euler model."""
    assert gimbal.preset == "auto" and gimbal.parameters.error_model == "local" and len(gimbal.parameters) == 30
    assert mybot.preset == "paper" and mybot.parameters.error_model == "euler"
    assert gimbal.parameter_set("full").error_model == "local"
    assert gimbal.parameter_set("custom", ("j1.x",)).error_model == "euler"
    with pytest.raises(SetupError, match="error_model"):
        gimbal.parameter_set("paper", error_model="local")


def test_local_origin_is_nominal_times_correction(gimbal, rng):
    """In the local model the actual origin is N · Trans(d) · Rx · Ry · Rz, even at pitch 90 deg."""
    dk = rng.normal(0, 0.01, len(gimbal.parameters))
    offsets = gimbal.parameters.offsets(dk)
    for origin, off, M in zip(gimbal.origins, offsets, gimbal.actual_placements(dk)):
        correction = homogeneous(rot("x", off[3]) @ rot("y", off[4]) @ rot("z", off[5]), off[:3])
        np.testing.assert_allclose(M, origin.matrix @ correction, atol=1e-15)


@pytest.mark.parametrize("error_model", ["local", "euler"])
def test_jacobian_matches_finite_differences_at_singular_origins(gimbal, rng, error_model):
    """Analytic spot Jacobian of both error models equals central differences on the gimbal chain."""
    rig = gimbal.with_parameters(gimbal.parameter_set("full", error_model=error_model))
    q = sample_poses(rig, 3, rng)
    dk = rng.normal(0.0, 1e-3, len(rig.parameters))
    _, J = laser_screen(rig).spots_and_jacobian(q, dk)
    h = 1e-6
    for i in range(len(dk)):
        step = np.zeros_like(dk)
        step[i] = h
        fd = (laser_screen(rig).spots(q, dk + step, check=False) - laser_screen(rig).spots(q, dk - step, check=False)) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], fd.reshape(len(q), -1), atol=1e-6, rtol=1e-5)


def test_euler_model_loses_a_rotation_at_pitch_90(gimbal):
    """At pitch 90 deg, Euler alpha and theta of the module are one rotation; the local model keeps all three."""
    q = sample_poses(gimbal, 60, np.random.default_rng(0))
    module = ("module.alpha", "module.beta", "module.theta")
    rank = {}
    for model in ("euler", "local"):
        rig = gimbal.with_parameters(gimbal.parameter_set("custom", module, error_model=model))
        rank[model] = analyze(rig, q).rank
    assert rank == {"euler": 2, "local": 3}


@pytest.mark.parametrize("error_model", ["local", "euler"])
def test_written_urdf_and_setup_reproduce_the_actual_origins(gimbal, tmp_path, rng, error_model):
    """The calibrated URDF and setup (xyz/rpy) rebuild every actual origin to 1e-12, at pitch ±90 deg and Ry(pi)."""
    rig = gimbal.with_parameters(gimbal.parameter_set("full", error_model=error_model))
    dk = rng.normal(0, 0.01, len(rig.parameters))
    (tmp_path / "g.urdf").write_text(calibrated_urdf(rig, dk))
    robot = load_robot(tmp_path / "g.urdf")
    actual = rig.actual_placements(dk)
    for origin, M in zip(rig.origins[:-1], actual[:-1]):
        np.testing.assert_allclose(robot.joints[origin.joint].origin, M, atol=1e-12)
    setup = parse_setup_text(calibrated_setup(rig, dk))
    module_M = homogeneous(rpy_matrix(setup.module.rpy), setup.module.xyz)
    np.testing.assert_allclose(module_M, actual[-1], atol=1e-12)
    (tmp_path / "g.toml").write_text(calibrated_setup(rig, dk))
    q = sample_poses(rig, 5, rng, dk_true=dk)
    np.testing.assert_allclose(laser_screen(load_rig(tmp_path / "g.urdf")).spots(q), laser_screen(rig).spots(q, dk), atol=1e-12, rtol=0)


@pytest.mark.parametrize("rpy", [(0.3, np.pi / 2, -0.2), (0.3, -np.pi / 2, -0.2), (0.0, np.pi, 0.0),
                                 (np.pi, 0.0, 0.0), (0.1, 0.2, 0.3)])
def test_matrix_rpy_round_trip(rpy):
    """matrix_rpy inverts rpy_matrix exactly, at pitch ±90 deg and Ry(pi) included."""
    R = rpy_matrix(rpy)
    np.testing.assert_allclose(rpy_matrix(matrix_rpy(R)), R, atol=1e-15)


def test_paper_euler_branch():
    """The paper convention decomposes with |beta| <= 90 deg: Ry(pi) reads alpha = theta = ±pi, beta = 0."""
    from calib.model.transforms import origin_parameters

    values = origin_parameters(homogeneous(rot("y", np.pi), np.zeros(3)))
    assert abs(values[4]) < 1e-12 and abs(abs(values[3]) - np.pi) < 1e-12 and abs(abs(values[5]) - np.pi) < 1e-12
    np.testing.assert_allclose(origin_matrix(values)[:3, :3], rot("y", np.pi), atol=1e-15)
