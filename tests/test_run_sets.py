"""One run for one set and for several: `calib run` on two sets with --reject, --prior, --plots and --method lse
writes every output and each set's block; every method on two sets; the scene of several sets draws every set's
marks."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.analysis.frame_error import frame_positions
from calib.cli import app
from calib.measurements.dataset import write_measurements
from calib.measurements.kinds import read_data
from calib.measurements.simulation import sample_poses
from calib.measurements.stack import RigStack, SetsData, build_stack
from calib.model.bundled import mybot_urdf
from calib.model.rig import load_rig
from calib.model.setup_file import parse_setup_text
from calib.model.urdf import load_robot
from test_stack import OFFSET, TRACKER, TWO_SETS, two_set_data

MOVED = (3, 11)
"""Tracker poses moved by 3 mm along x (60 σ of the tracker's 0.05 mm): the outliers --reject must drop."""


def invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def fused(tmp_path_factory):
    """One truth; 15 spots poses (0.5 mm) to calibrate and 6 to hold out, 15 tracker poses (0.05 mm) with two
    outliers; `calib run` on both sets with --reject --prior --plots --method lse (Gauss-Newton: the batch EKF
    reaches the same estimate, test_every_method_reaches_lms_estimate_on_two_sets, in ~250 iterations a fit, 20 s
    for the six fits of this run)."""
    root = tmp_path_factory.mktemp("fused")
    stack = build_stack(load_robot(mybot_urdf()), parse_setup_text(TWO_SETS))
    dk, train = two_set_data(stack, 15, np.random.default_rng(4), 0.0005, 0.00005)
    _, test = two_set_data(stack, 6, np.random.default_rng(5), 0.0005, 0.00005, dk=dk)
    tracker = train.sets["tracker"]
    points = np.array(tracker.points, dtype=float)
    points[list(MOVED), :, 0] += 0.003
    (root / "tracker.csv").write_text(dataclasses.replace(tracker, points=points).to_csv())
    tracker = read_data(root / "tracker.csv", stack.rigs["tracker"])  # with its file lines
    write_measurements(root / "laser.csv", train.sets["laser"])
    write_measurements(root / "laser_test.csv", test.sets["laser"])
    (root / "fused.toml").write_text(TWO_SETS)
    out = root / "out"
    r = invoke("run", "--setup", root / "fused.toml", "--measurements", f"laser={root / 'laser.csv'}",
               "--measurements", f"tracker={root / 'tracker.csv'}", "--test", f"laser={root / 'laser_test.csv'}",
               "--reject", "--prior", "--plots", "--method", "lse", "--out", out)
    assert r.exit_code == 0, r.output
    return stack, dk, tracker, out


def test_the_run_writes_every_output_of_a_one_set_run(fused):
    _, _, _, out = fused
    assert {p.name for p in out.iterdir()} == {"report.md", "results.json", "scene.html", "parameters.png",
                                               "mybot_calibrated.urdf", "mybot_calibrated.toml"}
    doc = json.loads((out / "results.json").read_text())
    assert doc["method"] == "lse" and doc["prior"] is True and doc["converged"] is True
    assert set(doc["sets"]) == {"laser", "tracker"}
    for s in doc["sets"].values():
        assert {"kind", "sigma", "figures", "split", "outliers", "geometry", "placements"} <= set(s)
        assert s["geometry"]["frame"]


def test_reject_drops_exactly_the_moved_tracker_poses(fused):
    """Each set's poses are tested against its own σ: the two moved tracker poses go, no spots pose does."""
    _, _, tracker, out = fused
    doc = json.loads((out / "results.json").read_text())
    lines = [int(tracker.lines[i]) for i in MOVED]
    assert doc["sets"]["tracker"]["split"]["rejected_lines"] == lines
    assert doc["sets"]["tracker"]["outliers"]["rejected_lines"] == lines
    assert doc["sets"]["laser"]["split"]["rejected_lines"] == []
    assert doc["sets"]["tracker"]["poses"] == 13 and doc["sets"]["laser"]["poses"] == 15
    # the σ of the kept tracker poses is the tracker's noise, not inflated by the outliers
    assert doc["sets"]["tracker"]["sigma"]["value_m"] == pytest.approx(5e-5, rel=0.35)
    assert doc["sets"]["laser"]["sigma"]["value_m"] == pytest.approx(5e-4, rel=0.35)


def test_the_fused_estimate_recovers_the_truth(fused):
    """The calibrated URDF's laser frames are within 1 mm RMS of the true robot's at fresh poses (nominal: > 10 mm);
    the tracker's estimated pose and marker offset are the simulated ones."""
    stack, dk, _, out = fused
    one = out.parent / "one.toml"
    one.write_text(TWO_SETS.split("[measurement.laser]")[0])
    nominal = load_rig(mybot_urdf(), one)
    calibrated = load_rig(out / "mybot_calibrated.urdf", one)
    q = sample_poses(nominal, 30, np.random.default_rng(7))
    zero = np.zeros(len(nominal.parameters))
    true = frame_positions(nominal, q, stack.split(dk)["laser"])
    after = np.sqrt(np.mean(np.sum((frame_positions(calibrated, q, zero) - true) ** 2, axis=-1)))
    before = np.sqrt(np.mean(np.sum((frame_positions(nominal, q, zero) - true) ** 2, axis=-1)))
    assert after < 1e-3 and before > 1e-2, (after, before)
    geo = json.loads((out / "results.json").read_text())["sets"]["tracker"]["geometry"]
    np.testing.assert_allclose(geo["root_M_tracker"], TRACKER, atol=2e-3)
    np.testing.assert_allclose(geo["offsets"]["m1"], OFFSET[0], atol=1e-3)


def test_report_words_are_results_numbers(fused):
    _, _, tracker, out = fused
    doc = json.loads((out / "results.json").read_text())
    report = " ".join((out / "report.md").read_text().split())
    count = doc["parameter_count"]
    assert f"One vector of {count['estimated']} robot errors" in report
    assert f"determine {count['rank']} independent combinations" in report
    for name, s in doc["sets"].items():
        assert f"Set `{name}`: σ = {1e3 * s['sigma']['value_m']:.4g} mm" in report
        assert f"Figures of set {name} ({s['kind']})" in report
    lines = ", ".join(str(int(tracker.lines[i])) for i in MOVED)
    assert f"Rejected poses (file lines): {lines}." in report
    rows = {(f["set"], f["model"]): f for f in doc["sets"]["laser"]["figures"]}
    held = rows[("testing", "calibrated")]
    assert held["rms_mm"] < 0.1 * rows[("testing", "registration only")]["rms_mm"]
    assert f"| testing | calibrated | 6 | {held['rms_mm']:.4g} |" in report


def test_the_scene_of_two_sets_draws_both_at_their_own_poses(fused):
    """build_scene on a stack: each set's marks under its name, in the spots' screen frame; a set's moving marks
    are its own scene's at its poses and hidden (NaN) at the other set's; the poses one set after the other."""
    from calib.measurements.kinds.marks import Marker, Segments, Spheres
    from calib.viz.draw import HIDDEN, hidden_where_unknown
    from calib.viz.scene import build_scene

    stack, dk, tracker, _ = fused
    rng = np.random.default_rng(4)
    _, data = two_set_data(stack, 4, rng)
    scene = build_scene(stack, data, dk, calibrated_urdf=mybot_urdf().read_text())
    own = {name: build_scene(stack.rigs[name], data.sets[name], stack.split(dk)[name],
                             calibrated_urdf=mybot_urdf().read_text()) for name in stack.names}
    assert scene.n_poses == 8 and {m.path.split("/")[0] for m in scene.marks} == {"laser", "tracker"}
    frame = own["laser"].view.scene_M_root
    np.testing.assert_allclose(scene.view.scene_M_root, frame)
    measured = next(m for m in own["tracker"].marks if isinstance(m, Spheres))  # static: every pose, moved
    np.testing.assert_allclose(scene.mark(f"tracker/{measured.path}").points,
                               measured.points @ frame[:3, :3].T + frame[:3, 3], atol=1e-12)
    for kind in (Marker, Segments):  # animated: the spots' own at the 4 spots poses, hidden at the tracker's
        mark = next(m for m in own["laser"].marks if isinstance(m, kind))
        merged = scene.mark(f"laser/{mark.path}")
        for field in ("points", "a", "b"):
            if hasattr(mark, field):
                np.testing.assert_allclose(getattr(merged, field)[:4], getattr(mark, field), atol=1e-12)
                assert np.isnan(getattr(merged, field)[4:]).all()
    np.testing.assert_allclose(scene.q[4:], data.sets["tracker"].q)
    T = hidden_where_unknown(np.stack([np.eye(4), np.full((4, 4), np.nan)]))
    np.testing.assert_array_equal(T, np.stack([np.eye(4), HIDDEN]))


def test_one_set_is_a_stack_of_one(fused):
    """RigStack.of(rig): the set named after its kind, the rig's own selection and origins."""
    stack, _, _, _ = fused
    rig = load_rig(mybot_urdf())
    one = RigStack.of(rig)
    assert one.names == ("spots",) and one.parameters is rig.parameters and one.rigs["spots"] is rig
    assert len(SetsData({"spots": None}).sets) == 1


@pytest.mark.parametrize("method", ["lse", "ekf"])
def test_every_method_reaches_lms_estimate_on_two_sets(fused, method):
    """Gauss-Newton and the batch EKF on the stacked sets reach LM's MAP estimate (prior included, its scale λ
    chosen from the data) at the same σ per set; with σ estimated, each set's σ is LM's to the rule's 1 % stopping
    tolerance (LM starts from σ re-estimated within its first run, the others from the setup's)."""
    from calib.runs.kinds import KindRunOptions
    from calib.runs.run import calibrate

    stack, dk, _, _ = fused
    _, data = two_set_data(stack, 10, np.random.default_rng(11), 0.0005, 0.00005, dk=dk)
    lm = calibrate(stack, data, KindRunOptions(fixed_sigma=True))
    other = calibrate(stack, data, KindRunOptions(method=method, fixed_sigma=True))
    assert lm.converged and other.converged
    assert other.calibration.prior_scale.value == pytest.approx(lm.calibration.prior_scale.value, rel=1e-6)
    np.testing.assert_allclose(other.result.estimate, lm.result.estimate, rtol=0, atol=1e-6 * np.abs(lm.result.estimate).max())
    lm, other = calibrate(stack, data), calibrate(stack, data, KindRunOptions(method=method))
    for name in stack.names:
        assert other.sets[name].calibration.sigma == pytest.approx(lm.sets[name].calibration.sigma, rel=0.03)
        assert other.sets[name].calibration.sigma_estimate.source == "evidence"


@pytest.mark.parametrize("options", [{"method": "online-ekf"}, {"loss": "huber"}])
def test_online_ekf_and_a_robust_loss_run_on_two_sets(fused, options):
    from calib.runs.kinds import KindRunOptions
    from calib.runs.run import calibrate

    stack, dk, _, _ = fused
    _, data = two_set_data(stack, 10, np.random.default_rng(11), 0.0005, 0.00005, dk=dk)
    lm = calibrate(stack, data)
    run = calibrate(stack, data, KindRunOptions(**options))
    assert run.converged and set(run.sets) == {"laser", "tracker"}
    # within a few σ of LM's estimate on every robot error
    gap = np.abs(run.result.dk - lm.result.dk) / lm.result.std[: len(lm.result.dk)]
    assert gap.max() < 5, gap.max()
