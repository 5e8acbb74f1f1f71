"""Pose selection: the candidate pool, the criteria, greedy + exchange, pose files and the poses CLI."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.analysis import exchange as _design
from calib.cli import app
from calib.errors import InputError
from calib.estimators import Prior
from calib.files import OutputExists
from calib.analysis.pose_selection import (PoolOptions, SelectionOptions, candidate_pool, design_value, information_blocks,
                         prior_information, reference_weight, select_poses, without_poses)
from calib.measurements.dataset import MeasurementSet, read_poses, write_poses
from calib.measurements.kinds.laser_screen import laser_screen


@pytest.fixture(scope="module")
def pool(mybot):
    return candidate_pool(mybot, np.random.default_rng(11), PoolOptions(size=300))


@pytest.fixture(scope="module")
def reference(mybot):
    return candidate_pool(mybot, np.random.default_rng(12), PoolOptions(size=150, robust_sigmas=0.0))


def logdet(rig, q) -> float:
    return design_value(rig, q, SelectionOptions(criterion="d"))


# ------------------------------------------------------------------ the pool
def test_pool_is_measurable_with_margins(mybot):
    """Pool poses are measurable, keep the screen margin and the joint-limit margin."""
    opts = PoolOptions(size=200, screen_margin=0.2, limit_margin=0.05, robust_sigmas=0.0)
    q = candidate_pool(mybot, np.random.default_rng(0), opts)
    assert q.shape == (200, 7) and np.all(laser_screen(mybot).measurable(q))
    lo, hi = laser_screen(mybot).screen.bounds[:, 0] + 0.2, laser_screen(mybot).screen.bounds[:, 1] - 0.2
    spots = laser_screen(mybot).spots(q)
    assert np.all((spots >= lo) & (spots <= hi))
    ranges = mybot.sampling_ranges
    assert np.all(q >= ranges[:, 0] + 0.05) and np.all(q <= ranges[:, 1] - 0.05)


def test_robust_pool_survives_the_actual_errors(mybot):
    """With the 2-sigma prior margin, far fewer pool poses are lost by the actual (paper-error) robot."""
    dk = mybot.parameters.paper_errors()
    plain = candidate_pool(mybot, np.random.default_rng(1), PoolOptions(size=1000, robust_sigmas=0.0))
    robust = candidate_pool(mybot, np.random.default_rng(1), PoolOptions(size=1000))
    lost_plain, lost_robust = np.mean(~laser_screen(mybot).measurable(plain, dk)), np.mean(~laser_screen(mybot).measurable(robust, dk))
    assert lost_robust < 0.3 * lost_plain and lost_robust < 0.02


def test_impossible_margins_are_refused(mybot):
    """A margin that leaves no measurable area is an InputError, not an endless loop."""
    with pytest.raises(InputError):
        candidate_pool(mybot, np.random.default_rng(0), PoolOptions(size=10, screen_margin=2.0))


# ------------------------------------------------------------------ criteria: fast updates vs direct
def test_rank_update_scores_match_direct_evaluation(mybot, pool, reference):
    """The determinant-lemma and Woodbury scores equal log det and -tr(W M⁻¹) computed directly."""
    opts = SelectionOptions()
    G = information_blocks(mybot, pool[:40], opts)
    M0 = _design.information(G, np.arange(6), prior_information(mybot, None, opts))
    W = reference_weight(mybot, reference, opts)
    allowed = np.ones(len(G), dtype=bool)
    allowed[:6] = False
    d = _design.DOptimal().scores(M0, G, allowed)
    i = _design.IOptimal(W).scores(M0, G, allowed)
    for k in (6, 17, 39):
        M = M0 + G[k].T @ G[k]
        assert d[k] == pytest.approx(np.linalg.slogdet(M)[1], rel=1e-10)
        assert i[k] == pytest.approx(-np.trace(np.linalg.solve(M, W)), rel=1e-8)
    assert np.all(np.isneginf(d[:6])) and np.all(np.isneginf(i[:6]))


# ------------------------------------------------------------------ selection
def test_selection_beats_random_log_det(mybot, pool):
    """D-optimal selection of 12 poses has a larger log det than any of 30 random 12-subsets of the pool."""
    sel = select_poses(mybot, pool, 12)
    rng = np.random.default_rng(0)
    best_random = max(logdet(mybot, pool[rng.choice(len(pool), 12, replace=False)]) for _ in range(30))
    assert sel.value == pytest.approx(logdet(mybot, sel.q), rel=1e-9)
    assert sel.value > best_random + 5.0


@pytest.mark.parametrize("criterion", ["d", "o3", "i"])
def test_exchange_is_not_worse_than_greedy(mybot, pool, reference, criterion):
    """Exchange passes only improve the greedy design, monotonically; max_passes=0 is the greedy design."""
    opts = SelectionOptions(criterion=criterion)
    sel = select_poses(mybot, pool, 10, opts, reference=reference)
    better = (lambda a, b: a <= b + 1e-12) if criterion == "i" else (lambda a, b: a >= b - 1e-12)
    assert all(better(b, a) for a, b in zip(sel.history, sel.history[1:]))
    assert better(sel.value, sel.greedy_value)
    greedy = select_poses(mybot, pool, 10, SelectionOptions(criterion=criterion, max_passes=0), reference=reference)
    assert greedy.stop_reason == "greedy_only" and better(greedy.value, greedy.greedy_value)
    assert greedy.greedy_value == pytest.approx(sel.greedy_value) and better(sel.value, greedy.value)
    assert len(set(sel.index.tolist())) == 10


def test_o1_selects_like_d(mybot, pool):
    """O1 is monotone in log det for a fixed N, so it picks the same poses as D-optimality."""
    d = select_poses(mybot, pool, 8)
    o1 = select_poses(mybot, pool, 8, SelectionOptions(criterion="o1"))
    assert sorted(d.index.tolist()) == sorted(o1.index.tolist())
    assert o1.value == pytest.approx(design_value(mybot, o1.q, SelectionOptions(criterion="o1")))


def test_i_optimal_wins_its_own_criterion(mybot, pool, reference):
    """The I-optimal design predicts a smaller workspace spot variance than the D-optimal one and random poses."""
    opts = SelectionOptions(criterion="i")
    i_sel = select_poses(mybot, pool, 12, opts, reference=reference)
    d_sel = select_poses(mybot, pool, 12)
    assert i_sel.value < design_value(mybot, d_sel.q, opts, reference=reference)
    assert i_sel.value < design_value(mybot, pool[:12], opts, reference=reference)
    with pytest.raises(InputError, match="reference"):
        select_poses(mybot, pool, 5, opts)


def test_bayesian_design_with_fewer_poses_than_needed(mybot, pool):
    """With the prior, 3 poses (18 rows < 34 parameters) still give a finite, improvable design."""
    prior = Prior.from_spec(mybot)
    sel = select_poses(mybot, pool, 3, prior=prior)
    assert np.isfinite(sel.log_det) and sel.log_det > design_value(mybot, pool[:3], prior=prior)


def test_count_is_checked(mybot, pool):
    """count must be within 1..pool size."""
    with pytest.raises(InputError):
        select_poses(mybot, pool, 0)
    with pytest.raises(InputError):
        select_poses(mybot, pool[:5], 6)


# ------------------------------------------------------------------ pose files and CLI
def test_pose_file_round_trip(mybot, pool, tmp_path):
    """write_poses / read_poses round-trip exactly; the header is the joint names; no silent overwrite."""
    path = tmp_path / "poses.csv"
    write_poses(path, mybot, pool[:5], comments=["five poses"])
    text = path.read_text().splitlines()
    assert text[0] == "# five poses" and text[1] == ",".join(mybot.joint_names)
    np.testing.assert_array_equal(read_poses(path, mybot), pool[:5])
    with pytest.raises(OutputExists):
        write_poses(path, mybot, pool[:5])


def test_cli_poses_matches_api(mybot, tmp_path):
    """`calib poses --count 8 --out F` writes the poses select_poses() chooses from the same seeded pool."""
    out = tmp_path / "chosen.csv"
    args = ["poses", "--count", "8", "--pool", "300", "--reference", "100", "--seed", "4", "--out", str(out)]
    result = CliRunner().invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    rng = np.random.default_rng(4)
    pool = candidate_pool(mybot, rng, PoolOptions(size=300))
    expected = select_poses(mybot, pool, 8)
    np.testing.assert_array_equal(read_poses(out, mybot), expected.q)
    assert np.all(laser_screen(mybot).measurable(read_poses(out, mybot)))
    again = CliRunner().invoke(app, args, catch_exceptions=False)
    assert again.exit_code == 2  # refuses to overwrite without --force
    bad = CliRunner().invoke(app, ["poses", "--count", "3", "--criterion", "x"], catch_exceptions=False)
    assert bad.exit_code == 2


def test_cli_poses_file_is_the_joint_columns_and_reproducible(mybot, tmp_path):
    """One set of spots: the file is a pose file (comments, then the joint names, then one row of joint values per
    pose, no spot columns), it records the pool's options, and the same seed writes the same poses."""
    args = ["poses", "--count", "6", "--pool", "200", "--seed", "7"]
    for name in ("a.csv", "b.csv"):
        result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / name)], catch_exceptions=False)
        assert result.exit_code == 0, result.output
    lines = (tmp_path / "a.csv").read_text().splitlines()
    rows = [line for line in lines if not line.startswith("#")]
    assert rows[0] == ",".join(mybot.joint_names) and len(rows) == 7
    assert "--seed 7 --pool 200 --limit-margin 0 --screen-margin 0 --robust-sigmas 2" in lines[0]
    np.testing.assert_array_equal(read_poses(tmp_path / "a.csv", mybot), read_poses(tmp_path / "b.csv", mybot))


