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






def main() -> None:
    """Console-script entry point."""
    app()


# The other commands live in their own modules and register themselves on `app`.
from . import cli_analysis, cli_show  # noqa: E402,F401


if __name__ == "__main__":  # pragma: no cover
    # `python -m calib.cli`: run the package's module, on whose app every command is registered
    import importlib

    sys.exit(importlib.import_module("calib.cli").main())
