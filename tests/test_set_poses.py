"""`calib poses` on a setup of two measurement sets: poses for each set from its own kind's pool, chosen on the
information of both."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.analysis import exchange
from calib.analysis.design_analysis import analyze_case, candidate_sets, sample_sets
from calib.analysis.pose_selection import SelectionOptions
from calib.analysis.set_pose_selection import information_blocks, select_set_poses
from calib.cli import app
from calib.measurements.dataset import read_poses
from calib.measurements.kinds import read_data, read_planned
from calib.measurements.kinds.laser_screen import laser_screen
from calib.measurements.stack import SetsData, build_stack
from calib.model.bundled import mybot_urdf
from calib.model.setup_file import parse_setup_text
from calib.model.urdf import load_robot
from test_stack import TWO_SETS


def invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def stack():
    logging.getLogger("calib").setLevel(logging.ERROR)
    return build_stack(load_robot(mybot_urdf()), parse_setup_text(TWO_SETS))


@pytest.fixture(scope="module")
def pools(stack):
    return sample_sets(stack, 150, np.random.default_rng(2))


def _ds(stack, pools, chosen: dict) -> float:
    """Ds value (robot block of the stacked information, nuisance estimated) of a design given per set."""
    blocks = information_blocks(stack, pools)
    starts = np.cumsum([0, *(len(pools.sets[n]) for n in stack.names)])
    rows = np.concatenate([starts[i] + np.asarray(chosen[n]) for i, n in enumerate(stack.names)])
    M = exchange.information(blocks.G, rows, blocks.fixed + 1e-6 * np.eye(blocks.G.shape[-1]))
    return exchange.DsOptimal(blocks.p).score(M)


def test_stacked_choice_beats_random_poses_and_each_set_chosen_alone(stack, pools):
    """MyBot's spots and a tracker marker on the module, 8 poses each of 150 candidates per set: the choice on the
    stacked information has a larger stacked Ds value than each of ten random designs of 8 + 8 poses, and than the
    poses each set would get chosen for itself; its predicted held-out figures of both sets (both sets fitted
    together) are smaller than the random designs' median."""
    sel = select_set_poses(stack, pools, 8)
    assert {n: len(r) for n, r in sel.chosen.items()} == {"laser": 8, "tracker": 8}
    assert sel.log_det == pytest.approx(_ds(stack, pools, sel.chosen), rel=1e-9)
    rng = np.random.default_rng(4)
    randoms = [{n: rng.permutation(150)[:8] for n in stack.names} for _ in range(10)]
    assert all(sel.log_det > _ds(stack, pools, r) for r in randoms)
    alone = {n: select_set_poses(stack.subset((n,)), SetsData({n: pools.sets[n]}), 8).index for n in stack.names}
    assert sel.log_det > _ds(stack, pools, alone)

    def predicted(chosen):
        data = SetsData({n: pools.sets[n].subset(np.asarray(r)) for n, r in chosen.items()})
        return analyze_case(stack, data, reference=pools).predicted

    ours = predicted(sel.chosen)
    for name in stack.names:
        assert ours[name].rms < np.median([predicted(r)[name].rms for r in randoms]), name


def test_counts_per_set_and_criteria(stack, pools):
    """NAME=N counts per set; o3 and i each beat the Ds design on their own criterion, with their counts kept."""
    counts = {"laser": 6, "tracker": 4}
    ds = select_set_poses(stack, pools, counts)
    for criterion in ("o3", "i"):
        options = SelectionOptions(criterion=criterion)
        own = select_set_poses(stack, pools, counts, options, reference=pools)
        assert {n: len(r) for n, r in own.chosen.items()} == counts
        fixed = SetsData({n: pools.sets[n].subset(ds.chosen[n]) for n in stack.names})
        against = select_set_poses(stack, fixed, counts, SelectionOptions(criterion=criterion, max_passes=0),
                                   reference=pools)  # the Ds design scored by the criterion (every pose kept)
        assert own.value > against.value if criterion == "o3" else own.value < against.value


