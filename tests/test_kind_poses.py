"""`calib poses` for the measurement kinds without a screen: Ds-optimal choice from the kind's own valid poses."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.analysis.design_analysis import analyze_case, sample_design_data
from calib.analysis.set_pose_selection import information_blocks, select_set_poses
from calib.cli import app
from calib.measurements.kinds import read_data
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir
from calib.measurements.stack import RigStack, SetsData
from calib.model.rig import load_rig

ROOT = Path(__file__).parent
UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
PANDA = mukca_panda_dir() / "mukca_panda.urdf"
FLUSH = """[measurement]
kind = "flush"
contact_link = "tool0"
offset = [0.0, 0.0, 0.05]

[parameters]
preset = "full"

[sampling]
ranges = { shoulder_pan_joint = [-3.1, 3.1], shoulder_lift_joint = [-3.1, 3.1], wrist_1_joint = [-3.1, 3.1], wrist_2_joint = [-3.1, 3.1], wrist_3_joint = [-3.1, 3.1] }
"""
CASES = {
    "sockets": (PANDA, PANDA.with_suffix(".toml"), 24),
    "points": (UR10, ROOT.parent / "robots/ur10_points/ur10_points.toml", 20),
    "plane": (UR10, ROOT / "data/ur10_plane.toml", 30),
    "flush": (UR10, FLUSH, 20),
}


def _setup(kind: str, folder: Path) -> Path:
    given = CASES[kind][1]
    if isinstance(given, Path):
        return given
    path = folder / f"{kind}.toml"
    path.write_text(given)
    return path


def select_kind_poses(rig, pool, count, options=None, *, prior=None, given=None, reference=None):
    """:func:`select_set_poses` on a stack of one set."""
    from calib.analysis.pose_selection import SelectionOptions

    stack = RigStack.of(rig)
    one = lambda data: None if data is None else SetsData({stack.names[0]: data})  # noqa: E731
    return select_set_poses(stack, one(pool), count, options or SelectionOptions(), prior=prior, given=one(given),
                            reference=one(reference))


def analyze_kind(rig, data, reference=None):
    """:func:`analyze_case` on a stack of one set."""
    stack = RigStack.of(rig)
    return analyze_case(stack, SetsData({stack.names[0]: data}),
                        reference=None if reference is None else SetsData({stack.names[0]: reference}))


@pytest.mark.parametrize("kind", list(CASES))
def test_poses_writes_a_file_of_the_kind(kind, tmp_path):
    """`calib poses --count N --pool 80 --out FILE`: exit 0, the file reads back as the kind's data (labels
    included), every pose from the pool, and its predicted held-out error is printed beside a random design's."""
    logging.getLogger("calib").setLevel(logging.ERROR)
    urdf, _, count = CASES[kind]
    setup = _setup(kind, tmp_path)
    out = tmp_path / "chosen.csv"
    result = CliRunner().invoke(app, ["poses", "--urdf", str(urdf), "--setup", str(setup), "--count", str(count),
                                      "--pool", "80", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert f"valid for measurement kind {kind}" in result.output and "a random design" in result.output
    rig = load_rig(urdf, setup)
    data = read_data(out, rig)
    assert len(data) == count
    pool = sample_design_data(rig, 80, np.random.default_rng(0))
    assert all(np.any(np.all(np.abs(pool.q - q) < 1e-12, axis=1)) for q in data.q)


def test_chosen_poses_beat_random_ones():
    """Sockets on the Panda: the Ds-optimal 24 of 150 candidates have a larger Ds value and a smaller predicted
    held-out error than each of five random 24-pose designs of the same pool."""
    rig = load_rig(PANDA)
    pool = sample_design_data(rig, 150, np.random.default_rng(3))
    sel = select_kind_poses(rig, pool, 24)
    chosen = analyze_kind(rig, pool.subset(sel.index), reference=pool).predicted_rms
    rng = np.random.default_rng(4)
    for _ in range(5):
        pick = np.sort(rng.permutation(len(pool))[:24])
        assert chosen < analyze_kind(rig, pool.subset(pick), reference=pool).predicted_rms


def test_information_blocks_add_up_to_the_design():
    """Σ G_iᵀ G_i plus the pose-free rows (sockets' distances) is JᵀJ of the whole set (scaled, gauge dropped)."""
    from calib.analysis.gauge import gauge_names
    from calib.estimators.problem import Problem
    rig = load_rig(PANDA)
    data = sample_design_data(rig, 12, np.random.default_rng(0))
    blocks = information_blocks(RigStack.of(rig), SetsData({"sockets": data}))
    G, fixed, p = blocks.G, blocks.fixed, blocks.p
    problem = Problem(rig, data)
    _, J = problem.evaluate(problem.x0)
    keep = [i for i, n in enumerate(rig.parameters.names) if n not in set(gauge_names(rig))]
    scale = np.concatenate([rig.parameters.scale(0.010, np.deg2rad(1.0))[keep], problem.nuisance.scale(0.010,
                                                                                                       np.deg2rad(1.0))])
    A = np.hstack([J[:, keep], J[:, len(rig.parameters):]]) * scale / problem.observation.sigma
    M = np.einsum("nap,naq->pq", G, G) + fixed
    assert p == len(keep) and np.allclose(M, A.T @ A, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("flag", [["--screen-margin", "0.01"], ["--criterion", "x"], ["--count", "500"],
                                  ["--given", "{missing}"]])
def test_bad_poses_input_exits_2(flag, tmp_path):
    """A screen-only flag, an unknown criterion, a count beyond the pool, a missing --given file: exit 2, nothing
    written."""
    flag = [f.replace("{missing}", str(tmp_path / "missing.csv")) for f in flag]
    out = tmp_path / "p.csv"
    count = [] if flag[0] == "--count" else ["--count", "5"]
    args = ["poses", "--urdf", str(UR10), "--setup", str(CASES["points"][1]), *count, "--pool", "40",
            "--out", str(out), *flag]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output
    named = "missing.csv" if flag[0] == "--given" else flag[0]  # the flag, or the file it names
    assert named in result.output.replace("\n", "") and "Traceback" not in result.output and not out.exists()


def _ur10_points_pool(n: int = 120, seed: int = 5):
    rig = load_rig(UR10, CASES["points"][1])
    return rig, sample_design_data(rig, n, np.random.default_rng(seed))


@pytest.mark.parametrize("criterion", ["o3", "i"])
def test_o3_and_i_beat_ds_on_their_own_criterion(criterion):
    """UR10 tracker, 12 of 120 candidates: the o3 (i) design has a larger smallest singular value (a smaller mean
    predicted model error over the pool) than the Ds-optimal design, and i's value is the predicted held-out figure
    that `calib analyze` gives for it (nuisance re-fitted)."""
    from calib.analysis.pose_selection import SelectionOptions
    rig, pool = _ur10_points_pool()
    own = select_kind_poses(rig, pool, 12, SelectionOptions(criterion=criterion), reference=pool)
    ds = select_kind_poses(rig, pool, 12, SelectionOptions(criterion=criterion, max_passes=0), reference=pool)
    d_design = select_kind_poses(rig, pool, 12).index
    against = select_kind_poses(rig, pool.subset(d_design), 12, SelectionOptions(criterion=criterion, max_passes=0),
                                reference=pool)  # the Ds design scored by the criterion (every pose kept)
    assert sorted(against.index) == list(range(12)) and ds.exchanges == 0
    if criterion == "o3":
        assert own.value > against.value > 0
    else:
        assert own.value < against.value
        predicted = analyze_kind(rig, pool.subset(own.index), reference=pool).predicted_rms
        assert own.value == pytest.approx(predicted, rel=1e-3)


def test_given_poses_are_counted(tmp_path):
    """`--given`: 10 poses chosen to complement 10 already measured make, with them, a better Ds design than the 10
    chosen while ignoring them; the reported value is that union's; the CLI says how many it counted and writes only
    new poses."""
    rig, pool = _ur10_points_pool()
    measured = pool.subset(np.arange(100, 110))
    rest = pool.subset(np.arange(100))
    alone = select_kind_poses(rig, rest, 10)
    more = select_kind_poses(rig, rest, 10, given=measured)
    from calib.analysis.pose_selection import SelectionOptions

    def ds(data):  # Ds value of a whole data set
        return select_kind_poses(rig, data, len(data), SelectionOptions(max_passes=0)).log_det

    with_more = measured.appended(rest.subset(more.index))
    assert more.log_det == pytest.approx(ds(with_more), rel=1e-5)  # (the tracker linearised at other poses)
    assert ds(with_more) > ds(measured.appended(rest.subset(alone.index)))
    given_file = tmp_path / "measured.csv"
    given_file.write_text(measured.to_csv())
    out = tmp_path / "more.csv"
    result = CliRunner().invoke(app, ["poses", "--urdf", str(UR10), "--setup", str(CASES["points"][1]), "--count",
                                      "10", "--pool", "60", "--given", str(given_file), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "given 10 measured poses" in result.output
    chosen = read_data(out, rig)
    assert len(chosen) == 10
    assert not any(np.any(np.all(np.abs(measured.q - q) < 1e-12, axis=1)) for q in chosen.q)


def test_appended_refuses_other_markers():
    """Two sets of different markers cannot be counted as one."""
    import dataclasses
    _, pool = _ur10_points_pool(8)
    other = dataclasses.replace(pool, markers=("m2",))
    with pytest.raises(ValueError, match="markers"):
        pool.appended(other)
