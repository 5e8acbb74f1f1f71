"""The rank rule on several measurement sets: a Z1 (example-robot-data) touching two horizontal planes in two sets.

With every plane's distance estimated, two horizontal planes (a table at 30 mm and a shelf at 250 mm, one set
each) leave the arm's overall scale as unseen as one table does: scaling the arm about its base moves each plane's
touches along its own distance. The fusion is refused before the fit, naming the direction and the fixes; a
tracker of the gripper on other poses, as a second set, sees the scale and the fusion is accepted.
"""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.analysis.gauge import unseen_directions
from calib.cli import app
from calib.errors import IdentifiabilityError
from calib.measurements.kinds import plane, points
from calib.measurements.stack import SetsData, build_stack
from calib.model.bundled import example_robot_data_dir
from calib.model.setup_file import load_setup
from calib.model.urdf import load_robot
from calib.runs import fit as sets

Z1 = example_robot_data_dir() / "z1_description/urdf/z1.urdf"
TOUCH = """kind = "plane"
point_link = "gripperStator"
offset = [0.05, 0.0, 0.0]
sigma = 0.0001
"""
TWO_PLANES = f"[measurement.table]\n{TOUCH}\n[measurement.shelf]\n{TOUCH}"
TABLE_AND_TRACKER = f"""[measurement.table]
{TOUCH}
[measurement.tracker]
kind = "points"
markers = {{ m1 = "gripperStator" }}
offsets = {{ m1 = [0.05, 0.0, 0.0] }}
sigma = 0.0001
"""
HEIGHTS = {"table": 0.030, "shelf": 0.250}


def _case(tmp_path, text: str, n: int = 30):
    """(stack, data, setup path): ``n`` touches per plane set (0.1 mm noise), 10 tracker poses, errors 2 mm / 0.2 deg."""
    setup = tmp_path / "z1_sets.toml"
    setup.write_text(text)
    stack = build_stack(load_robot(Z1), load_setup(setup))
    rng = np.random.default_rng(0)
    dk = rng.uniform(-1, 1, len(stack.parameters)) * stack.parameters.scale(0.002, np.deg2rad(0.2))
    split, out = stack.split(dk), {}
    for name, rig in stack.rigs.items():
        lo, hi = rig.sampling_ranges.T
        if rig.kind == "points":
            out[name] = points.simulate(rig, rng.uniform(lo, hi, (10, len(lo))), split[name], np.eye(4),
                                        np.array([[0.05, 0.0, 0.0]]), rng, sigma=1e-4)
            continue
        data = plane.simulate(rig, rng.uniform(lo, hi, (300, len(lo))), split[name], np.array([0.05, 0.0, 0.0]),
                              {name: (np.array([0.0, 0.0, 1.0]), HEIGHTS[name])}, np.array([name] * 300), rng, 1e-4)
        inside = np.flatnonzero(np.all((data.q >= lo) & (data.q <= hi), axis=1))
        out[name] = data.subset(inside[:n])
        assert len(out[name]) == n
    return stack, SetsData(out), setup


def test_two_horizontal_planes_leave_the_scale_unseen(tmp_path):
    """The stacked rule finds the same direction as one table alone: the link lengths together."""
    stack, data, _ = _case(tmp_path, TWO_PLANES)
    unseen = unseen_directions(stack, data)
    assert len(unseen) == 1
    names = [name for name, _ in unseen[0].terms]
    assert names[0] == "joint3.x" and {"joint4.x", "joint5.x"} <= set(names)
    assert unseen[0].std > 0.030 and unseen[0].rank == unseen[0].reference_rank - 1


def test_fit_stack_refuses_before_the_fit(tmp_path, monkeypatch):
    """fit_stack raises IdentifiabilityError naming the sets, the direction and the fixes; no estimator runs."""
    stack, data, _ = _case(tmp_path, TWO_PLANES)

    def no_fit(*args, **kwargs):
        raise AssertionError("the fit ran")

    monkeypatch.setattr(sets, "_solve", no_fit)
    with pytest.raises(IdentifiabilityError) as error:
        sets.fit_stack(stack, data)
    text = str(error.value) + " " + (error.value.hint or "")
    assert "sets (table, shelf) together cannot see 1 direction" in text and "joint3.x" in text
    assert "measurement.table.planes" in text and "measurement.shelf.planes" in text and "second kind" in text
    assert "smaller selection" in text
    assert error.value.unidentifiable[0] == "joint3.x"


def test_a_tracker_set_sees_the_scale(tmp_path):
    """The table alone is refused; with 10 tracker poses of the gripper as a second set nothing is, and the fit
    runs and converges."""
    stack, data, _ = _case(tmp_path, TABLE_AND_TRACKER)
    assert len(unseen_directions(stack.rigs["table"], data.sets["table"])) == 1
    assert unseen_directions(stack, data) == ()
    cal = sets.fit_stack(stack, data)
    assert cal.converged


def test_one_set_is_a_stack_of_one(tmp_path):
    """One set as a RigStack of one (rows whitened by its σ) gives its rig's own direction."""
    stack, data, _ = _case(tmp_path, f"[measurement.table]\n{TOUCH}")
    alone = unseen_directions(stack.rigs["table"], data.sets["table"])
    stacked = unseen_directions(stack, data)
    assert len(alone) == len(stacked) == 1
    assert [n for n, _ in alone[0].terms] == [n for n, _ in stacked[0].terms]
    assert np.isclose(alone[0].std, stacked[0].std, rtol=1e-9)


def test_calib_run_refuses_the_fusion(tmp_path):
    """`calib run` with both plane files exits 2 naming the direction; it writes nothing."""
    stack, data, setup = _case(tmp_path, TWO_PLANES)
    args = ["run", "--urdf", str(Z1), "--setup", str(setup), "--out", str(tmp_path / "out")]
    for name, held in data.sets.items():
        path = tmp_path / f"data.{name}.csv"
        path.write_text(held.to_csv())
        args += ["--measurements", f"{name}={path}"]
    result = CliRunner().invoke(app, args)
    text = " ".join(result.output.split())
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and "together cannot see 1 direction" in text and "joint3.x" in text
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


KNOWN_TABLE_AND_TRACKER = TABLE_AND_TRACKER.replace(
    'sigma = 0.0001\n', 'sigma = 0.0001\nplanes = { table = { normal = [0.0, 0.0, 1.0], d = 0.030 } }\n', 1)


def test_a_known_table_sees_the_base_and_ends_the_gauge(tmp_path):
    """Unknown planes absorb a rigid motion of the base (the base's origins are the gauge); a known table sees its
    height and tilt, so they are estimated: beside a tracker (which sees no base either), the fused fit explains the
    table's touches to the noise although the true errors move the base (they did not while the base was gauge)."""
    from calib.analysis.gauge import gauge_names

    unknown, _, _ = _case(tmp_path, TABLE_AND_TRACKER)
    assert gauge_names(unknown.rigs["table"]) and gauge_names(unknown) == gauge_names(unknown.rigs["table"])
    stack, data, _ = _case(tmp_path, KNOWN_TABLE_AND_TRACKER)
    assert gauge_names(stack.rigs["table"]) == () and gauge_names(stack) == ()
    cal = sets.fit_stack(stack, data)
    residuals = cal.observation.set_residuals(cal.result.dk, cal.result.nuisance_estimate)
    assert cal.converged
    assert np.sqrt(np.mean(residuals["table"] ** 2)) < 2.5e-4  # 0.1 mm noise; several mm with the base held fixed
    assert np.sqrt(np.mean(residuals["tracker"] ** 2)) < 2.5e-4
