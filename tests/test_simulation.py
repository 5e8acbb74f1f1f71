"""Pose sampling and simulation: seeded, measurable, with the paper's errors and noise."""

from __future__ import annotations

import numpy as np

from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.noise import NoiseModel, parse_noise
from calib.measurements.simulation import make_errors, sample_poses, simulate


def test_sampling_reproducible(mybot):
    """The same seed gives the same poses; another seed gives others."""
    a = sample_poses(mybot, 30, np.random.default_rng(7))
    b = sample_poses(mybot, 30, np.random.default_rng(7))
    c = sample_poses(mybot, 30, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_sampled_poses_measurable_for_nominal_and_actual(mybot):
    """Every sampled pose is measurable for the nominal and for the actual robot, within the joint ranges."""
    dk = mybot.parameters.paper_errors()
    q = sample_poses(mybot, 100, np.random.default_rng(1), dk_true=dk)
    assert laser_screen(mybot).measurable(q).all() and laser_screen(mybot).measurable(q, dk).all()
    lo, hi = mybot.sampling_ranges.T
    assert np.all((q >= lo) & (q <= hi))


def test_paper_errors_and_noise(mybot):
    """Paper errors are 10 mm / 1 deg; uniform noise stays within ±2 mm with std 2/sqrt(3) mm."""
    dk = make_errors(mybot, "paper")
    assert np.allclose(dk[mybot.parameters.is_length], 0.01)
    assert np.allclose(dk[~mybot.parameters.is_length], np.deg2rad(1))
    sim = simulate(mybot, 150, np.random.default_rng(2), errors="paper", noise=NoiseModel("uniform", 0.002))
    n = sim.measurements.spots - sim.true_spots
    assert np.abs(n).max() <= 0.002 and abs(n.std() - 0.002 / np.sqrt(3)) < 1e-4
    np.testing.assert_allclose(sim.true_spots, laser_screen(mybot).spots(sim.measurements.q, dk), atol=0)


def test_random_errors_bounded(mybot):
    """Random errors are seeded and within ±10 mm / ±1 deg."""
    a = make_errors(mybot, "random", np.random.default_rng(4))
    assert np.all(np.abs(a) <= mybot.parameters.scale(0.01, np.deg2rad(1)))
    np.testing.assert_array_equal(a, make_errors(mybot, "random", np.random.default_rng(4)))


def test_parse_noise():
    """The CLI noise spelling: 0, uniform:H, gauss:S; millimetres are refused."""
    assert parse_noise("0").kind == "none"
    assert parse_noise("uniform:0.002").sigma == 0.002 / np.sqrt(3)
    assert parse_noise("gauss:0.001").sigma == 0.001
    for bad in ("uniform:2", "laplace:0.1", "gauss:-1"):
        try:
            parse_noise(bad)
        except ValueError:
            continue
        raise AssertionError(bad)
