"""`calib run` with several measurement sets: NAME=FILE per set, figures per set, bad flags exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.measurements.dataset import write_measurements
from calib.measurements.stack import build_stack
from calib.model.bundled import mybot_urdf
from calib.model.setup_file import parse_setup_text
from calib.model.urdf import load_robot
from test_stack import TWO_SETS, two_set_data


def invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A two-set setup and its train and test files (one truth, 1 mm spots and 0.05 mm tracker noise)."""
    root = tmp_path_factory.mktemp("sets")
    stack = build_stack(load_robot(mybot_urdf()), parse_setup_text(TWO_SETS))
    dk = None
    for tag, n, seed in (("train", 20, 1), ("test", 8, 2)):
        dk, data = two_set_data(stack, n, np.random.default_rng(seed), 0.001, 0.00005, dk=dk)
        write_measurements(root / f"laser_{tag}.csv", data.sets["laser"])
        (root / f"tracker_{tag}.csv").write_text(data.sets["tracker"].to_csv())
    (root / "fused.toml").write_text(TWO_SETS)
    return root


def test_run_two_sets_writes_figures_per_set(files, tmp_path):
    """NAME=FILE per set (and per held-out set): results.json gives each set's kind, σ and figures."""
    out = tmp_path / "out"
    r = invoke("run", "--setup", files / "fused.toml", "--measurements", f"laser={files / 'laser_train.csv'}",
               "--measurements", f"tracker={files / 'tracker_train.csv'}", "--test", f"laser={files / 'laser_test.csv'}",
               "--out", out)
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "results.json").read_text())
    assert doc["sets"]["laser"]["kind"] == "spots" and doc["sets"]["tracker"]["kind"] == "points"
    assert doc["sets"]["laser"]["sigma"]["source"] == "evidence" and doc["prior_scale"]["rule"] == "evidence"
    assert doc["sets"]["tracker"]["sigma"]["value_m"] == pytest.approx(5e-5, rel=0.3)
    rows = {(f["set"], f["model"]): f["rms_mm"] for f in doc["sets"]["laser"]["figures"]}
    assert rows[("testing", "calibrated")] < 0.1 * rows[("testing", "registration only")]
    assert ("testing", "calibrated") not in {(f["set"], f["model"]) for f in doc["sets"]["tracker"]["figures"]}
    report = (out / "report.md").read_text()
    assert "Figures of set tracker (points)" in report
    assert (out / "mybot_calibrated.urdf").read_text() != mybot_urdf().read_text()
    # the schema's keys, and the report counts what results.json counts
    count = doc["parameter_count"]
    assert doc["schema"] == 1 and doc["sets"]["laser"]["test_poses"] > 0 == doc["sets"]["tracker"]["test_poses"]
    assert f"One vector of {count['estimated']} robot errors" in report and count["estimated"] == len(doc["parameters"])
    assert f"determine {count['rank']} independent combinations" in report
    assert count["rank"] == doc["gauge"]["rank_without_gauge"]


@pytest.mark.parametrize("args, words", [
    (("--measurements", "laser=L"), "no file for the set tracker"),
    (("--measurements", "laser=L", "--measurements", "tracker=T", "--measurements", "laser=L"), "twice"),
    (("--measurements", "L", "--measurements", "tracker=T"), "NAME=FILE once per set"),
    (("--measurements", "lazer=L", "--measurements", "tracker=T"), "'lazer' is not a measurement set"),
    (("--measurements", "laser=L", "--measurements", "tracker=T", "--test", "other=T"), "'other' is not"),
    (("--measurements", "laser=L", "--measurements", "tracker=T", "--test", "laser=L", "--test-fraction", "0.2"),
     "not both"),
    (("--measurements", "laser=L", "--measurements", "tracker=T", "--noise-sigma", "0.001"), "--noise-sigma"),
    (("--measurements", "laser=L", "--measurements", "tracker=T", "--trials", "3"), "--trials"),
    ((), "--measurements NAME=FILE once per set"),
])
def test_bad_set_flags_exit_2_naming_the_flag(files, tmp_path, args, words):
    """A set without its file, a set twice, a bare FILE, an unknown name, a flag that does not apply: exit 2."""
    args = [a.replace("=L", f"={files / 'laser_train.csv'}").replace("=T", f"={files / 'tracker_train.csv'}")
            for a in args]
    r = invoke("run", "--setup", files / "fused.toml", *args, "--out", tmp_path / "out")
    assert r.exit_code == 2, r.output
    assert words in " ".join(r.output.split()) and not (tmp_path / "out").exists()


