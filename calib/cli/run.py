"""The `calib run` and `calib simulate` commands."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from calib.cli.common import (FORCE_OPT, SEED_OPT, SETUP_OPT, URDF_OPT, app, guarded, say,
                              given, print_selection, VERBOSE_OPT, progress, refuse, resolve_rig_paths, write_run)
from calib.cli.images import (IMAGES_RUN_OPT, IMAGES_SIM_OPT, RENDER_OPT, extract_images,  # images
                               image_inputs, image_renderer)
from calib.errors import InputError


@app.command()
@guarded
def simulate(
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    poses: int = typer.Option(150, "--poses", min=1, help="Number of poses valid for the setup's measurement kind."),
    seed: int = SEED_OPT,
    errors: str = typer.Option("paper", "--errors", help="True errors: none, paper (10 mm / 1 deg on every "
                                                          "parameter) or random (uniform within 10 mm / 1 deg)."),
    noise: Optional[str] = typer.Option(None, "--noise", help="0 for noise-free data; for laser spots also "
                                                              "uniform:HALF_WIDTH_M or gauss:SIGMA_M [m]. Default: "
                                                              "the setup's ([noise], or measurement.sigma)."),
    out: Path = typer.Option(..., "--out", help="Measurement CSV to write (with several measurement sets, "
                                                "<out stem>.NAME.csv per set); the truth goes to <out stem>.truth.json "
                                                "and the true robot to <out stem>.truth.urdf (a laser module the "
                                                "setup places: <out stem>.truth.toml)."),
    images: Optional[Path] = IMAGES_SIM_OPT,  # images: rendered camera views (calib.cli.images)
    render: str = RENDER_OPT,  # images
    verbose: bool = VERBOSE_OPT,
    force: bool = FORCE_OPT,
) -> None:
    """Write a simulated measurement file of the setup's kind, the JSON of its truth (robot errors and the
    instrument's nuisance) and the true robot's URDF (and the setup with the true laser-module placement when the
    setup places the module; with --images, the camera's images)."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    import numpy as np

    from calib.cli.sets import load_stack, read_setup, sets_phrase
    from calib.files import check_writable
    from calib.measurements.simulated import (simulate_data, simulation_files, truth_files, truth_setup_file,
                                              write_simulated_data)
    from calib.measurements.simulation import ERROR_CHOICES
    from calib.model.noise import parse_noise
    from calib.model.rig import default_setup_path, module_is_in_setup

    if errors not in ERROR_CHOICES:
        raise InputError(f"--errors must be one of {', '.join(ERROR_CHOICES)}, not '{errors}'.", key="--errors")
    try:
        noise_model = parse_noise(noise) if noise is not None else None
    except ValueError as e:
        raise InputError(f"{e}.", key="--noise") from None
    urdf, setup = resolve_rig_paths(urdf, setup)
    spec = read_setup(urdf, setup)
    names = spec.set_names
    inputs = [urdf, setup if setup is not None else default_setup_path(urdf)]
    for path in (*simulation_files(names, out).values(), *truth_files(out)):
        check_writable(path, force=force, inputs=inputs)
    stack, _ = load_stack(urdf, spec, verbose)
    if any(module_is_in_setup(rig) for rig in stack.rigs.values()):  # the module's truth goes to a setup
        check_writable(truth_setup_file(out), force=force, inputs=inputs)
    with_noise = noise_model is None or noise_model.kind != "none"
    if noise_model is not None and with_noise:
        stack = _with_noise_model(stack, noise_model, noise)
    if images is not None and len(names) > 1:  # images
        raise InputError(f"--images renders one camera's view; this setup has {sets_phrase(names)}.",
                         key="--images", hint="Simulate the spots set from a setup of that set alone.")
    rig = stack.rigs[names[0]]
    if images is not None and rig.setup.screen is None:  # images
        raise InputError(f"--images renders a camera's view of the screen; measurement.kind = \"{rig.kind}\" has "
                         "no screen.", key="--images")
    renderer = image_renderer(rig, images, render, seed, force)  # images: checked before any work
    sim = simulate_data(stack, poses, np.random.default_rng(seed), errors=errors, noise=with_noise)
    written = write_simulated_data(sim, out, force=force, inputs=inputs, seed=seed, errors=errors)
    what = [f"{path} ({len(sim.data.sets[name])} poses, measurement kind {stack.rigs[name].kind}, noise "
            f"{sim.nuisance[name].get('noise', 'none')})" for name, path in zip(names, written)]
    truths = [str(path) for path in written[len(names):]]  # the truth JSON and URDF (and the truth setup)
    say(f"wrote {', '.join(what + truths[:-1])} and {truths[-1]}")
    if renderer is not None:  # images
        renderer(sim.of_set(names[0]))


def _with_noise_model(stack, model, flag: str):
    """The stack with the camera noise ``model`` (``--noise flag``) on the sets whose kind takes a noise model (laser
    spots); InputError naming ``--noise`` when none does (the others add their ``measurement.sigma``)."""
    import dataclasses

    from calib.measurements.kinds import kind_of

    takes = [n for n, rig in stack.rigs.items() if getattr(kind_of(rig), "NOISE_MODEL", False)]
    if not takes:
        sets = "; ".join(f"measurement{'' if len(stack.names) == 1 else '.' + n}.kind = \"{rig.kind}\""
                         for n, rig in stack.rigs.items())
        raise InputError(f"--noise {flag} sets a camera noise model; {sets} adds "
                         f"{'its' if len(stack.names) == 1 else 'their'} measurement.sigma.", key="--noise",
                         hint="Give --noise 0 for noise-free data.")
    rigs = {n: dataclasses.replace(rig, setup=dataclasses.replace(rig.setup, noise=model)) if n in takes else rig
            for n, rig in stack.rigs.items()}
    return dataclasses.replace(stack, rigs=rigs)


STUDY_FLAGS = {"trials": "--trials", "jobs": "--jobs", "poses": "--poses", "errors": "--errors", "noise": "--noise"}
"""Flags of the simulated study only."""
MEASUREMENT_FLAGS = {"method": "--method", "test_fraction": "--test-fraction", "loss": "--loss", "prior": "--prior",
                     "noise_sigma": "--noise-sigma", "reject": "--reject", "outlier_sigmas": "--outlier-sigmas",
                     "fixed_sigma": "--fixed-sigma", "test": "--test", "plots": "--plots",
                     "prior_scale": "--prior-scale", "selection_rule": "--selection"}
"""Flags of the calibration from --measurements only."""
OPTION_FLAGS = {"method": "--method", "loss": "--loss", "use_prior": "--prior", "sigma": "--noise-sigma",
                "test_fraction": "--test-fraction", "fixed_sigma": "--fixed-sigma", "prior_scale": "--prior-scale",
                "selection": "--selection"}
"""The flag of each KindRunOptions field, for messages."""
TEST_FRACTION = 0.0
"""Default held-out fraction of a calibration without --test FILE: none, for every kind (a small real set needs
every pose; the report then says how to get a held-out figure)."""


@app.command()
@guarded
def run(
    ctx: typer.Context,
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    measurements: Optional[List[str]] = typer.Option(
        None, "--measurements", help="Measurement CSV of the setup's kind (docs/measurements.md); with several "
                                     "measurement sets, NAME=FILE once per set (docs/fusion.md). Without it, run "
                                     "the paper's simulated study."),
    out: Path = typer.Option(Path("results"), "--out", help="Output folder (created if missing)."),
    images: Optional[Path] = IMAGES_RUN_OPT,  # images: spots from camera images (calib.cli.images)
    seed: int = SEED_OPT,
    method: str = typer.Option("lm", "--method", help="With --measurements: lm (damped least squares, default), "
                                                      "lse (Gauss-Newton, the paper's LSE), ekf (the paper's EKF) "
                                                      "or online-ekf, for every kind."),
    test_fraction: float = typer.Option(TEST_FRACTION, "--test-fraction", min=0.0, max=0.9,
                                        help="With --measurements: fraction of the poses held out for testing "
                                             "(seeded; sockets hold out whole placements; default 0: none)."),
    loss: str = typer.Option("linear", "--loss", help="With --measurements and --method lm: linear, huber, soft_l1 "
                                                      "or cauchy (robust to outliers)."),
    prior: bool = typer.Option(True, "--prior/--no-prior", help="With --measurements: the setup's Gaussian prior "
                                                                "on the physical errors ([prior], default 10 mm, 1 "
                                                                "deg); --no-prior drops it."),
    noise_sigma: Optional[float] = typer.Option(None, "--noise-sigma", help="With --measurements: noise per "
                                                                           "coordinate [m], kept fixed. Default: "
                                                                           "estimated from the residuals."),
    fixed_sigma: bool = typer.Option(False, "--fixed-sigma", help="With --measurements: keep the setup's σ (the "
                                                                  "instrument's noise: [noise] for laser spots, "
                                                                  "measurement.sigma for the others) instead of "
                                                                  "estimating σ from the residuals."),
    prior_scale: Optional[str] = typer.Option(None, "--prior-scale", help="With --measurements: 'evidence' (one "
                                              "multiplier of the prior's scales chosen from the data) or 'setup' (the "
                                              "prior as given). Default: the setup's [prior] scale (evidence)."),
    selection_rule: Optional[str] = typer.Option(
        None, "--selection", help="With --measurements: 'base' (the gauge fixed and a base set of the rest) or 'all' "
                                  "(every candidate but the gauge). Default: the kind's: 'base' for laser spots and "
                                  "sockets (every candidate when a base set fits only to first order), 'all' for the "
                                  "others."),
    reject: bool = typer.Option(False, "--reject", help="With --measurements: iterative outlier rejection: drop "
                                                        "poses with an item (a spot, a marker, a pose) beyond "
                                                        "--outlier-sigmas, refit, until stable."),
    outlier_sigmas: float = typer.Option(3.5, "--outlier-sigmas", min=1.0, help="With --measurements: outlier "
                                                                                 "threshold [σ of the noise] for "
                                                                                 "the outlier list and --reject."),
    trials: int = typer.Option(1, "--trials", min=1, help="Study: repeat over this many seeds (seed, seed+1, ...)."),
    jobs: int = typer.Option(1, "--jobs", min=1, help="Study: trials run in this many parallel processes; "
                                                      "--images: images read by this many processes."),
    poses: int = typer.Option(150, "--poses", min=10, help="Study: measurable poses per trial (paper: 150)."),
    errors: str = typer.Option("paper", "--errors", help="Study: true errors, paper or random."),
    noise: Optional[str] = typer.Option(None, "--noise", help="Study: camera noise 0, uniform:HALF_WIDTH_M or "
                                                              "gauss:SIGMA_M [m]. Default: the setup's (paper: "
                                                              "uniform:0.002)."),
    test: Optional[List[str]] = typer.Option(None, "--test", help="Held-out measurement file of the same kind "
                                                                   "(sockets: other placements), evaluated with the "
                                                                   "calibrated kinematics fixed, instead of "
                                                                   "--test-fraction; with several sets, NAME=FILE "
                                                                   "per set."),
    plots: bool = typer.Option(False, "--plots", help="With --measurements or --images: also draw the estimated "
                                                      "errors (± 2σ) in parameters.png (matplotlib: about 1 s). "
                                                      "The study always draws its figures."),
    verbose: bool = VERBOSE_OPT,
    force: bool = FORCE_OPT,
) -> None:
    """Run the paper's simulated study (default), or calibrate from a measurement file of any kind.

    A flag of the other job is refused (exit 2), never ignored.
    """
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    from calib.model.rig import default_setup_path
    from calib.report.outputs import check_outputs, output_names
    from calib.cli.sets import load_stack, read_setup, set_files

    urdf, setup = resolve_rig_paths(urdf, setup)
    spec = read_setup(urdf, setup)
    names = spec.set_names
    several = len(names) > 1
    files = set_files(measurements, names, "--measurements", required=several and bool(measurements))
    held = set_files(test, names, "--test", required=False)
    if files and images is not None:  # images
        raise InputError("give --measurements or --images, not both.", key="--images")
    if files or images is not None:
        study_flags = {k: v for k, v in STUDY_FLAGS.items() if images is None or k != "jobs"}  # images: --jobs reads
        refuse(ctx, study_flags, "to a calibration from --measurements or --images (they set up the simulated study)")
        if held and given(ctx, "test_fraction"):
            raise InputError("give --test FILE or --test-fraction, not both.", key="--test-fraction")
        if several and images is not None:  # images
            raise InputError(f"--images gives laser spots of one set; this setup has {len(names)} measurement sets "
                             f"({', '.join(names)}).", key="--images",
                             hint="Give --measurements NAME=FILE once per set.")
        if several and noise_sigma is not None:
            raise InputError(f"--noise-sigma gives one σ; each of the {len(names)} measurement sets "
                             f"({', '.join(names)}) has its own, estimated from its residuals.", key="--noise-sigma",
                             hint="Give each set's measurement.NAME.sigma in the setup, and --fixed-sigma to keep "
                                  "them.")
        fraction = 0.0 if held else test_fraction
        job = _calibration_job(files, held, seed, method, fraction, loss, prior, noise_sigma, fixed_sigma,
                               reject, outlier_sigmas, images, jobs, out, plots, prior_scale, selection_rule)
    else:
        if several:
            raise InputError(f"this setup has {len(names)} measurement sets ({', '.join(names)}): calibrate with "
                             "--measurements NAME=FILE once per set.", key="--measurements",
                             hint=" ".join(f"--measurements {n}=FILE" for n in names))
        refuse(ctx, MEASUREMENT_FLAGS, "to the simulated study (they need --measurements)")
        job = _study_job(seed, trials, jobs, poses, errors, noise)
    inputs = [urdf, setup, *files.values(), *held.values(), default_setup_path(urdf),
              *(image_inputs(images) if images is not None else ())]
    stack, selection = load_stack(urdf, spec, verbose)
    rig = next(iter(stack.rigs.values()))
    from calib.measurements.kinds import require, spots

    if images is not None:  # images give laser spots
        require(rig, spots, "--images (camera images of laser spots)", "--images",
                "Give the measurements of this setup's kind with --measurements FILE.csv.")
    elif not files:
        require(rig, spots, "the paper's simulated study (`calib run` without --measurements)", "--measurements",
                "Give --measurements FILE.csv of this setup's kind.")
    study = not files and images is None
    names = output_names(stack if several else rig, study=study, images=images is not None, plots=study or plots)
    check_outputs(out, names, force=force, inputs=inputs)
    write_run(job(stack, selection) if not study else job(rig, selection), out, force=force, inputs=inputs,
              unconverged=" The outputs hold the last good estimate, labelled as such in results.json.")


def _calibration_job(measurements, test, seed, method, test_fraction, loss, prior, noise_sigma, fixed_sigma, reject,
                     outlier_sigmas, images=None, jobs=1, out=None, plots=False, prior_scale=None, selection=None):
    """Check the options now (the library does), calibrate once the setup's rigs are loaded: one job for one
    measurement set or several, of any kind.

    Args:
        measurements: ``{set name: file}`` (empty with ``images``).
        test: ``{set name: held-out file}`` of some of the sets.
    """
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    from calib.measurements.kinds import read_data
    from calib.report.outputs import calibration_outputs, with_image_report
    from calib.runs.kinds import KindRunOptions
    from calib.runs.run import calibrate

    try:
        options = KindRunOptions(loss=loss, use_prior=prior, sigma=noise_sigma, fixed_sigma=fixed_sigma, method=method,
                                 outlier_threshold=outlier_sigmas, test_fraction=test_fraction, seed=seed,
                                 reject=reject, prior_scale=prior_scale, selection=selection)
    except InputError as e:  # the library checked it: name the flag instead of the option
        raise InputError(e.message, key=OPTION_FLAGS.get(e.key, e.key), hint=e.hint) from None
    except ValueError as e:
        raise InputError(f"{e}.", key="--noise-sigma") from None

    def job(stack, selection):
        from calib.measurements.stack import SetsData

        extraction = None if images is None else extract_images(  # images: the report is written first, in --out
            next(iter(stack.rigs.values())), images, jobs, report=None if out is None else out / "spots_report.csv")
        if extraction is None:
            data = {name: read_data(measurements[name], rig) for name, rig in stack.rigs.items()}
        else:  # images: the one set's spots
            data = {stack.names[0]: extraction.measurements()}
        held_out = {name: read_data(path, stack.rigs[name]) for name, path in test.items()}
        with progress("calibrating", None):
            try:
                run = calibrate(stack, SetsData(data), options, held_out, auto_selection=selection)
            except InputError as e:
                if e.key not in OPTION_FLAGS:
                    raise
                raise InputError(e.message, key=OPTION_FLAGS[e.key], hint=e.hint) from None
        with progress("writing the report and the 3-D scene (the robot's meshes)", None):
            output = calibration_outputs(run, plots=plots)
        return output if extraction is None else with_image_report(output, extraction)  # images: report.md, spots

    return job


def _study_job(seed, trials, jobs, poses, errors, noise):
    """Check the options now, run the study once the rig is loaded."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    from calib.model.noise import parse_noise
    from calib.report.outputs import study_outputs
    from calib.runs.study import paper_study
    from calib.study.paper_figures import CASES
    from calib.study.trials import StudyOptions

    if errors not in ("paper", "random"):
        raise InputError(f"--errors must be paper or random, not '{errors}'.", key="--errors")
    try:
        noise_model = parse_noise(noise) if noise is not None else None
    except ValueError as e:
        raise InputError(f"{e}.", key="--noise") from None
    cases = tuple(n for n in CASES if n < poses) + (poses,)
    options = StudyOptions(seed=seed, trials=trials, jobs=jobs, n_poses=poses, cases=cases, errors=errors,
                           noise=noise_model)

    def job(rig, selection):
        with progress("study", trials * len(cases)) as advance:
            return study_outputs(paper_study(rig, options, progress=advance, selection=selection))

    return job
