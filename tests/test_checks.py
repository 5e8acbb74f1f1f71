"""Checks before estimation: the screen is reachable, the data determine the parameters."""

from __future__ import annotations

import numpy as np
import pytest

from calib.analysis.identifiability import analyze, check_identifiable, min_poses
from calib.errors import IdentifiabilityError
from calib.measurements.dataset import MeasurementSet
from calib.measurements.kinds.laser_screen import check_reachable, laser_screen
from calib.measurements.simulation import sample_poses


def poses(rig, q: np.ndarray) -> MeasurementSet:
    return MeasurementSet(rig.joint_names, rig.frame_names, q, laser_screen(rig).spots(q, check=False))


def test_min_poses_is_p_over_2L(mybot):
    """MyBot's 34 parameters and 3 beams need ceil(34 / 6) = 6 poses."""
    assert min_poses(mybot) == 6


def test_reachable_fraction_is_repeatable(mybot):
    """MyBot's screen is reachable; the fraction of fully measurable poses is seeded."""
    fraction = check_reachable(laser_screen(mybot))
    assert 0.02 < fraction < 0.3 and check_reachable(laser_screen(mybot)) == fraction


def test_twenty_varied_poses_identify_the_paper_model(mybot, rng):
    """Twenty random measurable poses identify the paper's 34 parameters; six, the bare minimum, do not at 2 mm noise."""
    report = check_identifiable(mybot, poses(mybot, sample_poses(mybot, 20, rng)))
    assert report.identifiable and report.rank == 34 and np.isfinite(report.condition_number)
    with pytest.raises(IdentifiabilityError) as e:
        check_identifiable(mybot, poses(mybot, sample_poses(mybot, 6, rng)))
    assert "exceeds 10x its prior scale" in e.value.format()


def test_alike_poses_are_not_structural(mybot, rng):
    """Poses that move one joint only are rank deficient, and more varied poses would fix it (structural False)."""
    q = np.tile(sample_poses(mybot, 1, rng), (20, 1))
    q[:, 0] += np.linspace(-0.05, 0.05, 20)
    with pytest.raises(IdentifiabilityError) as e:
        check_identifiable(mybot, poses(mybot, q))
    assert "too alike" in e.value.format() and len(e.value.unidentifiable) > 0


def test_removing_the_named_parameters_restores_full_rank(mybot, rng):
    """For the redundant 'full' preset, the parameters named unidentifiable are exactly those to drop."""
    full = mybot.with_parameters(mybot.parameter_set("full"))
    data = poses(full, sample_poses(full, 20, rng))
    with pytest.raises(IdentifiabilityError) as e:
        check_identifiable(full, data)
    dropped = e.value.unidentifiable
    assert len(dropped) == len(full.parameters) - 34
    kept = tuple(n for n in full.parameters.names if n not in dropped)
    reduced = full.with_parameters(full.parameter_set("custom", kept, error_model=full.parameters.error_model))
    assert check_identifiable(reduced, data).rank == len(kept)


def test_no_poses(mybot):
    """An empty data set is refused with the minimum number of poses."""
    empty = MeasurementSet(mybot.joint_names, mybot.frame_names, np.zeros((0, 7)), np.zeros((0, 3, 2)))
    with pytest.raises(IdentifiabilityError) as e:
        check_identifiable(mybot, empty)
    assert e.value.min_poses == 6 and "0 poses give 0 equations" in e.value.format()


def test_panda_paper_preset_has_two_redundant_parameters(rng):
    """On the Panda, the 'paper' rule holds two redundant parameters, named with partners; the shipped setup drops them."""
    from pathlib import Path

    from calib.model.bundled import example_robot_data_dir
    from calib.model.rig import load_rig

    setup = Path(__file__).resolve().parent.parent / "robots" / "panda" / "panda.toml"
    shipped = load_rig(example_robot_data_dir() / "panda_description/urdf/panda.urdf", setup)
    assert check_reachable(laser_screen(shipped)) > 0.01
    panda = shipped.with_parameters(shipped.parameter_set("paper"))
    data = poses(panda, sample_poses(panda, 30, rng))
    report = analyze(panda, data.q)
    # joint 2's origin translates along joint 1's axis, and the module's yaw adds to joint 7's angle
    assert report.redundant == ("panda_joint2.z", "module.theta")
    assert report.partners == {"panda_joint2.z": ("panda_joint1.z",), "module.theta": ("panda_joint7.theta",)}
    with pytest.raises(IdentifiabilityError) as e:
        check_identifiable(panda, data)
    text = e.value.format()
    assert "More poses will not help" in text and 'preset = "auto"' in text and "--base-setup FILE" in text
    assert "panda_joint2.z: moves the spots like panda_joint1.z" in text
    kept = tuple(n for n in panda.parameters.names if n not in report.redundant)
    assert kept == shipped.parameters.names
    assert check_identifiable(shipped, data).rank == 32