def test_one_set_takes_a_bare_file_or_its_name(files, tmp_path):
    """With one set, --measurements FILE and --measurements NAME=FILE (NAME the kind) both work; another name does
    not."""
    setup = tmp_path / "one.toml"
    setup.write_text(TWO_SETS.split("[measurement.laser]")[0])
    for value in (files / "laser_train.csv", f"spots={files / 'laser_train.csv'}"):
        r = invoke("run", "--setup", setup, "--measurements", value, "--out", tmp_path / "out", "--force")
        assert r.exit_code == 0, r.output
    r = invoke("run", "--setup", setup, "--measurements", f"laser={files / 'laser_train.csv'}", "--out",
               tmp_path / "bad")
    assert r.exit_code == 2 and "not a measurement set" in " ".join(r.output.split())


def test_simulate_two_sets_then_run_reproduces_the_true_urdf(tmp_path):
    """`calib simulate` writes data.NAME.csv per set and one truth; `calib run` on noise-free sets gives a URDF
    whose laser frames match the true URDF's by plain FK at fresh poses to ~1e-9 m (measured: 1.2e-9 at most)."""
    from calib.analysis.frame_error import frame_positions
    from calib.measurements.simulation import sample_poses
    from calib.model.rig import load_rig

    setup = tmp_path / "fused.toml"
    setup.write_text(TWO_SETS)
    r = invoke("simulate", "--setup", setup, "--poses", 20, "--errors", "random", "--noise", 0, "--seed", 3,
               "--out", tmp_path / "data.csv")
    assert r.exit_code == 0, r.output
    truth = json.loads((tmp_path / "data.truth.json").read_text())
    assert truth["sets"]["tracker"]["file"] == "data.tracker.csv" and truth["sets"]["laser"]["kind"] == "spots"
    r = invoke("run", "--setup", setup, "--measurements", f"laser={tmp_path / 'data.laser.csv'}", "--measurements",
               f"tracker={tmp_path / 'data.tracker.csv'}", "--out", tmp_path / "out")
    assert r.exit_code == 0, r.output
    one = tmp_path / "one.toml"
    one.write_text(TWO_SETS.split("[measurement.laser]")[0])
    calibrated, true = (load_rig(path, one) for path in (tmp_path / "out" / "mybot_calibrated.urdf",
                                                         tmp_path / "data.truth.urdf"))
    q = sample_poses(true, 30, np.random.default_rng(7))
    zero = np.zeros(len(true.parameters))
    assert np.abs(frame_positions(calibrated, q, zero) - frame_positions(true, q, zero)).max() < 5e-9
    assert np.abs(frame_positions(true, q, zero) - frame_positions(load_rig(mybot_urdf(), one), q, zero)).max() > 1e-3


def test_simulate_refuses_a_noise_model_no_set_takes(tmp_path):
    """--noise gauss:... with sets that all add their measurement.sigma: exit 2 naming --noise, nothing written."""
    setup = tmp_path / "trackers.toml"
    setup.write_text('[measurement.a]\nkind = "points"\nmarkers = { m1 = "laser_module" }\n'
                     '[measurement.b]\nkind = "points"\nmarkers = { m2 = "link5" }\n')
    r = invoke("simulate", "--urdf", mybot_urdf(), "--setup", setup, "--noise", "gauss:0.001", "--out",
               tmp_path / "data.csv")
    assert r.exit_code == 2 and "--noise" in r.output and not list(tmp_path.glob("data*"))


def test_analyze_shows_each_set_alone_and_all_together(files, tmp_path):
    """`calib analyze` on two sets: the rank and the predicted held-out figure of each set alone and of both; the
    tracker alone leaves the base to its gauge, both together see all 34 errors and predict smaller held-out errors
    for each set than that set alone; the joint case is at the top of the JSON, as one set's analysis is."""
    out = tmp_path / "analysis.json"
    r = invoke("analyze", "--setup", files / "fused.toml", "--measurements", f"laser={files / 'laser_train.csv'}",
               "--measurements", f"tracker={files / 'tracker_train.csv'}", "--json", out)
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    cases = {c["case"]: c for c in doc["cases"]}
    assert list(cases) == ["laser", "tracker", "all"] and doc["case"] == "all" and doc["rank"] == cases["all"]["rank"]
    assert cases["all"]["rank"] == cases["laser"]["rank"] == 34 and cases["tracker"]["rank"] < 34
    assert cases["tracker"]["gauge"] and not cases["all"]["gauge"]
    assert doc["sets"]["tracker"] == {"kind": "points", "poses": 20, "file": str(files / "tracker_train.csv")}
    for name in ("laser", "tracker"):
        alone, both = (cases[c]["predicted_sets"][name]["held_out_rms_m"] for c in (name, "all"))
        assert 0 < both < 0.9 * alone, name
        assert name not in cases["tracker" if name == "laser" else "laser"]["predicted_sets"]
    assert cases["laser"]["predicted"]["held_out_rms_m"] == cases["laser"]["predicted_sets"]["laser"]["held_out_rms_m"]
    text = " ".join(r.output.split())
    assert "all together: measurement sets laser (spots) + tracker (points) together" in text
    assert f"laser {1e3 * cases['all']['predicted_sets']['laser']['held_out_rms_m']:.4g} mm" in text


