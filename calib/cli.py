"""The ``calib`` command line: a thin typer layer over the library.

Each command parses its options, builds the library's option objects, calls
the library and prints. Bad input ends with exit code 2 and a one-paragraph
message (no traceback unless ``--debug``); a calibration that does not
converge ends with exit code 1.
"""

from __future__ import annotations

import functools
import logging
import sys
from pathlib import Path
from typing import Callable, Optional

import typer
from rich.console import Console

from .errors import CalibError, InputError

app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  help="Kinematic calibration of robot arms with a laser module and a screen (Pinocchio + URDF).")
console = Console(width=None if sys.stdout.isatty() else 160)
err_console = Console(stderr=True)
_state = {"debug": False}


@app.callback()
def _main(debug: bool = typer.Option(False, "--debug", help="Show Python tracebacks for errors.")) -> None:
    _state["debug"] = debug
    _configure_logging(logging.DEBUG if debug else logging.WARNING)


def _configure_logging(level: int) -> None:
    """Library log records go to stderr through rich, once per process.

    The handler writes through ``err_console``, which looks up ``sys.stderr``
    at each write, so it keeps working when a test runner swaps the streams.
    """
    from rich.logging import RichHandler

    logger = logging.getLogger("calib")
    logger.setLevel(level)
    if not any(isinstance(h, RichHandler) for h in logger.handlers):
        logger.addHandler(RichHandler(console=err_console, show_time=False, show_path=False, markup=False))
        logger.propagate = False


