"""The typed run objects of `calib run`: the study's figures, their aggregation, and a calibration run's steps."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from calib.errors import InputError
from calib.measurements.kinds.laser_screen import laser_screen
from calib.measurements.simulation import simulate
from calib.model.noise import NoiseModel
from calib.report.results_json import SCHEMA, calibration_results, study_results
from calib.runs.kinds import KindRunOptions, split_data
from calib.runs.run import Run, calibrate_kind
from calib.runs.study import StudyRun, paper_study
from calib.study.figures import BeamStats, Share, Spread, StudyFigures, aggregate
from calib.study.trials import StudyOptions

SMALL = StudyOptions(seed=4, trials=2, n_poses=30, cases=(10, 30))


@pytest.fixture(scope="module")
def study(mybot) -> StudyRun:
    """Two trials of a small study on MyBot."""
    return paper_study(mybot, SMALL)


@pytest.fixture(scope="module")
def calibration(mybot) -> Run:
    """A calibration of laser spots from 60 simulated poses (Gaussian noise 0.5 mm), a quarter held out."""
    sim = simulate(mybot, 60, np.random.default_rng(8), errors="paper", noise=NoiseModel("gauss", 0.0005))
    return calibrate_kind(mybot, sim.measurements, KindRunOptions(test_fraction=0.25, seed=3))


def test_study_run_holds_typed_figures(study, mybot):
    """Every figure is a named, frozen field: one trial's numbers are floats; its cases are the options' cases."""
    assert isinstance(study.figures, StudyFigures) and study.aggregated and study.paper
    trial = study.trials[0].figures
    assert [c.n_calibration for c in trial.cases] == [10, 30]
    case = trial.case(10)
    stats = case.noisy["lm"].after.testing["l1"]
    assert isinstance(stats, BeamStats) and isinstance(stats.mean, float) and stats.mean > 0
    assert case.noise_free["lse"].max_abs_error < 1e-9 and case.noise_free["lse"].converged is True
    assert trial.case(30).noisy["lm"].after.testing["l1"].empty  # 30 of 30 poses calibrate: no testing set
    with pytest.raises(dataclasses.FrozenInstanceError):
        case.n_calibration = 3
    with pytest.raises(KeyError, match="10, 30"):
        trial.case(50)


def test_aggregate_is_mean_and_std_over_trials(study):
    """The aggregate's numbers are mean and std (ddof 0) of the trials', bools the fraction true, reasons sorted."""
    per_trial = [t.figures.case(10).noisy["ekf"].after.calibration["l2"].max for t in study.trials]
    agg = study.figures.case(10).noisy["ekf"].after.calibration["l2"].max
    assert isinstance(agg, Spread) and agg.n == 2
    assert agg.mean == pytest.approx(np.mean(per_trial), abs=1e-12) and agg.std == pytest.approx(np.std(per_trial))
    fit = study.figures.case(10).noise_free["lm"]
    assert isinstance(fit.converged, Share) and fit.converged.fraction_true == 1.0
    assert fit.stop_reason == tuple(sorted({t.figures.case(10).noise_free["lm"].stop_reason for t in study.trials}))
    with pytest.raises(ValueError, match="n_calibration"):
        aggregate([study.trials[0].figures.case(10), study.trials[0].figures.case(30)])


def test_study_json_is_written_from_the_run(study):
    """results.json keeps its keys: table2/3/4 per case, per method, per set, per beam; aggregate as mean/std/n."""
    doc = study_results(study)
    t0 = study.trials[0].figures.case(10)
    row = doc["trials"][0]["table4"]["10"]
    assert row["lm"]["testing"]["l1"]["mean"] == t0.noisy["lm"].after.testing["l1"].mean
    assert row["predicted"]["testing"]["l3"] == t0.predicted.testing["l3"]
    assert set(row["lse"]) == {"calibration", "testing", "iterations", "time_s", "converged", "stop_reason"}
    assert doc["trials"][0]["table2"]["30"]["testing"]["l1"]["mean"] is None  # empty set: null, not NaN
    assert set(doc["trials"][0]["table3"]["30"]["ekf"]) == {"iterations", "time_s", "converged", "stop_reason",
                                                            "max_abs_error"}
    agg = doc["aggregate"]["table4"]["10"]["lm"]["testing"]["l1"]["mean"]
    assert set(agg) == {"mean", "std", "n"} and agg["n"] == 2
    assert doc["aggregate"]["table3"]["10"]["lm"]["converged"] == {"fraction_true": 1.0}


def test_split_is_seeded_disjoint_and_complete(mybot):
    """The split covers every pose once, holds out round(fraction * n), and depends only on the seed."""
    data = simulate(mybot, 50, np.random.default_rng(1), errors="paper").measurements
    _, _, a = split_data(mybot, data, KindRunOptions(test_fraction=0.2, seed=7))
    _, _, b = split_data(mybot, data, KindRunOptions(test_fraction=0.2, seed=7))
    assert a == b and len(a.testing) == 10 and len(a.calibration_lines) == 40 and a.testing == tuple(sorted(a.testing))
    assert set(a.testing) <= set(range(50))
    assert split_data(mybot, data, KindRunOptions(test_fraction=0.2, seed=8))[2].testing != a.testing


def _row(run: Run, set_: str, model: str) -> dict:
    return next(f.figures for f in run.figures if f.set == set_ and f.model == model)


def test_calibration_run_steps_and_figures(calibration, mybot):
    """Laser spots run the common pipeline: the figures of each set are the spot distances per beam, recomputed
    here from the estimate one pose at a time; the JSON carries them per set, with σ and the split."""
    run = calibration
    assert run.converged and run.rejected_lines == () and run.kind == "spots"
    assert len(run.data) == 45 and len(run.test) == 15 and run.calibration.selection.gauge == ()
    doc = calibration_results(run)
    lines = run.split.testing_lines
    assert len(lines) == 15 and len(run.split.calibration_lines) == 45
    after, before = np.zeros((15, 3)), np.zeros((15, 3))
    for row, i in enumerate(range(len(run.test))):
        q = run.test.q[i:i + 1]
        predicted = laser_screen(run.base).spots(q, run.result.dk, check=False)[0]
        nominal = laser_screen(mybot).spots(q, check=False)[0]
        for beam in range(3):
            measured = run.test.spots[i, beam]
            after[row, beam] = math.hypot(*(measured - predicted[beam]))
            before[row, beam] = math.hypot(*(measured - nominal[beam]))
    cal, nominal = _row(run, "testing", "calibrated"), _row(run, "testing", "registration only")
    for beam, name in enumerate(mybot.frame_names):
        assert cal[f"{name}_mean_mm"] == pytest.approx(1e3 * after[:, beam].mean(), rel=1e-12)
        assert nominal[f"{name}_mean_mm"] == pytest.approx(1e3 * before[:, beam].mean(), rel=1e-12)
    assert cal["rms_mm"] == pytest.approx(1e3 * np.sqrt(np.mean(after**2)), rel=1e-12)
    assert cal["rms_mm"] < nominal["rms_mm"] / 10
    # σ from the residuals: Gaussian 0.5 mm; the held-out RMS against its Cramér–Rao prediction (45 spots: the
    # sample RMS has a relative spread of about 10 %)
    assert run.only.calibration.sigma_estimate.source == "evidence" and abs(run.only.calibration.sigma / 5e-4 - 1) < 0.15
    assert abs(cal["rms_mm"] / cal["predicted_rms_mm"] - 1) < 0.3, cal
    entry = next(iter(doc["sets"].values()))
    assert doc["schema"] == SCHEMA and entry["kind"] == "spots" and entry["sigma"]["source"] == "evidence"
    json_cal = next(f for f in entry["figures"] if f["set"] == "testing" and f["model"] == "calibrated")
    assert json_cal["l2_mean_mm"] == pytest.approx(1e3 * after[:, 1].mean(), rel=1e-12)
    assert doc["split"]["testing_lines"] == list(lines)
    assert {"method", "converged", "stop_reason", "sets", "outliers", "parameters", "split", "geometry"} <= set(doc)


@pytest.mark.parametrize("kwargs, key", [
    (dict(method="magic"), "method"),
    (dict(method="ekf", loss="huber"), "loss"),
    (dict(loss="tukey"), "loss"),
    (dict(sigma=-1.0), "sigma"),
    (dict(test_fraction=1.0), "test_fraction"),
])
def test_calibration_options_are_checked_when_built(kwargs, key):
    """Options that cannot run are refused at once, naming the option."""
    with pytest.raises(InputError) as err:
        KindRunOptions(**kwargs)
    assert err.value.key == key


def test_first_timed_fit_is_warm():
    """Table III's times exclude first-call set-up: in a fresh process the LM fit of 10 poses (the first one timed)
    takes less than six times the LM fit of 30 poses (without a warm-up it took about 20 times as long; the margin
    is for a loaded machine, where one fit can be slowed by the other processes)."""
    import json
    import subprocess
    import sys

    code = ("import json; from calib.model.bundled import mybot_urdf; from calib.model.rig import load_rig; "
            "from calib.study.trials import StudyOptions, run_trial; "
            "t = run_trial(load_rig(mybot_urdf()), 0, StudyOptions(n_poses=30, cases=(10, 30))); "
            "print(json.dumps([c.noise_free['lm'].time_s for c in t.figures.cases]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    t10, t30 = json.loads(out.stdout.splitlines()[-1])
    assert t10 < 6 * t30, (t10, t30)


def test_custom_selection_the_data_cannot_determine_is_refused(tmp_path):
    """points (TIAGo, FIGAROH's marker BL): arm_7_joint.theta is the marker offset's rotation, refused by name
    (exit 2 from the CLI); a local-model selection keeps its error model through the gauge's removal."""
    import logging
    from pathlib import Path

    from typer.testing import CliRunner

    from calib.analysis.gauge import without_gauge
    from calib.cli import app
    from calib.errors import IdentifiabilityError
    from calib.measurements.kinds import read_data
    from calib.model.rig import load_rig
    from calib.model.setup_file import parse_setup_text
    from calib.runs.kinds import fit

    logging.getLogger("calib").setLevel(logging.ERROR)  # the URDF's meshes are not shipped
    folder = Path(__file__).parent / "data" / "figaroh_tiago"
    text = (folder / "tiago.toml").read_text() + ('\n[parameters]\npreset = "custom"\nerror_model = "local"\n'
                                                  'estimate = ["arm_2_joint.beta", "arm_7_joint.theta"]\n')
    rig = load_rig(folder / "tiago_48_schunk.urdf", parse_setup_text(text, folder / "tiago.toml"))
    data = read_data(folder / "tiago_train_bl.csv", rig)
    with pytest.raises(IdentifiabilityError) as info:
        fit(rig, data)
    assert info.value.unidentifiable == ("arm_7_joint.theta",) and info.value.key == "parameters.estimate"
    assert without_gauge(rig).parameters.error_model == "local"
    setup = tmp_path / "tiago.toml"
    setup.write_text(text)
    result = CliRunner().invoke(app, ["run", "--urdf", str(folder / "tiago_48_schunk.urdf"), "--setup", str(setup),
                                      "--measurements", str(folder / "tiago_train_bl.csv"), "--out",
                                      str(tmp_path / "out")])
    assert result.exit_code == 2 and "arm_7_joint.theta" in result.output
    assert not (tmp_path / "out" / "results.json").exists()