def test_analyze_two_sets_full_and_base_setup(files, tmp_path):
    """--full analyses the union's generic model (every origin's six errors) and --base-setup writes a setup of both
    sets that estimates the joint base set: built again, its selection is that base set."""
    base = tmp_path / "base.toml"
    r = invoke("analyze", "--setup", files / "fused.toml", "--full", "--poses", 30, "--json", tmp_path / "a.json",
               "--base-setup", base)
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "a.json").read_text())
    assert doc["n_candidates"] > 34 and len(doc["base_parameters"]) == doc["rank"] < doc["n_candidates"]
    from calib.model.setup_file import load_setup
    stack = build_stack(load_robot(mybot_urdf()), load_setup(base))
    assert stack.names == ("laser", "tracker") and stack.parameters.names == tuple(doc["base_parameters"])


def test_show_draws_every_set(files, tmp_path):
    """`calib show` on a setup of two sets: simulated poses of each, or their files with the results of a run of
    both (each set's calibrated figure as the run's); --calibrated-urdf (one rig) exits 2 naming the sets."""
    r = invoke("show", "--setup", files / "fused.toml", "--poses", 3, "--html", tmp_path / "sim.html")
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert any(line.startswith("laser: ") for line in lines) and any(line.startswith("tracker: ") for line in lines)
    assert (tmp_path / "sim.html").stat().st_size > 0
    sets = ("--measurements", f"laser={files / 'laser_train.csv'}", "--measurements",
            f"tracker={files / 'tracker_train.csv'}")
    r = invoke("run", "--setup", files / "fused.toml", *sets, "--out", tmp_path / "out")
    assert r.exit_code == 0, r.output
    r = invoke("show", "--setup", files / "fused.toml", *sets, "--results", tmp_path / "out" / "results.json",
               "--html", tmp_path / "fit.html")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    rms = {(f["set"], f["model"]): f["rms_mm"] for f in doc["sets"]["tracker"]["figures"]}
    assert f"tracker: calibrated model: RMS marker position error {rms[('calibration', 'calibrated')]:.3f} mm" in r.output
    r = invoke("show", "--setup", files / "fused.toml", "--calibrated-urdf", tmp_path / "out" / "mybot_calibrated.urdf",
               "--html", tmp_path / "urdf.html")
    assert r.exit_code == 2 and "laser, tracker" in " ".join(r.output.split()) and not (tmp_path / "urdf.html").exists()


def test_test_fraction_holds_out_poses_of_every_set(files, tmp_path):
    """--test-fraction 0.25 holds out a quarter of each set's poses (seeded): each set gets a held-out row."""
    r = invoke("run", "--setup", files / "fused.toml", "--measurements", f"laser={files / 'laser_train.csv'}",
               "--measurements", f"tracker={files / 'tracker_train.csv'}", "--test-fraction", 0.25,
               "--out", tmp_path / "out")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    for s in doc["sets"].values():
        poses = {(f["set"], f["model"]): f["poses"] for f in s["figures"]}
        assert poses[("calibration", "calibrated")] == 15 and poses[("testing", "calibrated")] == 5


@pytest.mark.parametrize("args, words", [
    (("--measurements", "L"), "NAME=FILE once per set"),
    (("--measurements", "lazer=L", "--measurements", "tracker=T"), "'lazer' is not a measurement set"),
    (("--measurements", "laser=L"), "no file for the set tracker"),
    (("--measurements", "laser=L", "--measurements", "tracker=T", "--poses", "5"), "--poses"),
    (("--measurements", "laser=L", "--measurements", "tracker=T", "--seed", "2"), "--seed"),
    (("--measurements", "laser=missing.csv", "--measurements", "tracker=T"), "missing.csv"),
])
def test_analyze_two_sets_bad_input_exits_2(files, tmp_path, args, words):
    """`calib analyze` on two sets: a bare FILE, an unknown set, a set without its file, --poses or --seed with the
    files, a missing file: exit 2 naming the flag or the file, no JSON written."""
    args = [a.replace("=L", f"={files / 'laser_train.csv'}").replace("=T", f"={files / 'tracker_train.csv'}")
            .replace("missing.csv", str(tmp_path / "missing.csv")) for a in args]
    r = invoke("analyze", "--setup", files / "fused.toml", *args, "--json", tmp_path / "a.json")
    assert r.exit_code == 2, r.output
    assert words in " ".join(r.output.split()) and "Traceback" not in r.output and not (tmp_path / "a.json").exists()


