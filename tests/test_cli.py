"""The command line end to end, through typer's CliRunner."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.bundled import example_robot_data_dir
from calib.measurements.dataset import read_measurements
from calib.model.rig import load_rig

runner = CliRunner()
PANDA = (str(example_robot_data_dir() / "panda_description/urdf/panda.urdf"), "robots/panda/panda.toml")


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_help_lists_units_and_defaults():
    """--help on every command describes options with units and defaults."""
    top = invoke("--help")
    for cmd in ("run", "simulate", "analyze", "poses", "show"):
        assert cmd in top.output
        r = invoke(cmd, "--help")
        assert r.exit_code == 0 and "default" in r.output.lower(), cmd
    for cmd in ("run", "simulate", "poses"):
        assert "[m]" in invoke(cmd, "--help").output, cmd


def test_help_lists_commands_in_the_order_of_the_work():
    """`calib --help` lists init, simulate, run, show, analyze, poses, spots, camera, import, in that order."""
    import re

    out = invoke("--help").output
    listed = re.findall(r"^  (\w+)  ", out.split("Commands:", 1)[1], flags=re.M)
    assert listed == ["init", "simulate", "run", "show", "analyze", "poses", "spots", "camera", "import"], listed


@pytest.mark.parametrize("robot", ["mybot", "panda"])
def test_simulate_then_calibrate(tmp_path, robot):
    """simulate -> run --measurements: the calibrated URDF predicts held-out spots within the noise,
    and results.json is within 3 sigma of the truth for every parameter.

    On one seed a 3-sigma miss among 32-34 parameters has a ~9% chance even for a perfect estimator;
    that the sigmas are right across seeds is checked by test_estimators.py::test_std_is_calibrated."""
    urdf_args = [] if robot == "mybot" else ["--urdf", PANDA[0], "--setup", PANDA[1]]
    data = tmp_path / "data.csv"
    r = invoke("simulate", *urdf_args, "--poses", 120, "--seed", 2, "--noise", "gauss:0.0005", "--out", data)
    assert r.exit_code == 0, r.output
    out = tmp_path / "out"
    r = invoke("run", *urdf_args, "--measurements", data, "--out", out, "--test-fraction", 0.25)
    assert r.exit_code == 0, r.output
    results = json.loads((out / "results.json").read_text())
    truth = {p["name"]: p["true"] for p in json.loads(data.with_suffix(".truth.json").read_text())["parameters"]}
    for p in results["parameters"]:
        assert abs(p["estimate"] - truth[p["name"]]) < 3 * p["std"], p
    # the calibrated URDF, loaded afresh, predicts the held-out measured spots within the noise
    urdf = out / f"{results['robot']}_calibrated.urdf"
    rig = load_rig(urdf)  # its setup, <stem>.toml, is written beside it
    measured = read_measurements(data, rig)
    test = np.isin(measured.lines, results["split"]["testing_lines"])
    assert test.sum() == 30
    # the distances from the calibrated URDF's own nominal model (not the run's perturbed one), pose by pose
    d = np.array([[math.hypot(*(spot - predicted)) for spot, predicted in zip(measured.spots[i], laser_screen(rig).spots(q[None])[0])]
                  for i, q in zip(np.flatnonzero(test), measured.q[test])])
    # Gaussian noise of sigma 0.5 mm: E||n|| = 0.63 mm; the model error adds a little on top
    assert d.mean() < 0.0005 * 1.6
    after = next(f for f in next(iter(results["sets"].values()))["figures"] if f["set"] == "testing" and f["model"] == "calibrated")
    assert all(abs(after[f"{l}_mean_mm"] - d[:, i].mean() * 1e3) < 1e-9 for i, l in enumerate(rig.frame_names))


def test_default_run_reproduces_study(tmp_path):
    """`calib run` on the embedded MyBot writes every output; Table III shows exact recovery."""
    out = tmp_path / "results"
    r = invoke("run", "--out", out)
    assert r.exit_code == 0, r.output
    for name in ("report.md", "results.json", "accuracy.png", "parameters.png", "mybot_calibrated.urdf",
                 "mybot_calibrated.toml", "scene.html"):
        assert (out / name).stat().st_size > 500, name
    results = json.loads((out / "results.json").read_text())
    t3 = results["trials"][0]["table3"]
    assert set(t3) == {"10", "30", "50", "70", "100", "150"}
    for n, row in t3.items():
        assert row["lm"]["max_abs_error"] <= 1e-9, n
        assert row["ekf"]["max_abs_error"] <= 1e-4, n
    assert len(results["parameters"]) == 34 and results["parameters"][33]["paper_index"] == 34
    assert {"name", "estimate", "std", "true", "paper_index"} <= set(results["parameters"][0])
    report = (out / "report.md").read_text()
    assert "Table II" in report and "Table III" in report and "Table IV" in report and "paper" in report
    # a second run refuses to overwrite without --force
    r = invoke("run", "--out", out)
    assert r.exit_code == 2 and "--force" in r.output


def test_trials_in_parallel(tmp_path):
    """--trials with --jobs aggregates every figure as mean ± std over seeds."""
    out = tmp_path / "r"
    r = invoke("run", "--out", out, "--trials", 2, "--jobs", 2, "--poses", 40, "--seed", 5)
    assert r.exit_code == 0, r.output
    results = json.loads((out / "results.json").read_text())
    assert [t["seed"] for t in results["trials"]] == [5, 6]
    agg = results["aggregate"]["table4"]["10"]["lm"]["testing"]["l1"]["mean"]
    one = [t["table4"]["10"]["lm"]["testing"]["l1"]["mean"] for t in results["trials"]]
    assert abs(agg["mean"] - np.mean(one)) < 1e-12 and abs(agg["std"] - np.std(one)) < 1e-12
    assert "±" in (out / "report.md").read_text()


def test_bad_options_exit_2(tmp_path):
    """Without --measurements, calibration flags (an unknown method, a loss, --prior) are refused with exit code 2."""
    for args in (["--method", "magic"], ["--method", "ekf", "--loss", "huber"], ["--prior"]):
        r = invoke("run", "--out", tmp_path / "x", *args)
        assert r.exit_code == 2 and "error:" in r.output and "Traceback" not in r.output
        assert not (tmp_path / "x").exists()


def test_divergence_exit_1_keeps_last_good_estimate(tmp_path):
    """Plain Gauss-Newton (no prior) diverges on 6 noisy poses: exit 1, the reason, outputs labelled as the last good estimate;
    the damped default converges on the same file. (A claimed noise of 10 um lets the rank rule accept 6 poses.)"""
    data = tmp_path / "six.csv"
    assert invoke("simulate", "--poses", 6, "--seed", 0, "--out", data).exit_code == 0
    out = tmp_path / "gn"
    r = invoke("run", "--measurements", data, "--method", "lse", "--no-prior", "--test-fraction", 0, "--out", out,
               "--noise-sigma", "1e-5")
    assert r.exit_code == 1, r.output
    assert "did not converge" in r.output and "diverged" in r.output
    results = json.loads((out / "results.json").read_text())
    assert results["converged"] is False and results["estimate_is_last_good"] is True
    assert results["stop_reason"] == "diverged"
    assert "did NOT converge" in (out / "report.md").read_text()
    assert (out / "mybot_calibrated.urdf").exists()
    r = invoke("run", "--measurements", data, "--test-fraction", 0, "--out", tmp_path / "lm", "--noise-sigma", "1e-5")
    assert r.exit_code == 0, r.output


@pytest.mark.parametrize("args, flag", [
    (["--method", "ekf"], "--method"),              # a calibration flag without --measurements
    (["--reject"], "--reject"),
    (["--noise-sigma", "0.001"], "--noise-sigma"),
    (["--test-fraction", "0.3"], "--test-fraction"),
])
def test_calibration_flags_without_measurements_are_refused(tmp_path, args, flag):
    """`calib run` without --measurements runs the study: a calibration flag would be ignored, so it is refused."""
    r = invoke("run", "--out", tmp_path / "x", *args)
    assert r.exit_code == 2 and flag in r.output and "--measurements" in r.output, r.output
    assert not (tmp_path / "x").exists()


@pytest.fixture(scope="module")
def small_csv(tmp_path_factory):
    data = tmp_path_factory.mktemp("flags") / "d.csv"
    assert invoke("simulate", "--poses", 30, "--seed", 1, "--out", data).exit_code == 0
    return data


@pytest.mark.parametrize("args, flag", [
    (["--trials", "2"], "--trials"), (["--jobs", "2"], "--jobs"), (["--poses", "40"], "--poses"),
    (["--errors", "random"], "--errors"), (["--noise", "0"], "--noise"),
    (["--method", "ekf", "--loss", "huber"], "key '--loss'"),
    (["--method", "magic"], "key '--method'"), (["--noise-sigma", "-1"], "--noise-sigma"),
])
def test_flags_that_do_not_apply_to_a_calibration_are_refused(tmp_path, small_csv, args, flag):
    """With --measurements, study flags, a loss without lm, a negative noise level and an unknown method exit 2
    with a message, before any output."""
    r = invoke("run", "--measurements", small_csv, "--out", tmp_path / "x", *args)
    assert r.exit_code == 2 and "error:" in r.output and flag in r.output, r.output
    assert "Traceback" not in r.output and not (tmp_path / "x").exists()


def test_parameter_chart_only_with_plots(tmp_path, small_csv):
    """A calibration writes parameters.png with --plots alone, and its report shows it then and says how to get it
    otherwise; the study refuses --plots (it always draws its figures)."""
    plain, charted = tmp_path / "plain", tmp_path / "charted"
    assert invoke("run", "--measurements", small_csv, "--out", plain).exit_code == 0
    assert not (plain / "parameters.png").exists()
    assert "--plots" in (plain / "report.md").read_text() and "](parameters.png)" not in (plain / "report.md").read_text()
    r = invoke("run", "--measurements", small_csv, "--plots", "--out", charted)
    assert r.exit_code == 0, r.output
    assert (charted / "parameters.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "](parameters.png)" in (charted / "report.md").read_text()
    r = invoke("run", "--plots", "--out", tmp_path / "study")
    assert r.exit_code == 2 and "--plots" in r.output and not (tmp_path / "study").exists(), r.output


def test_show_refuses_flags_it_would_ignore(tmp_path, small_csv):
    """`calib show`: --poses or --seed with --measurements, --serve without --html, --duration with --html alone."""
    for args, flag in ((["--measurements", small_csv, "--poses", 3], "--poses"),
                       (["--measurements", small_csv, "--seed", 3], "--seed"),
                       (["--serve"], "--serve"),
                       (["--html", tmp_path / "s.html", "--duration", 1], "--duration")):
        r = invoke("show", *args)
        assert r.exit_code == 2 and flag in r.output, r.output
    assert not (tmp_path / "s.html").exists()


def test_analyze_refuses_a_seed_it_would_ignore(small_csv):
    """`calib analyze --measurements F --seed S`: the seed draws random poses only, so it is refused."""
    r = invoke("analyze", "--measurements", small_csv, "--seed", 3)
    assert r.exit_code == 2 and "--seed" in r.output, r.output
    assert invoke("analyze", "--measurements", small_csv).exit_code == 0


@pytest.fixture(scope="module")
def kinova_auto(tmp_path_factory):
    """A `calib init` setup (preset auto) for example-robot-data's Kinova, and its URDF."""
    folder = tmp_path_factory.mktemp("kinova")
    urdf = example_robot_data_dir() / "kinova_description/robots/kinova.urdf"
    r = invoke("init", "--urdf", urdf, "--mount", "j2s6s200_end_effector", "--out", folder / "kinova.toml")
    assert r.exit_code == 0, r.output
    return urdf, folder