def guarded(func: Callable) -> Callable:
    """Turn toolkit errors into messages and exit codes (2: bad input, 1: other failures)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        from ._blas import single_thread

        try:
            with single_thread():
                return func(*args, **kwargs)
        except typer.Exit:
            raise
        except InputError as e:
            if _state["debug"]:
                raise
            err_console.print(f"error: {e.format()}")
            raise typer.Exit(2) from None
        except CalibError as e:
            if _state["debug"]:
                raise
            err_console.print(f"error: {e}")
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            err_console.print("interrupted: no partial output was written.", markup=False)
            raise typer.Exit(130) from None

    return wrapper


def resolve_rig_paths(urdf: Optional[Path], setup: Optional[Path]) -> tuple[Path, Optional[Path]]:
    """Default URDF: the embedded MyBot; default setup: ``<urdf stem>.toml`` beside it."""
    from .data import mybot_urdf

    return (urdf if urdf is not None else mybot_urdf()), setup


URDF_OPT = typer.Option(None, "--urdf", help="Robot URDF. Default: the embedded MyBot (robots/mybot/mybot.urdf).")
SETUP_OPT = typer.Option(None, "--setup", help="Rig setup TOML. Default: the .toml beside the URDF with the same stem.")
SEED_OPT = typer.Option(0, "--seed", help="Seed of every random draw (numpy Generator).")
FORCE_OPT = typer.Option(False, "--force", help="Overwrite existing output files.")


@app.command()
@guarded
def simulate(
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    poses: int = typer.Option(150, "--poses", min=1, help="Number of measurable poses."),
    seed: int = SEED_OPT,
    errors: str = typer.Option("paper", "--errors", help="True errors: none, paper (10 mm / 1 deg on every "
                                                          "parameter) or random (uniform within 10 mm / 1 deg)."),
    noise: str = typer.Option("uniform:0.002", "--noise", help="Camera noise per coordinate: 0, uniform:HALF_WIDTH_M "
                                                              "or gauss:SIGMA_M [m]."),
    out: Path = typer.Option(..., "--out", help="Measurement CSV to write; the truth goes to <out stem>.truth.json."),
    force: bool = FORCE_OPT,
) -> None:
    """Write a simulated measurement file and the JSON of its true errors."""
    import numpy as np

    from .noise import parse_noise
    from .rig import load_rig
    from .simulation import ERROR_CHOICES, simulate as run_simulation, write_simulation

    if errors not in ERROR_CHOICES:
        raise InputError(f"--errors must be one of {', '.join(ERROR_CHOICES)}, not '{errors}'.", key="--errors")
    try:
        noise_model = parse_noise(noise)
    except ValueError as e:
        raise InputError(f"{e}.", key="--noise") from None
    urdf, setup = resolve_rig_paths(urdf, setup)
    truth = out.with_suffix(".truth.json")
    from .io import check_writable

    inputs = [urdf, setup]
    check_writable(out, force=force, inputs=inputs)
    check_writable(truth, force=force, inputs=inputs)
    rig = load_rig(urdf, setup)
    sim = run_simulation(rig, poses, np.random.default_rng(seed), errors=errors, noise=noise_model)
    write_simulation(rig, sim, out, truth, force=force, inputs=inputs, seed=seed, errors=errors)
    console.print(f"wrote {out} ({poses} poses) and {truth}")


@app.command()
@guarded
def run(
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    measurements: Optional[Path] = typer.Option(
        None, "--measurements", help="Measurement CSV of a real robot (docs/measurements.md). Without it, run the "
                                     "paper's simulated study."),
    out: Path = typer.Option(Path("results"), "--out", help="Output folder (created if missing)."),
    seed: int = SEED_OPT,
    method: str = typer.Option("lm", "--method", help="Estimator for --measurements: lm (damped least squares, "
                                                      "default), lse (Gauss-Newton), ekf (paper) or online-ekf."),
    test_fraction: float = typer.Option(0.2, "--test-fraction", min=0.0, max=0.9,
                                        help="Fraction of the measured poses held out for testing (seeded)."),
    loss: str = typer.Option("linear", "--loss", help="lm only: linear, huber, soft_l1 or cauchy (robust to "
                                                      "outliers)."),
    prior: bool = typer.Option(False, "--prior", help="Add the setup's Gaussian prior on the errors (MAP; default "
                                                      "10 mm, 1 deg). Needs --noise-sigma."),
    noise_sigma: Optional[float] = typer.Option(None, "--noise-sigma", help="Camera noise per coordinate [m] for "
                                                                           "--measurements. Default: estimated from "
                                                                           "the residuals."),
    reject: bool = typer.Option(False, "--reject", help="Iterative outlier rejection: drop poses with a spot beyond "
                                                        "--outlier-sigmas, refit, until stable."),
    outlier_sigmas: float = typer.Option(3.5, "--outlier-sigmas", min=1.0, help="Outlier threshold [σ of the noise] "
                                                                                 "for the reported outlier list."),
    trials: int = typer.Option(1, "--trials", min=1, help="Study: repeat over this many seeds (seed, seed+1, ...)."),
    jobs: int = typer.Option(1, "--jobs", min=1, help="Study: trials run in this many parallel processes."),
    poses: int = typer.Option(150, "--poses", min=10, help="Study: measurable poses per trial (paper: 150)."),
    errors: str = typer.Option("paper", "--errors", help="Study: true errors, paper or random."),
    noise: Optional[str] = typer.Option(None, "--noise", help="Study: camera noise 0, uniform:HALF_WIDTH_M or "
                                                              "gauss:SIGMA_M [m]. Default: the setup's (paper: "
                                                              "uniform:0.002)."),
    force: bool = FORCE_OPT,
) -> None:
    """Run the paper's simulated study (default), or calibrate from a measurement file."""
    from .estimators import LOSSES, METHODS
    from .workflow import CalibrationOptions, calibrate_measurements, check_outputs, write_outputs

    urdf, setup = resolve_rig_paths(urdf, setup)
    if method not in METHODS:
        raise InputError(f"--method must be one of {', '.join(METHODS)}, not '{method}'.", key="--method")
    if loss not in LOSSES:
        raise InputError(f"--loss must be one of {', '.join(LOSSES)}, not '{loss}'.", key="--loss")
    if loss != "linear" and method != "lm":
        raise InputError("--loss needs --method lm.", key="--loss")
    if prior and noise_sigma is None:
        raise InputError("--prior needs --noise-sigma, to weigh the prior against the data.", key="--prior")
    if noise_sigma is not None and not noise_sigma > 0:
        raise InputError("--noise-sigma must be a positive number of metres.", key="--noise-sigma")
    inputs = [urdf, setup, measurements]
    from .rig import default_setup_path, load_rig

    inputs.append(default_setup_path(urdf))
    rig = load_rig(urdf, setup)
    if measurements is not None:
        from .measurements import read_measurements

        check_outputs(out, _output_names(rig, measured=True), force=force, inputs=inputs)
        data = read_measurements(measurements, rig)
        options = CalibrationOptions(method=method, test_fraction=test_fraction, seed=seed, loss=loss,
                                     use_prior=prior, sigma=noise_sigma, reject=reject,
                                     outlier_threshold=outlier_sigmas)
        with _progress("calibrating", None):
            result = calibrate_measurements(rig, data, options)
    else:
        result = _study(rig, seed, trials, jobs, poses, errors, noise, out, force, inputs)
    for table in result.tables:
        console.print(table.rich())
    written = write_outputs(result, out, force=force, inputs=inputs)
    console.print(f"wrote {len(written)} files to {out}/: {', '.join(p.name for p in written)}")
    if not result.converged:
        err_console.print(f"calibration did not converge: {result.message} The outputs hold the last good estimate, "
                          "labelled as such in results.json.", markup=False)
        raise typer.Exit(1)


