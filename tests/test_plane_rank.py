"""The rank rule of the kinds with nuisance: a Z1 (example-robot-data) touching one table is refused before the fit.

With every plane's distance estimated, one horizontal table leaves the arm's overall scale (its link lengths
together) seen so weakly that noise moves the fit along it: on the Z1 with 60 touches at 0.1 mm the calibrated
URDF came out 16 mm wrong away from the table where the nominal one is 4 mm wrong. The run must refuse, naming
that direction. Three planes at different tilts (the UR10 case) do not see it either when every distance is
estimated (the scale is then an exact invariance of the touches); with one distance known they see everything.
"""

from __future__ import annotations

import re
import tomllib

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.analysis.gauge import unseen_directions
from calib.cli import app
from calib.errors import IdentifiabilityError
from calib.measurements.kinds import plane
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig
from calib.runs.fit import refuse_unseen
from plane_helpers import KNOWN_TABLE_AND_WALL, TABLE, TABLE_AND_WALL, z1_table_touches

Z1 = example_robot_data_dir() / "z1_description/urdf/z1.urdf"
UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
DATA = __import__("pathlib").Path(__file__).parent / "data"
SETUP = """# A Z1 touching a table with a point of its gripper.
[measurement]
kind = "plane"
point_link = "gripperStator"
offset = [0.05, 0.0, 0.0]
sigma = 0.0001
"""


def _z1_table(tmp_path, n=60):
    """(rig, setup path, measurement file) of n touches on the table z = 30 mm, 0.1 mm noise, errors 2 mm / 0.2 deg."""
    setup = tmp_path / "z1_plane.toml"
    setup.write_text(SETUP)
    rig = load_rig(Z1, setup)
    _, data = z1_table_touches(rig, n)
    path = tmp_path / "z1_plane.csv"
    path.write_text(data.to_csv())
    return rig, setup, path, data


def test_one_table_leaves_the_z1_scale_unseen(tmp_path):
    """The direction is the arm's link lengths along it, seen so weakly its predicted error exceeds 30 mm."""
    rig, _, _, data = _z1_table(tmp_path)
    assert len(data) == 60
    unseen = unseen_directions(rig, data)
    assert len(unseen) == 1
    names = [name for name, _ in unseen[0].terms]
    assert names[0] == "joint3.x" and {"joint4.x", "joint5.x"} <= set(names)
    assert unseen[0].std > 0.030 and unseen[0].rank == unseen[0].reference_rank - 1


def test_the_run_is_refused_before_the_fit(tmp_path):
    """`calib run` exits 2 naming the setup, the direction's members and the fixes; it writes nothing."""
    _, setup, csv, _ = _z1_table(tmp_path)
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["run", "--urdf", str(Z1), "--setup", str(setup), "--measurements", str(csv),
                                      "--out", str(out)])
    text = " ".join(result.output.split())
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    assert "cannot see 1 direction" in text and "joint3.x" in text and "joint4.x" in text
    assert "for the arm's overall scale" in text and "smaller selection" in text
    assert "a second plane" not in text  # another unknown plane does not see the scale: not offered as its fix
    assert not out.exists() or not any(out.iterdir())


def _ur10_three_planes(extra: str = "", tmp_path=None):
    """The UR10 touching a table, a wall and a slope: 300 touches at 0.1 mm, errors up to 10 mm / 1 deg."""
    setup = DATA / "ur10_plane.toml"
    if extra:
        setup = tmp_path / "ur10_plane.toml"
        setup.write_text((DATA / "ur10_plane.toml").read_text().replace('sigma = 0.0001\n', 'sigma = 0.0001\n' + extra))
    rig = load_rig(UR10, setup)
    rng = np.random.default_rng(1)
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(1))
    lo, hi = rig.sampling_ranges.T
    planes = {"table": (np.array([0.0, 0.0, 1.0]), 0.1), "wall": (np.array([1.0, 0.0, 0.0]), 0.6),
              "slope": (np.array([0.0, 0.6, 0.8]), 0.5)}
    data = plane.simulate(rig, rng.uniform(lo, hi, (300, len(lo))), dk, np.array([0.01, -0.02, 0.11]), planes,
                          np.array(list(planes))[np.arange(300) % 3], rng, 1e-4)
    return rig, data


