"""Continuous and prismatic joints on the chain work end to end; mimic, floating
and planar joints are refused by name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calib.analysis.identifiability import analyze, check_identifiable
from calib.errors import IdentifiabilityError, UrdfError
from calib.estimators import calibrate
from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.noise import NoiseModel
from calib.model.rig import load_rig
from calib.measurements.simulation import sample_poses, simulate

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="module")
def kinds():
    """A revolute, a prismatic (unaligned axis) and a continuous joint, then the laser module."""
    return load_rig(DATA / "three_kinds.urdf")


def test_joint_kinds_read(kinds):
    """The continuous joint is a revolute one without limits; the prismatic axis is normalised."""
    by_name = {j.name: j for j in kinds.joints}
    assert [j.type for j in kinds.joints] == ["revolute", "prismatic", "revolute"]
    assert by_name["pitch"].continuous and by_name["pitch"].lower == -np.inf
    np.testing.assert_allclose(by_name["lift"].axis, [0.0, 0.6, 0.8])
    np.testing.assert_allclose(kinds.sampling_ranges[2], [-0.4, 0.4])  # from [sampling.ranges]


def test_prismatic_moves_spots_along_its_axis(kinds):
    """Sliding the prismatic joint by s moves every laser origin by s along its axis."""
    q = np.zeros((2, 3))
    q[1, 1] = 0.1
    p, _ = laser_screen(kinds).beams(q)
    np.testing.assert_allclose(p[1] - p[0], np.tile([0.0, 0.06, 0.08], (3, 1)), atol=1e-12)


def test_jacobian_matches_finite_differences(kinds, rng):
    """Spot Jacobian of a chain with prismatic and continuous joints equals central differences."""
    q = sample_poses(kinds, 4, rng)
    q[0, 2] = 2.5  # a continuous joint beyond any revolute range: still fine for the model
    dk = rng.normal(0.0, 1e-3, len(kinds.parameters))
    _, J = laser_screen(kinds).spots_and_jacobian(q, dk)
    h = 1e-6
    for i in range(len(dk)):
        step = np.zeros_like(dk)
        step[i] = h
        fd = (laser_screen(kinds).spots(q, dk + step, check=False) - laser_screen(kinds).spots(q, dk - step, check=False)) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], fd.reshape(len(q), -1), atol=1e-6, rtol=1e-5)


def test_round_trip_with_identifiable_selection(kinds, rng):
    """Simulating and estimating the identifiable parameters of that chain recovers the true errors."""
    report = analyze(kinds, simulate(kinds, 30, rng, errors="none").measurements.q)
    names = tuple(n for n in kinds.parameters.names if n not in report.redundant)
    rig = kinds.with_parameters(kinds.parameter_set("custom", names))
    sim = simulate(rig, 30, rng, errors="paper", noise=NoiseModel("none"))
    check_identifiable(rig, sim.measurements)
    result = calibrate(rig, sim.measurements, "lm")
    np.testing.assert_allclose(result.estimate, sim.dk_true, atol=1e-8)


def test_paper_preset_on_that_chain_is_named_unidentifiable(kinds, rng):
    """The paper's 4-per-joint preset is redundant on this chain, and the check names the redundant parameters."""
    data = simulate(kinds, 30, rng, errors="none").measurements
    with pytest.raises(IdentifiabilityError) as e:
        check_identifiable(kinds, data)
    assert "lift.z" in e.value.unidentifiable and "yaw.z" not in e.value.unidentifiable and "More poses will not help" in e.value.format()


@pytest.mark.parametrize("kind", ["floating", "planar"])
def test_floating_and_planar_refused_by_name(tmp_path, kind):
    """A floating or planar joint on the chain is refused with its name and line."""
    text = (DATA / "three_kinds.urdf").read_text().replace('name="lift" type="prismatic"', f'name="lift" type="{kind}"')
    (tmp_path / "r.urdf").write_text(text)
    (tmp_path / "r.toml").write_text((DATA / "three_kinds.toml").read_text())
    with pytest.raises(UrdfError) as e:
        load_rig(tmp_path / "r.urdf")
    assert f"joint 'lift' on the chain is {kind}" in e.value.format()
    assert e.value.line == text.splitlines().index(next(l for l in text.splitlines() if 'name="lift"' in l)) + 1


def test_mimic_refused_by_name(tmp_path):
    """A mimic joint on the chain is refused, naming it and the joint it mimics."""
    text = (DATA / "three_kinds.urdf").read_text().replace(
        '<axis xyz="0 1 0"/>', '<axis xyz="0 1 0"/><mimic joint="yaw" multiplier="1"/>')
    (tmp_path / "r.urdf").write_text(text)
    (tmp_path / "r.toml").write_text((DATA / "three_kinds.toml").read_text())
    with pytest.raises(UrdfError, match="joint 'pitch' on the chain mimics 'yaw'"):
        load_rig(tmp_path / "r.urdf")


def test_mimic_off_the_chain_is_fine(tmp_path):
    """A mimic joint elsewhere in the URDF (a gripper finger, say) does not stop the calibration."""
    text = (DATA / "three_kinds.urdf").read_text().replace("</robot>", """
  <link name="finger"/>
  <joint name="finger" type="prismatic"><parent link="wrist"/><child link="finger"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.04" effort="1" velocity="1"/><mimic joint="lift"/></joint>
</robot>""")
    (tmp_path / "r.urdf").write_text(text)
    (tmp_path / "r.toml").write_text((DATA / "three_kinds.toml").read_text())
    assert load_rig(tmp_path / "r.urdf").joint_names == ("yaw", "lift", "pitch")