def test_dropped_parameters_count_and_first_five(kinova_auto):
    """simulate, analyze and run print the count and the first 5 dropped parameters; --verbose and report.md list
    every one."""
    import re

    urdf, folder = kinova_auto
    rig = ["--urdf", urdf, "--setup", folder / "kinova.toml"]
    listed = lambda out: re.findall(r"^  (\S+): (?:moves the spots|the measurements)", out, flags=re.M)  # noqa: E731
    sim = invoke("simulate", *rig, "--poses", "30", "--out", folder / "k.csv")
    assert sim.exit_code == 0, sim.output
    n = int(re.search(r"dropped (\d+):", sim.output).group(1))
    assert n > 5 and len(listed(sim.output)) == 5 and f"and {n - 5} more (--verbose lists them all)" in sim.output
    analyze = invoke("analyze", *rig, "--poses", "40")
    assert analyze.exit_code == 0 and len(listed(analyze.output)) == 5, analyze.output
    verbose = invoke("analyze", *rig, "--poses", "40", "--verbose")
    assert len(listed(verbose.output)) == n and "more (--verbose" not in verbose.output
    run = invoke("run", *rig, "--measurements", folder / "k.csv", "--out", folder / "out")
    assert run.exit_code == 0 and listed(run.output) == listed(verbose.output)[:5], run.output
    report = (folder / "out" / "report.md").read_text()
    assert all(f"| {name} |" in report for name in listed(verbose.output))