def _output_names(rig, measured: bool) -> list[str]:
    names = ["report.md", "results.json", "parameters.png", "scene.html", f"{rig.robot.name}_calibrated.urdf",
             f"{rig.robot.name}_calibrated.toml"]
    if not measured:
        names.append("accuracy.png")
    return names


def _study(rig, seed, trials, jobs, poses, errors, noise, out, force, inputs):
    from .noise import parse_noise
    from .study import StudyOptions
    from .workflow import check_outputs, paper_study

    if errors not in ("paper", "random"):
        raise InputError(f"--errors must be paper or random, not '{errors}'.", key="--errors")
    try:
        noise_model = parse_noise(noise) if noise is not None else None
    except ValueError as e:
        raise InputError(f"{e}.", key="--noise") from None
    check_outputs(out, _output_names(rig, measured=False), force=force, inputs=inputs)
    cases = tuple(n for n in (10, 30, 50, 70, 100, 150) if n < poses) + (poses,)
    options = StudyOptions(seed=seed, trials=trials, jobs=jobs, n_poses=poses, cases=cases, errors=errors,
                           noise=noise_model)
    with _progress("study", trials * len(cases)) as advance:
        return paper_study(rig, options, progress=advance)


class _progress:
    """A rich progress bar on stderr when it is a terminal; ``total=None`` shows a spinner."""

    def __init__(self, label: str, total: int | None) -> None:
        from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

        self.progress = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
                                 TextColumn("{task.completed}/{task.total}" if total else ""), TimeElapsedColumn(),
                                 console=err_console, transient=True, disable=not err_console.is_terminal)
        self.task = self.progress.add_task(label, total=total)

    def __enter__(self):
        self.progress.start()
        return lambda n=1: self.progress.advance(self.task, n)

    def __exit__(self, *exc) -> None:
        self.progress.stop()


# --- analyze/poses (issue 6) ---
def _poses_for_analysis(rig, measurements: Optional[Path], poses: Optional[int], seed: int):
    """The poses to analyse: a measurement file's, or N random measurable ones (default 150)."""
    import numpy as np

    from .measurements import read_measurements
    from .simulation import sample_poses

    if measurements is not None:
        return read_measurements(measurements, rig).q
    return sample_poses(rig, 150 if poses is None else poses, np.random.default_rng(seed))


