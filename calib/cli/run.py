"""The `calib run` and `calib simulate` commands."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from calib.cli.common import (FORCE_OPT, SEED_OPT, SETUP_OPT, URDF_OPT, app, console, err_console, guarded, progress,
                              resolve_rig_paths)
from calib.cli.images import (IMAGE_OUTPUTS, IMAGES_RUN_OPT, IMAGES_SIM_OPT, RENDER_OPT, extract_images,  # images
                               image_renderer, with_image_report)
from calib.errors import InputError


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
    images: Optional[Path] = IMAGES_SIM_OPT,  # images: rendered camera views (calib.cli.images)
    render: str = RENDER_OPT,  # images
    force: bool = FORCE_OPT,
) -> None:
    """Write a simulated measurement file and the JSON of its true errors (and, with --images, the camera's images)."""
    import numpy as np

    from calib.model.noise import parse_noise
    from calib.model.rig import load_rig
    from calib.measurements.simulation import ERROR_CHOICES, simulate as run_simulation, write_simulation

    if errors not in ERROR_CHOICES:
        raise InputError(f"--errors must be one of {', '.join(ERROR_CHOICES)}, not '{errors}'.", key="--errors")
    try:
        noise_model = parse_noise(noise)
    except ValueError as e:
        raise InputError(f"{e}.", key="--noise") from None
    urdf, setup = resolve_rig_paths(urdf, setup)
    truth = out.with_suffix(".truth.json")
    from calib.files import check_writable

    inputs = [urdf, setup]
    check_writable(out, force=force, inputs=inputs)
    check_writable(truth, force=force, inputs=inputs)
    rig = load_rig(urdf, setup)
    renderer = image_renderer(rig, images, render, seed, force)  # images: checked before any work
    sim = run_simulation(rig, poses, np.random.default_rng(seed), errors=errors, noise=noise_model)
    write_simulation(rig, sim, out, truth, force=force, inputs=inputs, seed=seed, errors=errors)
    console.print(f"wrote {out} ({poses} poses) and {truth}")
    if renderer is not None:  # images
        renderer(sim)


@app.command()
@guarded
def run(
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    measurements: Optional[Path] = typer.Option(
        None, "--measurements", help="Measurement CSV of a real robot (docs/measurements.md). Without it, run the "
                                     "paper's simulated study."),
    out: Path = typer.Option(Path("results"), "--out", help="Output folder (created if missing)."),
    images: Optional[Path] = IMAGES_RUN_OPT,  # images: spots from camera images (calib.cli.images)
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
    jobs: int = typer.Option(1, "--jobs", min=1, help="Study: trials run in this many parallel processes; "
                                                      "--images: images read by this many processes."),
    poses: int = typer.Option(150, "--poses", min=10, help="Study: measurable poses per trial (paper: 150)."),
    errors: str = typer.Option("paper", "--errors", help="Study: true errors, paper or random."),
    noise: Optional[str] = typer.Option(None, "--noise", help="Study: camera noise 0, uniform:HALF_WIDTH_M or "
                                                              "gauss:SIGMA_M [m]. Default: the setup's (paper: "
                                                              "uniform:0.002)."),
    force: bool = FORCE_OPT,
) -> None:
    """Run the paper's simulated study (default), or calibrate from a measurement file."""
    from calib.estimators import LOSSES, METHODS
    from calib.report.workflow import CalibrationOptions, calibrate_measurements, check_outputs, write_outputs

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
    from calib.model.rig import default_setup_path, load_rig

    inputs.append(default_setup_path(urdf))
    rig = load_rig(urdf, setup)
    if measurements is not None and images is not None:  # images
        raise InputError("give --measurements or --images, not both.", key="--images")
    extraction = None  # images
    if measurements is not None or images is not None:
        from calib.measurements.dataset import read_measurements

        check_outputs(out, _output_names(rig, measured=True) + list(IMAGE_OUTPUTS if images else ()), force=force,
                      inputs=inputs)
        if images is not None:  # images
            extraction = extract_images(rig, images, jobs)
        data = read_measurements(measurements, rig) if images is None else extraction.measurements()
        options = CalibrationOptions(method=method, test_fraction=test_fraction, seed=seed, loss=loss,
                                     use_prior=prior, sigma=noise_sigma, reject=reject,
                                     outlier_threshold=outlier_sigmas)
        with progress("calibrating", None):
            result = calibrate_measurements(rig, data, options)
    else:
        result = _study(rig, seed, trials, jobs, poses, errors, noise, out, force, inputs)
    if extraction is not None:  # images: the per-image report goes into report.md
        result = with_image_report(result, extraction)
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
    from calib.model.noise import parse_noise
    from calib.study.trials import StudyOptions
    from calib.report.workflow import check_outputs, paper_study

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
    with progress("study", trials * len(cases)) as advance:
        return paper_study(rig, options, progress=advance)