def test_three_planes_of_unknown_distances_do_not_see_the_scale():
    """The UR10 on a table, a wall and a slope, every distance estimated: the arm scaled about its first joint with
    the planes moved along their normals fits the touches exactly as well (calib.model.similarity), so the rank
    rule names that one direction, as the kind's invariance, and `calib run` refuses it (IdentifiabilityError)."""
    rig, data = _ur10_three_planes()
    found = unseen_directions(rig, data)
    assert len(found) == 1 and found[0].symmetry and np.isinf(found[0].std)
    assert {name for name, _ in found[0].terms} & {"elbow_joint.z", "wrist_1_joint.z"}
    with pytest.raises(IdentifiabilityError, match="overall scale") as error:
        refuse_unseen(rig, data)
    assert "measurement.planes" in error.value.hint


def test_known_distances_do_not_see_the_scale_while_the_base_may_move(tmp_path):
    """The same touches with the table's distance known (fixed) and the wall's and slope's given with a prior: a
    known plane ends the gauge, so the base's placement is estimated, and the arm scaled about a point of every
    known plane, the whole chain moved to keep that point, still fits: refused the same way."""
    rig, data = _ur10_three_planes('planes = { table = { normal = [0, 0, 1], d = 0.1 }, '
                                   'wall = { normal = [1, 0, 0], d = 0.6, sigma_d = 0.05, sigma_normal = 0.05 }, '
                                   'slope = { normal = [0, 0.6, 0.8], d = 0.5, sigma_d = 0.05, sigma_normal = 0.05 } }\n',
                                   tmp_path)
    found = unseen_directions(rig, data)
    assert len(found) == 1 and found[0].symmetry


def test_the_scale_symmetry_is_exact():
    """calib.measurements.kinds.plane.symmetries on noise-free touches of the nominal UR10: the residuals' derivative
    along it is zero to rounding (1e-12 of |J| |xi|), with every distance unknown and with known planes."""
    from calib.measurements.simulated import simulate_data

    for extra in ("", 'planes = { table = { normal = [0, 0, 1], d = -0.18 }, wall = { normal = [1, 0, 0], d = 0.085 } }\n'):
        setup = DATA / "ur10_plane.toml"
        rig = load_rig(UR10, setup) if not extra else None
        if extra:
            import tempfile
            folder = __import__("pathlib").Path(tempfile.mkdtemp())
            (folder / "p.toml").write_text(setup.read_text().replace('sigma = 0.0001\n', 'sigma = 0.0001\n' + extra))
            rig = load_rig(UR10, folder / "p.toml")
        data = simulate_data(rig, 60, np.random.default_rng(0), errors="none", noise=False).one.data
        observation = plane.observe(rig, data)
        xi = plane.symmetries(rig, observation)
        e, J = observation.evaluate(np.zeros(len(rig.parameters)), observation.nuisance.initial)
        assert xi.shape == (1, J.shape[1]) and np.abs(e).max() < 1e-9
        assert np.linalg.norm(J @ xi[0]) < 1e-12 * np.linalg.norm(J) * np.linalg.norm(xi[0])


KNOWN_TABLE = 'planes = { table = { normal = [0, 0, 1], d = 0.030 } }\n'
LENGTHS = ('[parameters]\npreset = "custom"\nestimate = ["joint2.z", "joint3.x", "joint4.x", "joint4.z", "joint5.x", '
           '"joint2.beta", "joint3.beta"]\n')


def _z1_rig(tmp_path, extra: str, name: str = "z1_known.toml"):
    setup = tmp_path / name
    setup.write_text(SETUP + extra)
    return load_rig(Z1, setup), setup


HORIZONTAL = {"joint2.x", "joint2.y", "joint3.y", "joint4.y", "joint5.y", "joint6.y"}
"""The Z1's origin offsets that only move the point horizontally (joint 1 turns about z, joints 2-5 about y)."""


def test_a_known_table_does_not_make_the_scale_seen_while_the_base_may_move(tmp_path):
    """The same 60 touches with the table's distance given (fixed, or with a σ): a known plane ends the gauge, so
    the base's placement is estimated and the arm scaled about a point of the table (the chain moved to keep it)
    still fits every touch: the rank rule names that invariance; besides it, what a horizontal table cannot see
    at all (std inf), horizontal offsets of the joints among them. With the base kept at nominal (the seven lengths and
    offsets) the arm can still grow about the table's point on joint 1's axis: one direction, which the kind's
    scale cannot write with these parameters (test_the_seven_lengths_on_one_known_table_are_refused)."""
    _, _, _, data = _z1_table(tmp_path)
    fixed, _ = _z1_rig(tmp_path, KNOWN_TABLE)
    with_sigma, _ = _z1_rig(tmp_path, KNOWN_TABLE.replace("d = 0.030", "d = 0.030, sigma_d = 0.0005"), "z1_s.toml")
    for rig in (fixed, with_sigma):
        unseen = unseen_directions(rig, data)
        assert sum(u.symmetry for u in unseen) == 1
        blind = [u for u in unseen if not u.symmetry]
        assert len(blind) == 2 and all(np.isinf(u.std) for u in blind)
        assert {name for u in blind for name, _ in u.terms} & HORIZONTAL
    lengths, _ = _z1_rig(tmp_path, KNOWN_TABLE + LENGTHS, "z1_l.toml")
    assert len(unseen_directions(lengths, z1_table_touches(lengths)[1])) == 1  # its own errors only
    obs = plane.PlaneObservation(fixed, data)
    assert not any(n.startswith("plane.") for n in obs.nuisance.names)  # fixed: no plane unknowns
    assert obs.distances(obs.nuisance.initial)[0] == 0.030
    obs_s = plane.PlaneObservation(with_sigma, data)
    assert obs_s.nuisance.names[-3:] == ("plane.table.a", "plane.table.b", "plane.table.d")
    assert obs_s.n_data == len(data) + 1  # one prior row for d