@app.command()
@guarded
def analyze(
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    measurements: Optional[Path] = typer.Option(None, "--measurements", help="Analyse the poses of this measurement "
                                                                              "file (its spots are not used)."),
    poses: Optional[int] = typer.Option(None, "--poses", min=1, help="Analyse N random measurable poses drawn with "
                                                                     "--seed (default 150)."),
    seed: int = SEED_OPT,
    full: bool = typer.Option(False, "--full", help="Analyse the generic model (all six parameters on every joint "
                                                    "origin) instead of the setup's selection."),
    base_method: str = typer.Option("ordered", "--base-method", help="Base parameter rule: ordered (D-H kinds first, "
                                                                     "pose-independent) or qr (column pivoting)."),
    base_setup: Optional[Path] = typer.Option(None, "--base-setup", help="Write a copy of the setup that estimates "
                                                                         "the base parameter set."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write the report as JSON."),
    force: bool = FORCE_OPT,
) -> None:
    """Identifiability: rank, singular values, observability indices, null space, correlations, base parameters."""
    import json

    from .analysis import AnalysisOptions, analyze as run_analysis
    from .base_parameters import write_base_setup
    from .io import atomic_write, check_writable
    from .rig import default_setup_path, load_rig

    if measurements is not None and poses is not None:
        raise InputError("give either --measurements FILE or --poses N, not both.", key="--poses")
    options = AnalysisOptions(base_method=base_method)
    urdf, setup = resolve_rig_paths(urdf, setup)
    inputs = [urdf, setup if setup is not None else default_setup_path(urdf), measurements]
    for out in (json_out, base_setup):
        if out is not None:
            check_writable(out, force=force, inputs=inputs)
    rig = load_rig(urdf, setup)
    if full:
        rig = rig.with_parameters(rig.parameter_set("full"))
    q = _poses_for_analysis(rig, measurements, poses, seed)
    report = run_analysis(rig, q, options=options)
    console.print(report.to_text(), markup=False, highlight=False, soft_wrap=True)
    if json_out is not None:
        atomic_write(json_out, json.dumps(report.as_dict(), indent=2) + "\n", force=force, inputs=inputs)
        console.print(f"wrote {json_out}", markup=False, highlight=False, soft_wrap=True)
    if base_setup is not None:
        source = f"measurements {measurements}" if measurements is not None else f"{len(q)} random poses, seed {seed}"
        write_base_setup(rig, report.base, base_setup, force=force,
                         comments=[f"base parameter set ({len(report.base)} of {report.n_parameters}, rule "
                                   f"'{base_method}') from calib analyze on {source}",
                                   f"copied from {rig.setup.path}; only [parameters] differs"])
        console.print(f"wrote {base_setup} ({len(report.base)} parameters)", markup=False, highlight=False,
                      soft_wrap=True)


@app.command("poses")
@guarded
def poses_command(
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    count: int = typer.Option(..., "--count", min=1, help="Number of poses to choose."),
    criterion: str = typer.Option("d", "--criterion", help="d (log det), o1, o3 (smallest singular value) or i "
                                                           "(mean predicted spot variance over reference poses)."),
    pool: int = typer.Option(2000, "--pool", min=1, help="Candidate poses drawn with --seed."),
    reference: int = typer.Option(500, "--reference", min=1, help="Reference poses for -c i and for the report."),
    seed: int = SEED_OPT,
    limit_margin: float = typer.Option(0.0, "--limit-margin", min=0.0, help="Extra joint-limit margin [rad or m]."),
    screen_margin: float = typer.Option(0.0, "--screen-margin", min=0.0, help="Spots this far inside the screen [m]."),
    robust_sigmas: float = typer.Option(2.0, "--robust-sigmas", min=0.0, help="Candidates stay measurable when spots "
                                        "and incidences move by this many prior sigmas (0 = nominal only)."),
    prior: bool = typer.Option(False, "--prior/--no-prior", help="Bayesian design: include the setup's [prior]."),
    given: Optional[Path] = typer.Option(None, "--given", help="Poses already measured (measurement or pose file): "
                                                               "choose --count more that complement them."),
    exclude: Optional[Path] = typer.Option(None, "--exclude", help="Pose file whose poses must not be chosen, e.g. "
                                                                   "an earlier selection whose poses were lost."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the poses as a CSV of joint values [rad]."),
    force: bool = FORCE_OPT,
) -> None:
    """Choose poses to measure: greedy + exchange on an observability criterion, from a measurable pool."""
    import numpy as np

    from .accuracy import predicted_mean
    from .analysis import analyze as analyze_poses
    from .estimators import Prior
    from .io import check_writable
    from .poses import (PoolOptions, SelectionOptions, candidate_pool, design_covariance, read_poses, select_poses,
                        without_poses, write_poses)
    from .rig import default_setup_path, load_rig

    if count > pool:
        raise InputError(f"--count {count} is larger than the pool of {pool} candidates.", key="--count")
    options = SelectionOptions(criterion=criterion)
    urdf, setup = resolve_rig_paths(urdf, setup)
    inputs = [urdf, setup if setup is not None else default_setup_path(urdf), given, exclude]
    if out is not None:
        check_writable(out, force=force, inputs=inputs)
    rig = load_rig(urdf, setup)
    given_q = read_poses(given, rig) if given is not None else np.zeros((0, len(rig.joints)))
    rng = np.random.default_rng(seed)
    pool_q = candidate_pool(rig, rng, PoolOptions(size=pool, limit_margin=limit_margin, screen_margin=screen_margin,
                                                  robust_sigmas=robust_sigmas))
    ref_q = candidate_pool(rig, rng, PoolOptions(size=reference, limit_margin=limit_margin, robust_sigmas=0.0))
    if exclude is not None:
        pool_q = without_poses(pool_q, read_poses(exclude, rig))
    the_prior = Prior.from_spec(rig) if prior else None
    sel = select_poses(rig, pool_q, count, options, prior=the_prior, reference=ref_q, given=given_q)
    zero = np.zeros(len(rig.parameters))
    mm = {name: 1e3 * float(np.mean(predicted_mean(rig, ref_q, zero,
                                                   design_covariance(rig, np.vstack([given_q, q]), the_prior))))
          for name, q in (("selected", sel.q), ("random", pool_q[:count]))}
    lines = [(f"given {len(given_q)} measured poses, " if len(given_q) else "") +
             f"chose {count} of {len(pool_q)} measurable candidates by criterion '{criterion}' (seed {seed}): value "
             f"{sel.value:.6g} after greedy {sel.greedy_value:.6g}, {sel.exchanges} exchanges ({sel.stop_reason}), "
             f"log det {sel.log_det:.2f}, {sel.wall_time:.2f} s",
             f"predicted mean spot error over {reference} reference poses: {mm['selected']:.3f} mm "
             f"(the first {count} pool poses, a random design: {mm['random']:.3f} mm)"]
    console.print("\n".join(lines), markup=False, highlight=False, soft_wrap=True)
    report = analyze_poses(rig, np.vstack([given_q, sel.q]))
    if not report.identifiable and the_prior is None:
        err_console.print("warning: these poses cannot determine every parameter (rank "
                          f"{report.rank} of {report.n_parameters}); not identifiable: "
                          + "; ".join(d.describe() for d in report.null_space)
                          + ". See `calib analyze`, or use --prior.", markup=False, highlight=False, soft_wrap=True)
    if out is not None:
        write_poses(out, rig, sel.q, force=force, inputs=inputs,
                    comments=[f"{count} poses chosen by calib poses --criterion {criterion} --seed {seed} --pool {pool}"
                              f" --robust-sigmas {robust_sigmas:g}" + (" --prior" if prior else ""),
                              "joint values [rad or m], in the measurement file's joint columns", *lines])
        console.print(f"wrote {out}", markup=False, highlight=False, soft_wrap=True)
# --- end analyze/poses ---


def main() -> None:
    """Console-script entry point."""
    app()


# --- show (issue 5) ---
@app.command()
@guarded
def show(
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    measurements: Optional[Path] = typer.Option(None, "--measurements", help="Measurement CSV to show. Default: "
                                                "simulate --poses poses with the paper's errors and noise."),
    results: Optional[Path] = typer.Option(None, "--results", help="results.json of `calib run`: also show the "
                                           "calibrated model's spots (and draw the calibrated robot)."),
    calibrated_urdf: Optional[Path] = typer.Option(None, "--calibrated-urdf", help="A calibrated URDF, instead of "
                                                   "--results; its setup is the .toml beside it, else --setup."),
    poses: int = typer.Option(8, "--poses", min=1, help="Number of simulated poses (without --measurements)."),
    seed: int = SEED_OPT,
    error_scale: Optional[float] = typer.Option(None, "--error-scale", help="Draw error lines this many times the "
                                                "error. Default: the largest of 1, 2, 5, 10, ... that fits."),
    html: Optional[Path] = typer.Option(None, "--html", help="Write the scene as a standalone HTML file (no server "
                                        "needed) and exit; add --serve to also serve it live."),
    serve: bool = typer.Option(False, "--serve", help="With --html: also start the live viewer."),
    duration: Optional[float] = typer.Option(None, "--duration", min=0.0, help="Serve for this many seconds, then "
                                             "exit. Default: until Ctrl-C."),
    force: bool = FORCE_OPT,
) -> None:
    """Show the arm, the screen and the beams in a browser (meshcat on 127.0.0.1), or write them as HTML.

    Nothing opens a browser: open the printed URL. The poses are a meshcat
    animation: Open Controls > Animations > time, in seconds = pose index.
    """
    import signal

    from . import viz
    from .io import atomic_write, check_writable
    from .measurements import read_measurements
    from .rig import load_rig

    urdf, setup = resolve_rig_paths(urdf, setup)
    inputs = [p for p in (urdf, setup, measurements, results, calibrated_urdf) if p is not None]
    if html is not None:
        check_writable(html, force=force, inputs=inputs)
    rig = load_rig(urdf, setup)
    data = read_measurements(measurements, rig) if measurements is not None else None
    cal_rig, dk, calibrated = viz.load_calibration(rig, results=results, calibrated_urdf=calibrated_urdf, setup=setup)
    options = viz.SceneOptions(poses=poses, seed=seed, error_scale=error_scale)
    scene = viz.build_scene(cal_rig, data, dk, calibrated=calibrated, options=options)
    for line in viz.summary(scene):
        _say(line)
    if html is not None:
        atomic_write(html, viz.scene_html(scene), force=force, inputs=inputs)
        _say(f"wrote {html}")
        if not serve:
            return
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        with viz.show_scene(scene) as viewer:
            _say(f"meshcat viewer (server pid {viewer.pid}): {viewer.url}")
            _say("open it in a browser; " + (f"serving for {duration:g} s." if duration is not None
                                             else "press Ctrl-C to stop."))
            try:
                viewer.wait(duration)
            except KeyboardInterrupt:
                pass
        _say("meshcat server stopped.")
    finally:
        signal.signal(signal.SIGTERM, previous)


def _say(text: str) -> None:
    """One line on stdout, verbatim (no markup, no wrapping: URLs stay whole)."""
    console.print(text, markup=False, highlight=False, soft_wrap=True)


def _interrupt(signum, frame) -> None:
    """SIGTERM ends `calib show` like Ctrl-C: the server is shut down on the way out."""
    raise KeyboardInterrupt
# --- end show ---


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
