"""The points kind on the UR10 from example-robot-data: Jacobian, rank 27, exact noise-free recovery, Cramér–Rao."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from fd import assert_jacobian_matches_fd

from calib.analysis.gauge import select_base, without_gauge
from calib.errors import InputError, MeasurementFileError
from calib.estimators import calibrate
from calib.estimators.problem import Problem
from calib.measurements.kinds import points, read_data
from calib.model.bundled import example_robot_data_dir, robots_dir
from calib.model.rig import load_rig
from calib.model.transforms import xyz_rpy_matrix

TRACKER = xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0])
OFFSET = np.array([[0.03, -0.02, 0.08]])


@pytest.fixture(scope="module")
def rig():
    return load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                    robots_dir() / "ur10_points" / "ur10_points.toml")


def _sim(rig, seed: int, n: int = 200, scale: tuple[float, float] = (0.01, np.deg2rad(1)), sigma: float = 0.0):
    rng = np.random.default_rng(seed)
    lo, hi = rig.sampling_ranges.T
    q = rng.uniform(lo, hi, (n, len(lo)))
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(*scale)
    truth = points.simulate(rig, q, dk, TRACKER, OFFSET, rng)
    noisy = points.simulate(rig, q, dk, TRACKER, OFFSET, rng, sigma=sigma) if sigma else truth
    return dk, truth, noisy


def _held_out(rig, train, result, test) -> np.ndarray:
    """(n_test, 1, 3) predicted minus given positions in the tracker frame, nuisance from the calibration."""
    R0 = points.PointObservation(rig, train).R0
    obs = points.PointObservation(rig, test, R0=R0)
    return obs.predicted(result.dk, result.nuisance_estimate) - test.points


def test_jacobian_matches_finite_differences(rig):
    """J over [dk; tracker pose; marker offset] matches central differences to 1e-6 (relative)."""
    rng = np.random.default_rng(1)
    dk, data, _ = _sim(rig, 1, n=12)
    obs = points.observe(rig, data)
    x = np.concatenate([dk, obs.nuisance.initial + rng.normal(0, 1e-2, len(obs.nuisance))])
    p = len(dk)
    assert_jacobian_matches_fd(obs, x, p)


def test_rank_27(rig):
    """Rank 27 where the data are fitted: 18 robot combinations + 6 tracker + 3 marker, gauge fixed or not.

    At the nominal point the UR10's parallel axes are exactly parallel and three robot directions vanish
    (the non-gauge robot rank is 15 there), while the three base rotations are first-order visible through
    the centimetre residuals (σ/σmax > 1e-3): the rank at the nominal point counts 27 too, but not the same 27.
    """
    dk, data, _ = _sim(rig, 2)
    selection = select_base(rig, data)
    assert selection.total_rank == 27 and selection.rank == 15
    assert all(selection.gauge_sigma_ratio[f"{j}.{a}"] < 1e-12 for j in ("world_joint", "shoulder_pan_joint")
               for a in "xyz")
    assert all(1e-3 < selection.gauge_sigma_ratio[f"shoulder_pan_joint.{a}"] for a in ("alpha", "beta", "theta"))
    for candidates in (rig, without_gauge(rig)):
        problem = Problem(candidates, data)
        d = np.array([dk[rig.parameters.index(n)] for n in candidates.parameters.names])
        _, J = problem.evaluate(np.concatenate([d, points.observe(candidates, data).fit_nuisance(d)]))
        s = np.linalg.svd(J * problem.scale(0.01, np.deg2rad(1)), compute_uv=False)
        assert int(np.sum(s > 1e-8 * s[0])) == 27


def test_noise_free_recovery_is_exact(rig):
    """Noise-free, random errors on every origin: held-out positions to 1e-9 m with every non-gauge candidate.

    A base set of the Rx·Ry·Rz convention is only first-order exact for the UR10's y-axis joints: it leaves
    a residual above 0.05 mm, FIGAROH's failure mode on this problem.
    """
    _, data, _ = _sim(rig, 3)
    train, test = data.subset(np.arange(150)), data.subset(np.arange(150, 200))
    full = without_gauge(rig)
    result = calibrate(full, train, "lm")
    assert np.abs(result.residuals).max() < 1e-9
    assert np.abs(_held_out(full, train, result, test)).max() < 1e-9
    base = select_base(rig, train).rig
    base_result = calibrate(base, train, "lm")
    assert np.abs(_held_out(base, train, base_result, test)).max() > 5e-5


def test_noisy_held_out_error_matches_cramer_rao(rig):
    """0.1 mm noise: the held-out position error is within 1.2x of the Cramér–Rao prediction (10 seeds)."""
    sigma, errors, predicted = 1e-4, [], []
    full = without_gauge(rig)
    for seed in range(10):
        _, truth, noisy = _sim(rig, 10 + seed, sigma=sigma)
        train, test = noisy.subset(np.arange(150)), truth.subset(np.arange(150, 200))
        result = calibrate(full, train, "lm", sigma=sigma)
        errors.append(_held_out(full, train, result, test))
        R0 = points.PointObservation(full, train).R0
        obs = points.PointObservation(full, test, R0=R0)
        M = obs.root_M_tracker(result.nuisance_estimate)
        _, J_train = Problem(full, train).evaluate(result.estimate)
        _, J_test = obs.evaluate(result.dk, result.nuisance_estimate)
        G = (J_test.reshape(len(test), 3, -1).transpose(0, 2, 1) @ M[:3, :3]).transpose(0, 2, 1)  # d m / d x
        C = sigma**2 * np.linalg.pinv(J_train.T @ J_train, rcond=1e-12, hermitian=True)
        predicted.append(np.einsum("nij,jk,nik->n", G, C, G))
    rms = np.sqrt(np.mean(np.sum(np.concatenate(errors) ** 2, axis=-1)))
    expected = np.sqrt(np.mean(np.concatenate(predicted)))
    print(f"held-out RMS {rms * 1e3:.4f} mm, Cramér–Rao {expected * 1e3:.4f} mm, ratio {rms / expected:.3f}")
    assert 1 / 1.2 < rms / expected < 1.2, (rms, expected)


def test_bad_points_file(tmp_path, rig):
    """A missing marker column names the file and the header line."""
    path = tmp_path / "p.csv"
    path.write_text(",".join([*rig.joint_names, "m1_x", "m1_y"]) + "\n" + ",".join(["0"] * 8) + "\n")
    with pytest.raises(MeasurementFileError) as err:
        read_data(path, rig)
    assert err.value.line == 1 and "m1_z" in str(err.value)


def test_bad_points_setup(tmp_path):
    """An offset for a marker that does not exist names its key."""
    text = (robots_dir() / "ur10_points" / "ur10_points.toml").read_text().replace("offsets = { m1", "offsets = { m2")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        points.options(load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf", path))
    assert err.value.key == "measurement.offsets.m2"


def test_column_in_the_wrong_case_suggests_itself(tmp_path, rig):
    """A header column 'm1_X' is answered "Did you mean 'm1_x'?" (the same name in another case), not 'm1_z'."""
    path = tmp_path / "p.csv"
    path.write_text(",".join([*rig.joint_names, "m1_X", "m1_y", "m1_z"]) + "\n" + ",".join(["0"] * 9) + "\n")
    with pytest.raises(MeasurementFileError) as err:
        read_data(path, rig)
    assert "unknown column 'm1_X'. Did you mean 'm1_x'?" in str(err.value)
