"""Every estimator on the measurement kinds with nuisance parameters: Gauss-Newton, the batch EKF and the online
EKF reach the damped least squares' MAP estimate over ``[dk; nuisance]`` on noise-free data (sockets on the
MUKCa Panda, simulated; points on the UR10 from example-robot-data)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from socket_helpers import simulated_sockets

from calib.errors import InputError
from calib.measurements.kinds import points
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir, robots_dir
from calib.model.rig import load_rig
from calib.model.transforms import xyz_rpy_matrix
from calib.runs.kinds import KindRunOptions, fit

METHODS = ("lse", "ekf", "online-ekf")


@pytest.fixture(scope="module")
def socket_data():
    logging.disable(logging.WARNING)  # the shipped URDF references meshes that are not shipped
    folder = mukca_panda_dir()
    rig = load_rig(folder / "mukca_panda.urdf", folder / "mukca_panda.toml")
    yield rig, simulated_sockets(rig, np.random.default_rng(0))[2]
    logging.disable(logging.NOTSET)


@pytest.fixture(scope="module")
def point_data():
    rig = load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                   robots_dir() / "ur10_points" / "ur10_points.toml")
    rng = np.random.default_rng(5)
    lo, hi = rig.sampling_ranges.T
    q = rng.uniform(lo, hi, (60, len(lo)))
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(1))
    tracker = xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0])
    return rig, points.simulate(rig, q, dk, tracker, np.array([[0.03, -0.02, 0.08]]), rng)


def _relative_gaps(rig, data, selection: str, sigma: float) -> dict[str, float]:
    # the setup's prior as given: the online EKF cannot choose its scale from the data (it never revisits a pose)
    options = dict(selection=selection, sigma=sigma, online_passes=50, prior_scale="setup")
    reference = fit(rig, data, KindRunOptions(**options))
    assert reference.converged
    x = reference.result.estimate
    gaps = {}
    for method in METHODS:
        cal = fit(rig, data, KindRunOptions(method=method, **options))
        assert cal.result.method == method and cal.converged
        gaps[method] = float(np.linalg.norm(cal.result.estimate - x) / np.linalg.norm(x))
    print(gaps)
    return gaps


def test_sockets_every_estimator_reaches_lm(socket_data):
    """Sockets, every non-gauge candidate with the physical prior, σ fixed at the setup's 0.2 mm."""
    rig, data = socket_data
    gaps = _relative_gaps(rig, data, "all", 2e-4)
    assert max(gaps.values()) < 1e-6


def test_points_every_estimator_reaches_lm(point_data):
    """Points on the UR10, the base set (its marginal prior), σ fixed at the setup's 0.1 mm."""
    rig, data = point_data
    gaps = _relative_gaps(rig, data, "base", 1e-4)
    assert max(gaps.values()) < 1e-6


def test_one_online_pass_is_the_map_estimate(point_data):
    """One pass of the online EKF, which relinearises the poses already in at every update, is the batch MAP
    estimate (the same prior and σ; its nuisance prior aside, 1e-5 relative) and says so; the later passes have
    nothing left to do."""
    rig, data = point_data
    options = dict(selection="base", sigma=1e-4, prior_scale="setup")
    x = fit(rig, data, KindRunOptions(**options)).result.estimate
    one = fit(rig, data, KindRunOptions(method="online-ekf", **options)).result
    assert one.extra["passes"] == 1 and one.converged and one.extra["map_decrement"] < 1e-3
    assert np.linalg.norm(one.estimate - x) < 1e-5 * np.linalg.norm(x)


def test_robust_loss_needs_lm():
    with pytest.raises(InputError, match="goes with method 'lm'"):
        KindRunOptions(method="ekf", loss="soft_l1")


def test_cli_method_and_test_fraction_on_sockets(tmp_path):
    """`calib run --method lse --test-fraction 0.2` on MUKCa's sockets: Gauss-Newton over [dk; centres], whole
    placements held out (seeded), σ from the residuals; `--fixed-sigma` keeps the setup's."""
    import json

    from typer.testing import CliRunner

    from calib.cli import app
    from calib.measurements.mukca import read_mukca

    folder = mukca_panda_dir()
    runner = CliRunner()
    csv = tmp_path / "mukca.csv"
    assert runner.invoke(app, ["import", "mukca", str(folder / "panda_3"), "--out", str(csv)]).exit_code == 0
    rig_args = ["--urdf", str(folder / "mukca_panda.urdf"), "--setup", str(folder / "mukca_panda.toml")]
    r = runner.invoke(app, ["run", *rig_args, "--measurements", str(csv), "--method", "lse", "--test-fraction", "0.2",
                            "--out", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    d = json.loads((tmp_path / "out" / "results.json").read_text())
    assert d["method"] == "lse" and next(iter(d["sets"].values()))["sigma"]["source"] == "evidence"
    held = {row["placement"] for row in next(iter(d["sets"].values()))["placements"]["testing"]}
    trained = {row["placement"] for row in next(iter(d["sets"].values()))["placements"]["calibration"]}
    assert len(held) == 1 and not held & trained and held | trained == set(read_mukca(folder / "panda_3").placements)
    r = runner.invoke(app, ["run", *rig_args, "--measurements", str(csv), "--fixed-sigma", "--out", str(tmp_path / "f")])
    assert r.exit_code == 0, r.output
    d = json.loads((tmp_path / "f" / "results.json").read_text())
    assert next(iter(d["sets"].values()))["sigma"] == {**next(iter(d["sets"].values()))["sigma"], "value_m": 2e-4, "source": "setup"}
    r = runner.invoke(app, ["run", *rig_args, "--measurements", str(csv), "--test", str(csv), "--test-fraction", "0.2",
                            "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "not both" in r.output