def test_given_poses_of_one_set_count(stack, pools):
    """Poses already measured by the tracker count: with 20 of them given, the choice for the joint estimate moves
    the spots poses it picks, and the design's Ds value is that of the given poses and the chosen ones together."""
    given = SetsData({"tracker": pools.sets["tracker"].subset(np.arange(130, 150))})
    rest = SetsData({n: pools.sets[n].subset(np.arange(130)) for n in stack.names})
    without = select_set_poses(stack, rest, 6)
    with_given = select_set_poses(stack, rest, 6, given=given)
    both = SetsData({"laser": rest.sets["laser"], "tracker": given.sets["tracker"].appended(rest.sets["tracker"])})
    chosen = {"laser": with_given.chosen["laser"], "tracker": np.concatenate([np.arange(20),
                                                                             20 + with_given.chosen["tracker"]])}
    assert with_given.log_det == pytest.approx(_ds(stack, both, chosen), rel=1e-9)
    assert with_given.log_det > without.log_det


def test_cli_writes_one_file_per_set_valid_for_its_kind(tmp_path):
    """`calib poses --count 8 --out poses.csv` on two sets: poses.laser.csv, a pose file (the joint columns alone,
    as for one set of spots), and poses.tracker.csv, the points kind's file, each with 8 poses of that set's own
    candidates (the spots' robust pool); every spots pose puts every beam on the screen."""
    setup = tmp_path / "fused.toml"
    setup.write_text(TWO_SETS)
    r = invoke("poses", "--setup", setup, "--count", 8, "--pool", 100, "--seed", 1, "--out", tmp_path / "poses.csv")
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert "8 of 100 candidate poses of set laser (measurement kind spots)" in text and "a random design" in text
    stack = build_stack(load_robot(mybot_urdf()), parse_setup_text(TWO_SETS))
    pools = candidate_sets(stack, 100, np.random.default_rng(1))
    for name, rig in stack.rigs.items():
        data = read_planned(tmp_path / f"poses.{name}.csv", rig)
        assert len(data) == 8
        assert all(np.any(np.all(np.abs(pools.sets[name].q - q) < 1e-12, axis=1)) for q in data.q)
    assert len(read_data(tmp_path / "poses.tracker.csv", stack.rigs["tracker"])) == 8
    header = [line for line in (tmp_path / "poses.laser.csv").read_text().splitlines() if not line.startswith("#")]
    assert header[0] == ",".join(stack.rigs["laser"].joint_names)
    laser = read_poses(tmp_path / "poses.laser.csv", stack.rigs["laser"])
    assert laser_screen(stack.rigs["laser"]).measurable(laser).all()
    assert not (tmp_path / "poses.csv").exists()
    # the chosen files are measured, then complemented: --given NAME=FILE per set
    r = invoke("poses", "--setup", setup, "--count", "tracker=3", "--count", "laser=2", "--pool", 100, "--seed", 2,
               "--given", f"laser={tmp_path / 'poses.laser.csv'}", "--criterion", "i", "--reference", 40)
    assert r.exit_code == 0, r.output
    assert "given 8 measured poses" in r.output and "over 40 reference poses of each set" in " ".join(r.output.split())


@pytest.mark.parametrize("args, words", [
    (("--count", "laser=x"), "--count laser=x"),
    (("--count", "lazer=3"), "'lazer' is not a measurement set"),
    (("--count", "3", "--count", "4"), "twice"),
    (("--count", "laser=3"), "no number of poses for the set tracker"),
    (("--count", "0"), "positive integer"),
    (("--count", "3", "--given", "G"), "NAME=FILE once per set"),
    (("--count", "3", "--given", "laser=missing.csv"), "missing.csv"),
    (("--count", "300", "--pool", "50"), "larger than the pool"),
])
def test_bad_input_exits_2_naming_the_flag(tmp_path, args, words):
    """A bad count, an unknown set, a bare --given FILE with two sets, a missing given file, a pool larger than the
    count: exit 2 naming the flag or the file, no traceback, nothing written."""
    setup = tmp_path / "fused.toml"
    setup.write_text(TWO_SETS)
    args = [a.replace("missing.csv", str(tmp_path / "missing.csv")) for a in args]
    r = invoke("poses", "--setup", setup, *args, "--out", tmp_path / "p.csv")
    assert r.exit_code == 2, r.output
    assert words in " ".join(r.output.split()) and "Traceback" not in r.output
    assert not list(tmp_path.glob("p.*"))