def test_the_refusal_names_a_known_plane(tmp_path):
    _, setup, csv, _ = _z1_table(tmp_path)
    result = CliRunner().invoke(app, ["run", "--urdf", str(Z1), "--setup", str(setup), "--measurements", str(csv),
                                      "--out", str(tmp_path / "out")])
    text = " ".join(result.output.split())
    assert result.exit_code == 2, result.output
    # the data's own plane, written as the setup's key at the nominal robot's estimate (the table is z = 30 mm)
    found = re.search(r"measurement\.planes = (\{ table = \{ normal = \[[^]]*\], d = [-0-9.]+ \} \})", text)
    assert found, text
    table = tomllib.loads(f"planes = {found.group(1)}")["planes"]["table"]
    assert abs(table["d"] - 0.030) < 0.002 and np.allclose(table["normal"], [0, 0, 1], atol=0.01)
    assert "sigma_d" in text and "your measured values" in text


def _lengths_case(tmp_path, extra: str, noise: float, planes: dict = TABLE):
    """Link lengths and joint offsets of the Z1 (errors 2 mm / 0.2 deg), 60 touches of ``planes`` (the table
    z = 30 mm by default)."""
    rig, _ = _z1_rig(tmp_path, extra + LENGTHS, "z1_lengths.toml")
    dk, data = z1_table_touches(rig, noise=noise, planes=planes)
    return rig, dk, data


def test_a_known_table_and_wall_recover_the_link_lengths(tmp_path):
    """Without the table's distance the selection is refused (the scale, and the height of joint 2, are not
    seen); with the table and a wall known, noise-free touches of both give the tool point to 1e-6 m of the truth
    over the workspace, where the nominal robot is 2.8 mm off, and the planes stay where the setup says."""
    from calib.errors import IdentifiabilityError
    from calib.measurements.kinds.geometry import geometry
    from calib.runs.kinds import fit

    rig, dk, data = _lengths_case(tmp_path, "", 0.0)
    try:
        fit(rig, data)
        raise AssertionError("the selection without a known table was accepted")
    except IdentifiabilityError as error:
        assert "joint2.z" in str(error)
    rig, dk, data = _lengths_case(tmp_path, KNOWN_TABLE_AND_WALL, 0.0, TABLE_AND_WALL)
    cal = fit(rig, data)
    assert cal.result.converged
    lo, hi = rig.sampling_ranges.T
    q = np.random.default_rng(5).uniform(lo, hi, (184, len(lo)))

    def points(d, offset):
        M = rig.model.tool_placements(q, d)[:, 0]
        return M[:, :3, :3] @ offset + M[:, :3, 3]

    true = points(dk, np.array([0.05, 0.0, 0.0]))
    rms = lambda p: float(np.sqrt(np.mean(np.sum((p - true) ** 2, axis=1))))  # noqa: E731
    nominal = rms(points(np.zeros_like(dk), np.array([0.05, 0.0, 0.0])))
    calibrated = rms(points(cal.result.dk, cal.result.nuisance_estimate[:3]))
    assert nominal > 2.5e-3 and calibrated < 1e-6, (nominal, calibrated)
    planes = geometry(Problem_observation(cal, data), cal.result.nuisance_estimate).planes
    assert planes["table"][1] == 0.030 and np.allclose(planes["table"][0], [0.0, 0.0, 1.0])
    assert planes["wall"][1] == 0.30 and np.allclose(planes["wall"][0], [1.0, 0.0, 0.0])


def Problem_observation(cal, data):
    from calib.estimators.problem import Problem

    return Problem(cal.rig, data).observation