def test_run_with_the_fewest_poses_writes_every_output(tmp_path):
    """`calib run --poses 10` (the option's minimum: every pose calibrates, none is left for testing) writes every
    output, its accuracy plot included."""
    out = tmp_path / "results"
    r = invoke("run", "--poses", 10, "--out", out)
    assert r.exit_code == 0, r.output
    assert (out / "accuracy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert {"report.md", "results.json", "parameters.png"} <= {p.name for p in out.iterdir()}


def test_spots_take_every_calibration_flag(tmp_path, small_csv):
    """Laser spots run the one calibration: --fixed-sigma keeps the setup's camera σ, --no-prior drops the prior,
    --reject and --method lse run, and `calib show --results` draws the results.json the run wrote."""
    from calib.model.bundled import mybot_urdf

    rig = load_rig(mybot_urdf())
    r = invoke("run", "--measurements", small_csv, "--fixed-sigma", "--reject", "--out", tmp_path / "fixed")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "fixed" / "results.json").read_text())
    sigma = doc["sets"]["spots"]["sigma"]
    assert sigma["source"] == "setup" and sigma["value_m"] == pytest.approx(rig.setup.noise.sigma)
    assert doc["prior"] is True and doc["split"]["rejected_lines"] == [] and doc["schema"] == 1
    r = invoke("run", "--measurements", small_csv, "--no-prior", "--method", "lse", "--out", tmp_path / "free")
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "free" / "results.json").read_text())
    assert doc["prior"] is False and doc["prior_on"] is None and doc["method"] == "lse"
    assert doc["sets"]["spots"]["sigma"]["source"] == "estimated"
    html = tmp_path / "shown.html"
    r = invoke("show", "--measurements", small_csv, "--results", tmp_path / "free" / "results.json", "--html", html)
    assert r.exit_code == 0, r.output
    assert html.stat().st_size > 100_000


def test_main_exits_with_the_commands_code_after_the_exit_handlers(tmp_path):
    """The console entry point (which skips the interpreter's teardown) runs the exit handlers, flushes what was
    printed and exits with the command's code: 0 for --help, 2 for a missing setup file."""
    import subprocess
    import sys

    program = ("import atexit, sys\n"
               "atexit.register(lambda: print('exit handler ran', flush=True))\n"
               "from calib.cli import main\n"
               "sys.argv = ['calib', *sys.argv[1:]]\n"
               "main()\n")
    ok = subprocess.run([sys.executable, "-c", program, "--help"], capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0 and "Usage" in ok.stdout and ok.stdout.rstrip().endswith("exit handler ran")
    bad = subprocess.run([sys.executable, "-c", program, "run", "--setup", str(tmp_path / "none.toml"), "--out",
                          str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "does not exist" in bad.stderr and "exit handler ran" in bad.stdout


def test_a_profiled_command_ends_the_usual_way(tmp_path):
    """Under ``python -m cProfile`` the entry point leaves the exit to Python, so the profile is written."""
    import subprocess
    import sys

    stats = tmp_path / "help.prof"
    proc = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(stats), "-m", "calib", "--help"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "Usage" in proc.stdout and stats.stat().st_size > 0
