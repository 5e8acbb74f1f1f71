"""The `calib analyze` and `calib poses` commands (registered on :data:`calib.cli.common.app`); a thin layer over calib.analysis.identifiability and calib.analysis.pose_selection."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from calib.cli.common import (FORCE_OPT, SEED_OPT, SETUP_OPT, URDF_OPT, app, console, err_console, guarded,
                              print_selection, VERBOSE_OPT, refuse, resolve_rig_paths)
from calib.errors import InputError

def _design_data(rig, measurements: Optional[Path], poses: Optional[int], seed: int):
    """The design to analyse: a measurement file's (its poses and labels), or N random poses valid for the kind
    (default 150) with their noise-free nominal data."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    import numpy as np

    from calib.analysis.kind_analysis import sample_design_data
    from calib.measurements.kinds import read_data

    if measurements is not None:
        return read_data(measurements, rig)
    return sample_design_data(rig, 150 if poses is None else poses, np.random.default_rng(seed))


@app.command()
@guarded
def analyze(
    ctx: typer.Context,
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    measurements: Optional[List[str]] = typer.Option(None, "--measurements", help="Analyse the poses (and labels) "
                                                                                   "of this measurement file (its "
                                                                                   "measured values are not used); "
                                                                                   "several sets: NAME=FILE per set."),
    poses: Optional[int] = typer.Option(None, "--poses", min=1, help="Analyse N random poses valid for the setup's "
                                                                     "measurement kind, drawn with --seed (default "
                                                                     "150)."),
    seed: int = SEED_OPT,
    full: bool = typer.Option(False, "--full", help="Analyse the generic model (all six parameters on every joint "
                                                    "origin) instead of the setup's selection."),
    base_method: str = typer.Option("ordered", "--base-method", help="Base parameter rule: ordered (D-H kinds first, "
                                                                     "pose-independent) or qr (column pivoting)."),
    base_setup: Optional[Path] = typer.Option(None, "--base-setup", help="Write a copy of the setup that estimates "
                                                                         "the base parameter set."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write the report as JSON."),
    verbose: bool = VERBOSE_OPT,
    force: bool = FORCE_OPT,
) -> None:
    """Identifiability for any measurement kind: rank after the gauge and the nuisance, singular values,
    observability indices, null space, correlations, base parameters, and the predicted held-out accuracy."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    import json

    import numpy as np

    from calib.analysis.identifiability import AnalysisOptions
    from calib.analysis.kind_analysis import analyze_kind, sample_design_data
    from calib.analysis.base_parameters import write_base_setup
    from calib.files import atomic_write, check_writable
    from calib.analysis.auto_selection import load_calibration_rig
    from calib.model.rig import default_setup_path

    from calib.cli.common import given
    from calib.cli.sets import analyze_sets_command, set_files, setup_set_names

    urdf, setup = resolve_rig_paths(urdf, setup)
    names = setup_set_names(urdf, setup)
    if len(names) > 1:  # several measurement sets: each alone and all together (calib.cli.sets)
        return analyze_sets_command(urdf, setup, names, measurements, poses=poses, seed=seed, json_out=json_out,
                                    force=force, refused={"--full": full, "--base-setup": base_setup is not None,
                                                          "--base-method": given(ctx, "base_method")})
    measurements = set_files(measurements, names, "--measurements", required=False).get(names[0])
    if measurements is not None and poses is not None:
        raise InputError("give either --measurements FILE or --poses N, not both.", key="--poses")
    if measurements is not None:
        refuse(ctx, {"seed": "--seed"}, "with --measurements (it seeds the random poses)")
    options = AnalysisOptions(base_method=base_method)
    urdf, setup = resolve_rig_paths(urdf, setup)
    inputs = [urdf, setup if setup is not None else default_setup_path(urdf), measurements]
    for out in (json_out, base_setup):
        if out is not None:
            check_writable(out, force=force, inputs=inputs)
    rig, selection = load_calibration_rig(urdf, setup)
    print_selection(selection, verbose)
    if full:
        rig = rig.with_parameters(rig.parameter_set("full"))  # the generic model, gimbal-free (local)
    data = _design_data(rig, measurements, poses, seed)
    reference = sample_design_data(rig, len(data), np.random.default_rng([seed, 1]))  # held-out poses, seeded
    analysis = analyze_kind(rig, data, options, reference)
    report = analysis.report
    console.print(analysis.to_text(), markup=False, highlight=False, soft_wrap=True)
    if json_out is not None:
        atomic_write(json_out, json.dumps(analysis.as_dict(), indent=2) + "\n", force=force, inputs=inputs)
        console.print(f"wrote {json_out}", markup=False, highlight=False, soft_wrap=True)
    if base_setup is not None:
        source = (f"measurements {measurements}" if measurements is not None else
                  f"{len(data)} random poses, seed {seed}")
        write_base_setup(rig, report.base, base_setup, force=force,
                         comments=[f"base parameter set ({len(report.base)} of {report.n_parameters}, rule "
                                   f"'{base_method}') from calib analyze on {source}",
                                   f"copied from {rig.setup.path}; only [parameters] differs"])
        console.print(f"wrote {base_setup} ({len(report.base)} parameters)", markup=False, highlight=False,
                      soft_wrap=True)


@app.command("poses")
@guarded
def poses_command(
    ctx: typer.Context,
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    count: int = typer.Option(..., "--count", min=1, help="Number of poses to choose."),
    criterion: str = typer.Option("d", "--criterion", help="d (log det), o1, o3 (smallest singular value) or i "
                                                           "(mean predicted spot variance over reference poses)."),
    pool: Optional[int] = typer.Option(None, "--pool", min=1, help="Candidate poses drawn with --seed (default 2000 "
                                                                   "with a screen, 300 for the kinds whose poses "
                                                                   "come from inverse kinematics)."),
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
    """Choose poses to measure: greedy + exchange on an observability criterion, from a pool of poses valid for the
    setup's measurement kind (spots on the screen, a ball in a socket, a point on a plane, ...)."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    import numpy as np

    from calib.analysis.accuracy import predicted_mean
    from calib.analysis.identifiability import analyze as analyze_poses
    from calib.estimators import Prior
    from calib.files import check_writable
    from calib.analysis.pose_selection import (PoolOptions, SelectionOptions, candidate_pool, design_covariance,
                                              select_poses, without_poses)
    from calib.analysis.auto_selection import load_calibration_rig
    from calib.measurements.dataset import read_poses, write_poses
    from calib.model.rig import default_setup_path

    from calib.analysis.pose_selection import CRITERIA

    if criterion not in CRITERIA:
        raise InputError(f"--criterion must be one of {', '.join(CRITERIA)}, not '{criterion}'.", key="--criterion")
    options = SelectionOptions(criterion=criterion)
    urdf, setup = resolve_rig_paths(urdf, setup)
    inputs = [urdf, setup if setup is not None else default_setup_path(urdf), given, exclude]
    if out is not None:
        check_writable(out, force=force, inputs=inputs)
    rig, _ = load_calibration_rig(urdf, setup)
    if rig.setup.screen is None:  # no screen: the kind's own valid poses and its nuisance (calib.analysis.kind_pose_selection)
        from calib.cli.common import given as was_given

        refuse(ctx, {"screen_margin": "--screen-margin", "robust_sigmas": "--robust-sigmas",
                     "limit_margin": "--limit-margin"},
               f"to measurement.kind = \"{rig.kind}\" (they shape a pool of spots on a screen)")
        _kind_poses(rig, count, options, 300 if pool is None else pool, seed, prior, exclude, out, force, inputs,
                    given=given, reference=reference if was_given(ctx, "reference") else None)
        return
    pool = 2000 if pool is None else pool
    if count > pool:
        raise InputError(f"--count {count} is larger than the pool of {pool} candidates.", key="--count")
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


def _kind_poses(rig, count: int, options, pool: int, seed: int, prior: bool, exclude: Optional[Path],
                out: Optional[Path], force: bool, inputs: list, *, given: Optional[Path] = None,
                reference: Optional[int] = None) -> None:
    """`calib poses` for a kind without a screen: a pool of its valid poses, the criterion's choice (with the poses
    of ``given`` counted), the kind's file. The I-criterion and the predicted figure use ``reference`` poses of the
    kind drawn after the pool, or the pool itself."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    import numpy as np

    from calib.analysis.kind_analysis import analyze_kind, sample_design_data
    from calib.analysis.kind_pose_selection import select_kind_poses
    from calib.estimators import Prior
    from calib.files import atomic_write
    from calib.measurements.kinds import read_data

    if count > pool:
        raise InputError(f"--count {count} is larger than the pool of {pool} candidates.", key="--count")
    rng = np.random.default_rng(seed)
    candidates = sample_design_data(rig, pool, rng)
    measured = read_data(given, rig) if given is not None else None
    ref = candidates if reference is None else sample_design_data(rig, reference, rng)
    if exclude is not None:
        gone = read_data(exclude, rig).q
        far = np.array([not np.any(np.all(np.abs(gone - q) <= 1e-9, axis=1)) for q in candidates.q], dtype=bool)
        candidates = candidates.subset(np.flatnonzero(far))
        if count > len(candidates):
            raise InputError(f"--count {count} is larger than the {len(candidates)} candidates left after "
                             f"--exclude {exclude}.", key="--count")
    the_prior = Prior.from_spec(rig) if prior else None
    try:
        sel = select_kind_poses(rig, candidates, count, options, prior=the_prior, given=measured, reference=ref)
    except ValueError as e:  # a given file of other joints or markers than the pool's
        raise InputError(f"{given}: its poses cannot be counted with the candidates ({e}).", key="--given") from None
    chosen = candidates.subset(sel.index)

    def with_given(data):
        return data if measured is None else measured.appended(data)

    figures = {name: analyze_kind(rig, with_given(data), reference=ref)
               for name, data in (("selected", chosen), ("random", candidates.subset(np.arange(count))))}
    named = {"d": "Ds-optimality", "o1": "Ds-optimality (o1)", "o3": "E-optimality of the robot block (o3)",
             "i": "I-optimality (i)"}[options.criterion]
    value = "" if options.criterion in ("d", "o1") else (
        f"smallest singular value {1e3 * sel.value:.4g} mm per scaled unit, " if options.criterion == "o3" else
        f"mean predicted model error {1e3 * sel.value:.4g} mm, ")
    lines = [(f"given {len(measured)} measured poses, " if measured is not None else "") +
             f"chose {count} of {len(candidates)} candidate poses valid for measurement kind {rig.kind} by {named} "
             f"(seed {seed}): {value}log det {sel.log_det:.2f} after greedy {sel.greedy_log_det:.2f}, {sel.exchanges} "
             f"exchanges ({sel.stop_reason}), {sel.wall_time:.2f} s",
             f"predicted held-out RMS model error over {len(ref)} {'candidate' if reference is None else 'reference'}"
             f" poses (Cramér-Rao, nuisance re-fitted): {1e3 * figures['selected'].predicted_rms:.4g} mm (the first "
             f"{count} candidates, a random design: {1e3 * figures['random'].predicted_rms:.4g} mm)"]
    console.print("\n".join(lines), markup=False, highlight=False, soft_wrap=True)
    report = figures["selected"].report
    if not report.identifiable and the_prior is None:
        err_console.print(f"warning: these poses cannot determine every parameter (rank {report.rank} of "
                          f"{report.n_parameters} once the gauge and the nuisance are set aside); not identifiable: "
                          + "; ".join(d.describe() for d in report.null_space[:8])
                          + ". See `calib analyze`, or use --prior.", markup=False, highlight=False, soft_wrap=True)
    if out is not None:
        comments = (f"{count} poses chosen by calib poses --criterion {options.criterion} --seed {seed} --pool {pool}"
                    + (" --prior" if prior else "") + (f" --given {given}" if given is not None else ""),
                    "planned poses: joint values [rad or m] of the nominal robot; any measured columns hold the "
                    "nominal robot's predictions, to be replaced by measurements", *lines)
        atomic_write(out, chosen.to_csv(comments), force=force, inputs=inputs)
        console.print(f"wrote {out}", markup=False, highlight=False, soft_wrap=True)
        try:  # the kind's reader: a socket with one pose, a plane with too few touches, ... (with --given, the
            read_data(out, rig) if measured is None else None  # selection made a complete file with its poses)
        except InputError as e:
            err_console.print(f"warning: the chosen poses do not make a complete file of measurement kind {rig.kind}: "
                              f"{e.format()} Choose more poses (--count).", markup=False, highlight=False,
                              soft_wrap=True)
# --- end analyze/poses ---