def test_a_stack_of_one_set_draws_that_sets_own_scene():
    """`calib show`'s one path: build_scene on a stack of one set and its SetsData gives the scene of the rig and
    its data (same summary, same marks, same poses), with the same calibration drawn."""
    from calib.measurements.simulated import simulate_data
    from calib.measurements.stack import RigStack, SetsData
    from calib.model.rig import load_rig
    from calib.model.urdf_writer import calibrated_urdf
    from calib.viz.scene import build_scene

    rig = load_rig(mybot_urdf())
    sim = simulate_data(rig, 4, np.random.default_rng(3))
    urdf = calibrated_urdf(rig, sim.dk_true)
    one = build_scene(rig, sim.one.data, sim.dk_true, calibrated_urdf=urdf)
    stacked = build_scene(RigStack.of(rig), SetsData(dict(sim.data.sets)), sim.dk_true, calibrated_urdf=urdf)
    assert stacked.view.summary == one.view.summary and np.array_equal(stacked.q, one.q)
    assert [m.path for m in stacked.view.marks] == [m.path for m in one.view.marks]
    assert stacked.view.rms == one.view.rms and stacked.view.rms["calibrated"] < stacked.view.rms["nominal"]


ON_L1 = TWO_SETS.replace('markers = { m1 = "laser_module" }', 'markers = { m1 = "l1" }')
"""Two sets whose chains end at different links: the spots at the module, the tracker's marker on l1 below it."""


def test_a_subset_of_sets_ending_at_different_links_is_a_stack_of_its_own():
    """`RigStack.subset`: the origins, labels and selection of its sets alone (none of another set's chain only);
    and every set's rig selects every name of the union on its chain (the module errors move l1 too)."""
    stack = build_stack(load_robot(mybot_urdf()), parse_setup_text(ON_L1))
    laser, tracker = stack.rigs["laser"], stack.rigs["tracker"]
    assert "l1_joint" in [o.joint for o in stack.origins] and "l1_joint" not in [o.joint for o in laser.origins]
    assert set(tracker.parameters.names) >= {n for n in laser.parameters.names}  # lm.* is on l1's chain
    for name, rig in stack.rigs.items():
        one = stack.subset((name,))
        assert [o.joint for o in one.origins] == [o.joint for o in rig.origins]
        assert len(one._labels) == len(one.origins) and set(one.parameters.names) == set(rig.parameters.names)
    assert len(set(stack._labels)) == len(stack._labels)  # two chains' last origins: one label each


def test_analyze_poses_and_run_on_sets_ending_at_different_links(tmp_path):
    """`calib analyze` (text and --json), `calib poses` and `calib run` on the spots and a marker on l1."""
    setup = tmp_path / "l1.toml"
    setup.write_text(ON_L1)
    r = invoke("analyze", "--setup", setup, "--poses", 20, "--json", tmp_path / "a.json")
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert "case rank laser [mm] tracker [mm]" in text and "l1_joint" in text
    doc = json.loads((tmp_path / "a.json").read_text())
    assert [c["case"] for c in doc["cases"]] == ["laser", "tracker", "all"]
    assert all(c["predicted_sets"] for c in doc["cases"])
    r = invoke("poses", "--setup", setup, "--count", 8, "--pool", 60, "--out", tmp_path / "p.csv")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "p.laser.csv").exists() and (tmp_path / "p.tracker.csv").exists()
    r = invoke("simulate", "--setup", setup, "--poses", 20, "--errors", "random", "--seed", 1, "--out", tmp_path / "d.csv")
    assert r.exit_code == 0, r.output
    r = invoke("run", "--setup", setup, "--measurements", f"laser={tmp_path / 'd.laser.csv'}",
               "--measurements", f"tracker={tmp_path / 'd.tracker.csv'}", "--out", tmp_path / "out")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    rows = {(f["set"], f["model"]): f["rms_mm"] for f in doc["sets"]["tracker"]["figures"]}
    assert rows[("calibration", "calibrated")] < 0.1 * rows[("calibration", "registration only")]