def test_a_known_table_with_every_candidate_is_refused(tmp_path):
    """`calib run` with the known table and every candidate: the arm's scale about the table is refused (exit 2,
    naming it and the fix: the base kept at nominal, or a kind that measures a length); nothing is written."""
    import logging

    logging.getLogger("calib").setLevel(logging.WARNING)
    _, _, csv, _ = _z1_table(tmp_path)
    _, setup = _z1_rig(tmp_path, KNOWN_TABLE)
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["run", "--urdf", str(Z1), "--setup", str(setup), "--measurements", str(csv),
                                      "--out", str(out)])
    text = " ".join(result.output.split())
    assert result.exit_code == 2, result.output
    assert "the overall scale" in text and 'keep_nominal = ["base_static_joint.xyz", "joint1.xyz"]' in text
    assert "Traceback" not in text
    assert not out.exists() or not any(out.iterdir())


def test_the_refusal_hint_fits_a_known_plane(tmp_path):
    """A weakly seen direction with a known table: the hint asks for a second plane at another tilt, and does not
    propose the known plane the setup already has."""
    from calib.runs.kinds import _unseen_fixes

    rig, _ = _z1_rig(tmp_path, KNOWN_TABLE)
    hint = " ".join(_unseen_fixes(rig))
    assert "another plane at another tilt than the known plane table" in hint and "the setup knows table" in hint
    assert "measurement.planes = {" not in hint
    unknown, _ = _z1_rig(tmp_path, "", "z1_unknown.toml")
    assert "measurement.planes = { <label> = { normal = [nx, ny, nz], d = <m> } }" in " ".join(_unseen_fixes(unknown))


def _z1_lengths_paper_errors(tmp_path, seed: int = 1):
    """The Z1's seven lengths and offsets on the known table z = 30 mm, errors up to 10 mm / 1 deg on each, 60
    noise-free touches (the point 5 cm along the gripper)."""
    rig, _ = _z1_rig(tmp_path, KNOWN_TABLE + LENGTHS, "z1_paper.toml")
    rng = np.random.default_rng(seed)
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.010, np.deg2rad(1.0))
    lo, hi = rig.sampling_ranges.T
    data = plane.simulate(rig, rng.uniform(lo, hi, (300, len(lo))), dk, np.array([0.05, 0.0, 0.0]),
                          {"table": (np.array([0.0, 0.0, 1.0]), 0.030)}, np.array(["table"] * 300), rng, 0.0)
    inside = np.flatnonzero(np.all((data.q >= lo) & (data.q <= hi), axis=1))
    return rig, dk, data.subset(inside[:60])


def test_the_seven_lengths_on_one_known_table_are_refused(tmp_path):
    """Every robot scaled about the table's point on joint 1's axis fits the touches: joint 2's height takes the
    base's shift along that axis, the point's offset the last links' translations along joint 6's axis. The
    calibrated robot fits 60 noise-free touches to 1e-12 with lengths up to 8 mm off (the prior picks one robot of
    the family) and its point is 10 mm off elsewhere: the rank rule before the fit refuses the selection, naming
    the lengths."""
    rig, dk, data = _z1_lengths_paper_errors(tmp_path)
    from calib.estimators.problem import Problem

    problem = Problem(rig, data)
    e, J = problem.evaluate(np.concatenate([dk, [0.05, 0.0, 0.0]]))  # the truth fits, with a null direction
    s = np.linalg.svd(J, compute_uv=False)
    assert np.abs(e).max() < 1e-12 and s[-1] < 1e-12 * s[0]
    unseen = unseen_directions(rig, data)
    assert len(unseen) == 1 and not unseen[0].symmetry and unseen[0].std > 1.0
    assert {name for name, _ in unseen[0].terms} >= {"joint3.x", "joint4.x"}
    with pytest.raises(IdentifiabilityError, match="cannot see 1 direction"):
        refuse_unseen(rig, data)


def test_a_fit_that_moved_along_an_invariance_is_refused_after_it(tmp_path, monkeypatch):
    """The safety net behind the rank rule: a kind that does not declare its invariance (the plane kind with its
    ``symmetries`` hook removed) on the UR10's table, wall and slope, every distance estimated. At the nominal robot
    the misfit makes the arm's scale look seen, and the fit moves along it; at the fitted robot the same rule sees
    one direction fewer, and the run refuses (IdentifiabilityError, nothing returned)."""
    from calib.measurements.stack import RigStack, SetsData
    from calib.runs.fit import fit_stack, refuse_moved_unseen
    from calib.runs.run import calibrate

    monkeypatch.delattr(plane, "symmetries")
    rig, data = _ur10_three_planes()
    assert not unseen_directions(rig, data)  # before the fit: nothing looks unseen
    stack = RigStack.of(rig)
    sets = SetsData({stack.names[0]: data})
    cal = fit_stack(stack, sets)
    with pytest.raises(IdentifiabilityError, match="at the fitted robot the data see 1 direction"):
        refuse_moved_unseen(stack, sets, cal)
    with pytest.raises(IdentifiabilityError, match="at the fitted robot"):
        calibrate(stack, sets)