def test_cli_given_and_exclude_replace_lost_poses(mybot, tmp_path):
    """`--given` (a pose file, or a measurement file with its spots) and `--exclude`: the replacements are the
    poses select_poses() chooses from the same pool without the excluded poses, given the measured ones; none of
    them was excluded; the report counts the given poses."""
    chosen = tmp_path / "chosen.csv"
    base = ["poses", "--pool", "300", "--seed", "4"]
    assert CliRunner().invoke(app, [*base, "--count", "8", "--out", str(chosen)]).exit_code == 0
    q = read_poses(chosen, mybot)
    measured = tmp_path / "measured.csv"
    write_poses(measured, mybot, q[:5])
    spots_file = tmp_path / "spots.csv"
    spots_file.write_text(MeasurementSet(mybot.joint_names, mybot.frame_names, q[:5],
                                         laser_screen(mybot).spots(q[:5])).to_csv())
    pool = without_poses(candidate_pool(mybot, np.random.default_rng(4), PoolOptions(size=300)), q)
    expected = select_poses(mybot, pool, 3, given=q[:5]).q
    for given in (measured, spots_file):
        out = tmp_path / f"more_{given.stem}.csv"
        result = CliRunner().invoke(app, [*base, "--count", "3", "--given", str(given), "--exclude", str(chosen),
                                          "--out", str(out)])
        assert result.exit_code == 0, result.output
        assert "given 5 measured poses" in result.output
        more = read_poses(out, mybot)
        np.testing.assert_array_equal(more, expected)
        assert not any(np.any(np.all(np.abs(q - row) < 1e-12, axis=1)) for row in more)


