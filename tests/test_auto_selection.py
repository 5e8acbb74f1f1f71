"""preset = "auto": the base set of the full gimbal-free model, chosen on the rig's poses, estimated as such."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.analysis.auto_selection import load_calibration_rig, resolve_parameters, select_base
from calib.analysis.identifiability import analyze, check_identifiable
from calib.errors import IdentifiabilityError
from calib.estimators import calibrate
from calib.measurements.dataset import MeasurementSet
from calib.measurements.kinds.laser_screen import laser_screen
from calib.measurements.simulation import sample_poses, simulate
from calib.model.bundled import example_robot_data_dir, mybot_urdf
from calib.model.noise import NoiseModel
from calib.model.rig import load_rig
from calib.model.setup_file import parse_setup_text

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"


def with_preset(path: Path, preset: str) -> str:
    """The setup file's text with its [parameters] section replaced by ``preset``."""
    text = path.read_text()
    head, _, rest = text.partition("[parameters]")
    tail = rest[rest.index("\n["):] if "\n[" in rest else ""
    return head + f'[parameters]\npreset = "{preset}"\n' + tail


def held_out_error(rig, dk, truth_rig, dk_true, q) -> float:
    """Mean distance [m] between the calibrated model's spots and the true spots at poses q."""
    return float(np.mean(np.linalg.norm(laser_screen(rig).spots(q, dk, check=False) - laser_screen(truth_rig).spots(q, dk_true, check=False),
                                        axis=-1)))


def test_mybot_auto_finds_34(mybot):
    """On MyBot, auto keeps 34 of the 48 local parameters: 4R + 2P + 6 for its seven revolute joints."""
    setup = parse_setup_text(with_preset(mybot.setup.path, "auto"), mybot.setup.path)
    rig, selection = resolve_parameters(load_rig(mybot_urdf(), setup))
    assert rig.parameters.error_model == "local" and len(rig.parameters) == 34 and selection.n_full == 48
    assert len(selection.dropped) == 14 and all(like for _, like in selection.dropped)
    assert analyze(rig, sample_poses(rig, 40, np.random.default_rng(9))).identifiable


def test_embedded_mybot_keeps_paper():
    """Without a [parameters] section MyBot stays on the paper's 34 (no auto selection is made)."""
    rig, selection = load_calibration_rig(mybot_urdf())
    assert selection is None and rig.preset == "paper" and rig.parameters[33].paper_index == 34


def test_module_at_pitch_90_loses_nothing():
    """Module at pitch exactly 90 deg: auto keeps 4R + 6 = 22 with full rank; the paper preset is refused by name."""
    rig, selection = load_calibration_rig(DATA / "gimbal.urdf", DATA / "gimbal.toml")
    assert len(rig.parameters) == 22
    assert {"module.beta", "module.theta"} <= set(rig.parameters.names)
    q = sample_poses(rig, 40, np.random.default_rng(3))
    assert analyze(rig, q).rank == 22
    paper = rig.with_parameters(rig.parameter_set("paper"))
    data = MeasurementSet(rig.joint_names, rig.frame_names, q, laser_screen(paper).spots(q, check=False))
    with pytest.raises(IdentifiabilityError) as e:
        check_identifiable(paper, data)
    text = e.value.format()
    assert "module.theta: moves the spots like module.alpha" in text and 'preset = "auto"' in text


def test_selection_is_repeatable():
    """Two resolutions of the same setup pick the same set (seeded pool)."""
    rig = load_rig(DATA / "gimbal.urdf", DATA / "gimbal.toml")
    assert select_base(rig).base == select_base(rig).base


def _panda_errors(truth_kind: str, rng) -> dict[str, float]:
    """Held-out model error [m] of auto and of the shipped 32 on one simulated Panda data set."""
    urdf = example_robot_data_dir() / "panda_description/urdf/panda.urdf"
    setup_path = ROOT / "robots" / "panda" / "panda.toml"
    shipped = load_rig(urdf, setup_path)
    auto, _ = resolve_parameters(load_rig(urdf, parse_setup_text(with_preset(setup_path, "auto"), setup_path)))
    assert len(auto.parameters) == 34 and len(shipped.parameters) == 32
    truth = shipped if truth_kind == "shipped" else auto.with_parameters(auto.parameter_set("full"))
    dk_true = rng.uniform(-1, 1, len(truth.parameters)) * truth.parameters.scale(0.005, np.deg2rad(0.5))
    sim = simulate(truth, 80, rng, errors=dk_true, noise=NoiseModel("gauss", 0.0005))
    q_test = sample_poses(truth, 40, rng, dk_true=dk_true)
    errors = {}
    for name, rig in (("auto", auto), ("shipped", shipped)):
        result = calibrate(rig, sim.measurements, "lm")
        assert result.converged
        errors[name] = held_out_error(rig, result.estimate, truth, dk_true, q_test)
    return errors


def test_panda_auto_matches_the_hand_picked_32(rng):
    """Errors within the shipped 32's own model: auto (34, local) reaches the same held-out accuracy."""
    errors = _panda_errors("shipped", rng)
    assert errors["auto"] < 1.3 * errors["shipped"] and errors["shipped"] < 1.3 * errors["auto"], errors


def test_panda_auto_sees_what_the_hand_picked_32_misses(rng):
    """Errors on all 54 origin parameters: the 32 miss two identifiable directions, auto does not."""
    errors = _panda_errors("full", rng)
    assert errors["auto"] < 0.25e-3 < errors["shipped"], errors


def test_mybot_auto_matches_paper_on_the_same_data(mybot, rng):
    """On MyBot, auto and the paper preset reach the same held-out accuracy on one seed (scripts/auto_vs_paper.py: 10)."""
    setup = parse_setup_text(with_preset(mybot.setup.path, "auto"), mybot.setup.path)
    auto, _ = resolve_parameters(load_rig(mybot_urdf(), setup))
    truth = auto.with_parameters(auto.parameter_set("full"))
    dk_true = rng.uniform(-1, 1, 48) * truth.parameters.scale(0.005, np.deg2rad(0.5))
    sim = simulate(truth, 80, rng, errors=dk_true, noise=NoiseModel("uniform", 0.002))
    q_test = sample_poses(truth, 40, rng, dk_true=dk_true)
    errors = {}
    for name, rig in (("auto", auto), ("paper", mybot)):
        result = calibrate(rig, sim.measurements, "lm")
        errors[name] = held_out_error(rig, result.estimate, truth, dk_true, q_test)
    assert errors["auto"] < 1.3 * errors["paper"] and errors["paper"] < 1.3 * errors["auto"], errors