def test_a_fit_the_data_determine_passes_the_check_after_it():
    """MUKCa's real Panda sockets (five placements, every candidate, the default base set): the check after the
    fit finds nothing new."""
    import logging

    from calib.measurements.mukca import read_mukca
    from calib.measurements.stack import RigStack, SetsData
    from calib.model.bundled import mukca_panda_dir
    from calib.runs.fit import fit_stack, refuse_moved_unseen

    logging.getLogger("calib").setLevel(logging.ERROR)  # the shipped URDF names meshes that are not shipped
    folder = mukca_panda_dir()
    rig = load_rig(folder / "mukca_panda.urdf", folder / "mukca_panda.toml")
    data = read_mukca(folder / "panda_3")
    stack = RigStack.of(rig)
    sets = SetsData({stack.names[0]: data.of_placements(data.placements[1:])})
    refuse_moved_unseen(stack, sets, fit_stack(stack, sets))


def test_analyze_says_what_the_run_would_refuse(tmp_path):
    """`calib analyze` on the UR10's three planes of unknown distance reports the refusal `calib run` would stop
    with (the overall scale, and its fix), in the text and in the JSON; with the table and wall known and the base
    kept at nominal it says the run would fit."""
    import json

    out = tmp_path / "a.json"
    result = CliRunner().invoke(app, ["analyze", "--urdf", str(UR10), "--setup", str(DATA / "ur10_plane.toml"),
                                      "--poses", "60", "--json", str(out)])
    text = " ".join(result.output.split())
    assert result.exit_code == 0, result.output
    assert "calib run would refuse these data before the fit" in text and "the overall scale" in text
    doc = json.loads(out.read_text())["run_rank_rule"]
    assert doc["accepted"] is False and "overall scale" in doc["refusal"] and "keep_nominal" in doc["hint"]
    known = tmp_path / "known.toml"
    known.write_text(SETUP + KNOWN_TABLE_AND_WALL + LENGTHS)
    result = CliRunner().invoke(app, ["analyze", "--urdf", str(Z1), "--setup", str(known), "--poses", "60"])
    assert result.exit_code == 0 and "calib run would fit these data" in " ".join(result.output.split())


def test_a_known_plane_no_pose_touches_is_named(tmp_path, caplog, monkeypatch):
    """A file whose wall touches are labelled 'wal' while the setup knows 'wall': the reader warns, naming the file,
    the known plane and the likely misspelling (those poses are then on a plane of unknown place)."""
    import logging

    from calib.measurements.kinds import read_data

    rig, _ = _z1_rig(tmp_path, KNOWN_TABLE_AND_WALL, "z1_tw.toml")
    _, data = z1_table_touches(rig, planes=TABLE_AND_WALL)
    path = tmp_path / "touches.csv"
    path.write_text(data.to_csv().replace(",wall\n", ",wal\n"))
    monkeypatch.setattr(logging.getLogger("calib"), "propagate", True)  # the CLI's tests turn it off
    with caplog.at_level(logging.WARNING, logger="calib"):
        read_data(path, rig)
    text = " ".join(caplog.text.split())
    assert "touches.csv: no pose touches the setup's known plane 'wall'" in text and "did you mean 'wall'?" in text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="calib"):
        read_data(path.write_text(data.to_csv()) and path, rig)
    assert "no pose touches" not in caplog.text


def test_directions_seen_by_no_pose_are_named_with_the_fix(tmp_path, caplog):
    """The Z1's lengths on one known table: the horizontal offsets no touch of a horizontal plane sees are a warning
    (the prior keeps them at nominal), which says how to see them: touches on a plane at another tilt."""
    import logging

    from calib.analysis.rank_rule import refuse_unseen

    _, _, _, data = _z1_table(tmp_path)
    rig, _ = _z1_rig(tmp_path, KNOWN_TABLE, "z1_known_table.toml")
    with caplog.at_level(logging.WARNING, logger="calib"):
        try:
            refuse_unseen(rig, data)
        except IdentifiabilityError:
            pass  # the scale is refused; the warning of the directions seen at all by no pose comes first
    text = " ".join(r.getMessage() for r in caplog.records if "at all" in r.getMessage())
    assert "joint2.y" in text and "To see them: touches on another plane at another tilt" in text, text