def test_cli_warns_when_the_poses_cannot_determine_every_parameter(tmp_path):
    """3 poses (18 rows) cannot determine MyBot's 34 parameters: a warning with the rank and the way out (--prior);
    with --prior, none."""
    args = ["poses", "--count", "3", "--pool", "100", "--seed", "2"]
    plain = CliRunner().invoke(app, args)
    assert plain.exit_code == 0, plain.output
    text = " ".join(plain.output.split())
    assert "warning: these poses cannot determine every parameter (rank 18 of 34" in text and "--prior" in text
    prior = CliRunner().invoke(app, [*args, "--prior"])
    assert prior.exit_code == 0 and "warning" not in prior.output, prior.output


@pytest.mark.parametrize("criterion", ["d", "o3", "i"])
def test_common_selection_is_as_good_as_select_poses(mybot, criterion):
    """select_set_poses on one set of spots (what `calib poses` runs) against select_poses on the same 300
    candidates and the same reference, 12 poses: the same design for d, and for o3 and i a design at least as good
    on the criterion itself."""
    from calib.analysis.design_analysis import candidate_sets
    from calib.analysis.set_pose_selection import select_set_poses
    from calib.measurements.kinds import spots
    from calib.measurements.stack import RigStack, SetsData

    stack = RigStack.of(mybot)
    name = stack.names[0]
    pool = candidate_sets(stack, 300, np.random.default_rng(21))
    q = pool.sets[name].q
    np.testing.assert_array_equal(q, candidate_pool(mybot, np.random.default_rng(21), PoolOptions(size=300)))
    ref_q = candidate_pool(mybot, np.random.default_rng(22), PoolOptions(size=150, robust_sigmas=0.0))
    ref = SetsData({name: spots.simulate_set(mybot, ref_q, np.zeros(len(mybot.parameters)), None, False)[0]})
    opts = SelectionOptions(criterion=criterion)
    old = select_poses(mybot, q, 12, opts, reference=ref_q)
    new = select_set_poses(stack, pool, 12, opts, reference=ref)
    value = design_value(mybot, q[new.index], opts, reference=ref_q)
    assert value == pytest.approx(new.value, rel=1e-6)  # both report the criterion the same way
    if criterion == "d":
        np.testing.assert_array_equal(np.sort(new.index), np.sort(old.index))
    elif criterion == "o3":
        assert value >= old.value * (1 - 1e-9)
    else:
        assert value <= old.value * (1 + 1e-9)