UR10_TWO = """[parameters]
preset = "full"

[measurement.tracker]
kind = "points"
markers = { m1 = "tool0" }
sigma = 0.0001

[measurement.touch]
kind = "plane"
point_link = "tool0"
"""


def test_pool_flags_shape_the_spots_set_and_are_refused_without_one(tmp_path):
    """--screen-margin and --robust-sigmas on two sets that include spots shape that set's pool: every chosen spot
    lies 0.4 m inside the screen, and the file records the values; on two sets without spots (a UR10 tracker and
    touches) they are refused, exit 2, naming both flags and the kind whose pool they shape, nothing written."""
    setup = tmp_path / "fused.toml"
    setup.write_text(TWO_SETS)
    r = invoke("poses", "--setup", setup, "--count", 6, "--pool", 60, "--seed", 3, "--screen-margin", 0.4,
               "--robust-sigmas", 0, "--out", tmp_path / "m.csv")
    assert r.exit_code == 0, r.output
    rig = build_stack(load_robot(mybot_urdf()), parse_setup_text(TWO_SETS)).rigs["laser"]
    q = read_poses(tmp_path / "m.laser.csv", rig)
    screen = laser_screen(rig)
    bounds = screen.screen.bounds
    spots = screen.spots(q)
    assert len(q) == 6 and np.all(spots >= bounds[:, 0] + 0.4) and np.all(spots <= bounds[:, 1] - 0.4)
    assert "--screen-margin 0.4 --robust-sigmas 0" in (tmp_path / "m.laser.csv").read_text()
    other = tmp_path / "ur10.toml"
    other.write_text(UR10_TWO)
    from test_kind_poses import UR10
    r = invoke("poses", "--urdf", UR10, "--setup", other, "--count", 8, "--screen-margin", 0.1, "--robust-sigmas", 1,
               "--out", tmp_path / "u.csv")
    text = " ".join(r.output.split())
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output
    assert "--screen-margin, --robust-sigmas do not apply" in text and "kind points, plane" in text, text
    assert "candidate pool of measurement kind spots" in text and not list(tmp_path.glob("u.*"))


def test_too_few_poses_for_a_sets_file_name_the_set_and_the_readers_rule(tmp_path):
    """--count 8 on a UR10 tracker and touches of three planes: the touch set's 8 poses cannot give each plane the
    four a plane file needs; the error names the set, its kind and the reader's own reason, and asks for that set's
    count; nothing is written. With touch=12, the poses are chosen, and no warning: 8 tracker poses see all that the
    candidates see (the full preset's re-parameterisations are no design's fault); with 5 tracker poses the warning
    gives both ranks."""
    from test_kind_poses import UR10

    setup = tmp_path / "ur10.toml"
    setup.write_text(UR10_TWO)
    r = invoke("poses", "--urdf", UR10, "--setup", setup, "--count", 8, "--out", tmp_path / "u.csv")
    text = " ".join(r.output.split())
    assert r.exit_code == 2 and "Traceback" not in r.output, r.output
    assert "8 poses of set touch (measurement kind plane) cannot make a complete file: plane" in text, text
    assert "at least 4 are needed" in text and "--count touch=N" in text and not list(tmp_path.glob("u.*"))
    r = invoke("poses", "--urdf", UR10, "--setup", setup, "--count", 8, "--count", "touch=12", "--out",
               tmp_path / "u.csv")
    assert r.exit_code == 0 and "warning" not in r.output, r.output
    r = invoke("poses", "--urdf", UR10, "--setup", setup, "--count", 5, "--count", "touch=12", "--out",
               tmp_path / "v.csv")
    text = " ".join(r.output.split())
    assert r.exit_code == 0, r.output
    assert "warning: these poses cannot determine every parameter" in text and "candidates determine 15" in text, text
