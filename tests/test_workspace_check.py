"""The check of a calibration away from its data (calib.analysis.workspace_check): its predicted error is the
Monte Carlo error over the joint ranges; it passes the lengths a known table and wall see and fails TIAGo's full
model on its 37 real postures."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from calib.analysis.gauge import gauge_names
from calib.analysis.workspace_check import NOT_DETERMINED, rigid_basis, workspace_check
from calib.measurements.simulated import simulate_data
from calib.model.bundled import example_robot_data_dir, robots_dir
from calib.model.rig import load_rig
from calib.runs.kinds import KindRunOptions, fit
from plane_helpers import KNOWN_TABLE_AND_WALL, TABLE_AND_WALL, z1_table_touches

Z1 = example_robot_data_dir() / "z1_description/urdf/z1.urdf"
Z1_TABLE = ('[measurement]\nkind = "plane"\npoint_link = "gripperStator"\noffset = [0.05, 0.0, 0.0]\nsigma = 0.0001\n'
            'planes = { table = { normal = [0, 0, 1], d = 0.030 } }\n')
LENGTHS = ('[parameters]\npreset = "custom"\nestimate = ["joint2.z", "joint3.x", "joint4.x", "joint4.z", "joint5.x", '
           '"joint2.beta", "joint3.beta"]\n')


def _rigid_rms(a: np.ndarray, b: np.ndarray) -> float:
    """RMS distance [m] of points (m, 3) once the (linearised) rigid motion between them is removed."""
    Q = rigid_basis(a)
    d = (a - b).reshape(-1)
    d = d - Q @ (Q.T @ d)
    return float(np.sqrt(np.sum(d**2) / len(a)))


def test_predicted_error_is_the_monte_carlo_error(tmp_path):
    """UR10 tracker, 12 poses at 0.3 mm, true errors drawn from the prior itself (2 mm / 0.2 deg, as given):
    over 30 draws the mean squared error of the calibrated tool frame against the true one, over the check's
    200 poses with one rigid motion removed, is the mean squared prediction (measured: ratio 1.01)."""
    text = (robots_dir() / "ur10_points" / "ur10_points.toml").read_text().replace("sigma = 0.0001", "sigma = 0.0003")
    setup = tmp_path / "ur10.toml"
    setup.write_text(text + '\n[prior]\nlength_sigma = 0.002\nangle_sigma_deg = 0.2\nscale = "setup"\n')
    rig = load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf", setup)
    gauge = [i for i, name in enumerate(rig.parameters.names) if name in set(gauge_names(rig))]
    scale = rig.parameters.scale(0.002, np.deg2rad(0.2))
    lo, hi = rig.sampling_ranges.T
    q = np.random.default_rng(0).uniform(lo, hi, (200, len(lo)))  # the check's own poses (seed 0)
    rng = np.random.default_rng(1)
    actual, predicted = [], []
    for _ in range(30):
        dk = rng.normal(size=len(rig.parameters)) * scale
        dk[gauge] = 0.0
        cal = fit(rig, simulate_data(rig, 12, rng, errors=dk).one.data, KindRunOptions(fixed_sigma=True))
        p = len(cal.rig.parameters)
        check = workspace_check(cal.rig, cal.result.dk, cal.result.covariance[:p, :p])
        a = cal.rig.model.tool_placements(q, cal.result.dk)[..., :3, 3].reshape(-1, 3)
        b = rig.model.tool_placements(q, dk)[..., :3, 3].reshape(-1, 3)
        actual.append(_rigid_rms(a, b) ** 2)
        predicted.append(check.predicted ** 2)
    ratio = np.mean(actual) / np.mean(predicted)
    assert 0.8 < ratio < 1.25, ratio


def test_table_and_wall_lengths_are_determined(tmp_path):
    """The Z1 on a known table and wall, 60 touches at 0.1 mm, its seven lengths and offsets 2 mm / 0.2 deg off
    (scripts/z1_table_study.py, seed 0): the calibrated tool point is 0.09 mm from the truth where the nominal one
    is 2.8 mm, and the check passes (0.09 mm predicted for a 2.58 mm correction)."""
    logging.disable(logging.WARNING)
    try:
        setup = tmp_path / "z1.toml"
        setup.write_text(Z1_TABLE.replace("planes = { table = { normal = [0, 0, 1], d = 0.030 } }\n",
                                          KNOWN_TABLE_AND_WALL) + LENGTHS)
        rig = load_rig(Z1, setup)
        _, data = z1_table_touches(rig, planes=TABLE_AND_WALL)
        cal = fit(rig, data)
    finally:
        logging.disable(logging.NOTSET)
    p = len(cal.rig.parameters)
    check = workspace_check(cal.rig, cal.result.dk, cal.result.covariance[:p, :p])
    assert check.determined and check.ratio < NOT_DETERMINED and "not established" not in check.sentence()


def test_tiago_full_model_is_not_determined():
    """TIAGo's mocap marker, 37 real postures, the full model (tests/data/figaroh_tiago): the check fails (about
    11 mm correction, 12.8 mm predicted), as the cross-validation does on the postures themselves (docs/real-data.md:
    3.52 mm held out against the registration-only 3.37 mm)."""
    from calib.measurements.kinds import read_data

    folder = Path(__file__).parent / "data" / "figaroh_tiago"
    logging.disable(logging.WARNING)
    try:
        rig = load_rig(folder / "tiago_48_schunk.urdf", folder / "tiago.toml")
        cal = fit(rig, read_data(folder / "tiago_train_bl.csv", rig))
    finally:
        logging.disable(logging.NOTSET)
    p = len(cal.rig.parameters)
    check = workspace_check(cal.rig, cal.result.dk, cal.result.covariance[:p, :p])
    assert not check.determined and check.as_dict()["determined"] is False
    assert "not established" in check.sentence()


def test_no_correction_and_unknown_covariance(tmp_path):
    """The nominal estimate corrects nothing: any predicted error fails the check; a covariance that is not finite
    gives no prediction (NaN), and the check does not claim a failure it cannot measure."""
    rig = load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                   robots_dir() / "ur10_points" / "ur10_points.toml")
    p = len(rig.parameters)
    check = workspace_check(rig, np.zeros(p), 1e-8 * np.eye(p), poses=20)
    assert check.correction == 0.0 and check.predicted > 0 and not check.determined
    unknown = workspace_check(rig, np.full(p, 1e-3), np.full((p, p), np.nan), poses=20)
    assert np.isnan(unknown.predicted) and unknown.correction > 0 and unknown.determined
