"""The online EKF of ``calib run`` on tracker data (points kind): it ends at the batch MAP estimate, says so only
when it does, and a held-out RMS far above its prediction gets the advice the figures support."""

from __future__ import annotations

import logging

import numpy as np
import pytest

import calib.runs.fit as run_fit
from calib.estimators.online import OnlineOptions, online_ekf_rows
from calib.measurements.kinds import points
from calib.model.bundled import example_robot_data_dir, robots_dir
from calib.model.rig import load_rig
from calib.model.transforms import xyz_rpy_matrix
from calib.runs.kinds import HELD_OUT_WARNING, KindRunOptions, fit, held_out_warning
from calib.runs.run import calibrate_kind

BAXTER_SETUP = """
[chain]
base = "torso"

[measurement]
kind = "points"
markers = { m1 = "left_hand_link" }
offsets = { m1 = [0.0, 0.0, 0.05] }
sigma = 0.0001

[parameters]
preset = "full"
"""

SIGMA = 1e-4
"""The tracker's noise per coordinate [m] (both setups)."""


def _tracker_data(rig, seed: int, n: int = 45):
    """``n`` poses of a robot with random errors within 10 mm / 1 deg, the tracker 2 m away and turned, the
    marker 5 cm off its nominal offset, Gaussian noise ``SIGMA``."""
    rng = np.random.default_rng(seed)
    lo, hi = rig.sampling_ranges.T
    q = rng.uniform(lo, hi, (n, len(lo)))
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(1))
    tracker = xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0])
    offsets = np.asarray(points.options(rig).offsets) + np.array([[0.03, -0.02, 0.03]])
    return points.simulate(rig, q, dk, tracker, offsets, rng, sigma=SIGMA)


@pytest.fixture(scope="module")
def baxter(tmp_path_factory):
    setup = tmp_path_factory.mktemp("baxter") / "baxter.toml"
    setup.write_text(BAXTER_SETUP)
    return load_rig(example_robot_data_dir() / "baxter_description/urdf/baxter.urdf", setup)


@pytest.fixture(scope="module")
def ur10():
    return load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                    robots_dir() / "ur10_points" / "ur10_points.toml")


def _online(relinearise: bool):
    """``calib.runs.fit``'s online EKF with ``relinearise`` (the library's default is True)."""
    def solve(problem, prior, sigma, passes=1):
        return online_ekf_rows(problem, prior, sigma, OnlineOptions(relinearise=relinearise), passes=passes)
    return solve


FIXED = dict(fixed_sigma=True, prior_scale="setup")
"""The batch MAP estimate with the online EKF's σ and prior: the setup's."""


@pytest.mark.parametrize("robot, seed", [("baxter", 1), ("baxter", 2), ("ur10", 3)])
def test_online_ekf_ends_at_the_batch_map_on_tracker_data(robot, seed, request, monkeypatch):
    """Baxter's left arm and the UR10 with a tracked marker (σ = 0.1 mm, errors 10 mm / 1 deg): the online EKF,
    which relinearises the poses already in, ends within 0.01 σ of LM's MAP estimate (every parameter, in LM's σ;
    measured at most 0.001 σ) and converged. The classical filter, which freezes each pose's linearisation (the
    online EKF before it relinearised), ends more than 1 σ away (measured 2.6-460 σ) and now says it did not
    converge."""
    rig = request.getfixturevalue(robot)
    data = _tracker_data(rig, seed)
    lm = fit(rig, data, KindRunOptions(**FIXED)).result
    sigma = np.sqrt(np.diag(lm.covariance))
    online = fit(rig, data, KindRunOptions(method="online-ekf", **FIXED)).result
    assert online.method == "online-ekf" and online.converged
    assert np.max(np.abs(online.estimate - lm.estimate) / sigma) < 0.01
    assert online.extra["history"].shape[0] == len(data)
    monkeypatch.setattr(run_fit, "online_ekf_rows", _online(False))
    frozen = fit(rig, data, KindRunOptions(method="online-ekf", **FIXED)).result
    assert np.max(np.abs(frozen.estimate - lm.estimate) / sigma) > 1.0
    assert not frozen.converged and "not converged" in frozen.message
    # the decrement it reports bounds the distance to the MAP estimate it would reach, to first order
    assert frozen.extra["map_decrement"] > 1.0


def test_the_online_estimate_after_each_pose_is_the_map_of_the_poses_so_far(ur10):
    """The estimate after pose k is the MAP estimate of the first k poses: the online estimate at pose 30 equals
    LM's on those 30 poses (its nuisance start, the tracker registered to every pose, aside: 0.01 σ)."""
    data = _tracker_data(ur10, 4)
    online = fit(ur10, data, KindRunOptions(method="online-ekf", **FIXED)).result
    first = data.subset(np.arange(30))
    lm = fit(ur10, first, KindRunOptions(**FIXED)).result
    at_30 = online.extra["history"][29]
    sigma = np.sqrt(np.diag(lm.covariance))
    p = len(lm.dk)
    assert np.max(np.abs(at_30[:p] - lm.dk) / sigma[:p]) < 0.05


def _figures(rms: float, predicted: float | None = 0.2, own: float = 0.16):
    return {"rms_mm": rms, "predicted_rms_mm": predicted}, {"rms_mm": own}


def test_held_out_warning_advice():
    """Below the threshold no warning; a fit that does not fit its own poses is named as such (not another robot);
    a held-out part of the same file points at the model; another file may be another robot."""
    held, own = _figures(0.25)
    assert held_out_warning("t.csv", held, own, True, True, SIGMA) is None
    held, own = _figures(0.2 * HELD_OUT_WARNING * 1.01)
    assert held_out_warning("t.csv", held, own, True, True, SIGMA) is not None
    assert held_out_warning("t.csv", *_figures(5.0, None), True, True, SIGMA) is None
    text = held_out_warning("train.csv", *_figures(2.31, 0.21, 1.99), True, True, SIGMA)
    assert "does not fit its own poses" in text and "another robot" not in text and "--test-fraction" not in text
    assert "1.99 mm" in text and "0.1 mm" in text
    text = held_out_warning("train.csv", *_figures(2.31, 0.21, 1.99), True, False, SIGMA)
    assert "did not converge" in text
    text = held_out_warning("train.csv", *_figures(2.31, 0.21), True, True, SIGMA)
    assert "model misses errors" in text and "another robot" not in text and "--test-fraction" not in text
    text = held_out_warning("other.csv", *_figures(2.31, 0.21), False, True, SIGMA)
    assert text.startswith("other.csv:") and "another robot" in text and "--test-fraction" in text


def test_a_run_whose_fit_misses_its_poses_is_not_told_to_use_test_fraction(baxter, monkeypatch, caplog):
    """The trial's case: a test fraction of one file and an online EKF that stops far from the minimum (the
    classical filter, forced here). The run says it did not converge, and the held-out warning names the fit,
    not another robot."""
    data = _tracker_data(baxter, 1, 60)
    monkeypatch.setattr(run_fit, "online_ekf_rows", _online(False))
    logging.getLogger("calib").propagate = True
    with caplog.at_level(logging.WARNING, logger="calib"):
        run = calibrate_kind(baxter, data, KindRunOptions(method="online-ekf", test_fraction=0.25, seed=3))
    assert not run.converged
    text = " ".join(r.getMessage() for r in caplog.records if "Cramér-Rao prediction" in r.getMessage())
    assert "does not fit its own poses" in text and "did not converge" in text and "another robot" not in text
