"""The `calib analyze` and `calib poses` commands (registered on :data:`calib.cli.common.app`); a thin layer over
calib.analysis.design_analysis and calib.analysis.set_pose_selection."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from calib.cli.common import (FORCE_OPT, SEED_OPT, SETUP_OPT, URDF_OPT, app, err_console, guarded, print_selection,
                              VERBOSE_OPT, refuse, resolve_rig_paths, say)
from calib.errors import InputError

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
    """Identifiability for any measurement kind and any number of measurement sets: rank after the gauge and the
    nuisance, singular values, observability indices, null space, correlations, base parameters, and the predicted
    held-out accuracy; with several sets, of each set alone and of all together."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    import json

    import numpy as np

    from calib.analysis.base_parameters import write_base_setup
    from calib.analysis.design_analysis import analyze_design, sample_sets
    from calib.analysis.identifiability import AnalysisOptions
    from calib.cli.sets import load_stack, read_setup, set_files
    from calib.files import atomic_write, check_writable
    from calib.measurements.kinds import read_data
    from calib.measurements.stack import SetsData
    from calib.model.rig import default_setup_path

    urdf, setup = resolve_rig_paths(urdf, setup)
    spec = read_setup(urdf, setup)
    names = spec.set_names
    files = set_files(measurements, names, "--measurements", required=len(names) > 1 and bool(measurements))
    several = len(names) > 1
    if files and poses is not None:
        raise InputError(f"give either --measurements {'NAME=' if several else ''}FILE or --poses N, not both.",
                         key="--poses")
    if files:
        refuse(ctx, {"seed": "--seed"}, "with --measurements (it seeds the random poses)")
    options = AnalysisOptions(base_method=base_method)
    inputs = [urdf, setup if setup is not None else default_setup_path(urdf), *files.values()]
    for out in (json_out, base_setup):
        if out is not None:
            check_writable(out, force=force, inputs=inputs)
    stack, _ = load_stack(urdf, spec, verbose)
    if full:
        local = stack.rigs[names[0]].parameter_set("full").error_model  # the generic model, gimbal-free (local)
        stack = stack.with_parameters(stack.parameter_set("full", error_model=local))
    rng = np.random.default_rng(seed)
    if files:
        data = SetsData({name: read_data(files[name], rig) for name, rig in stack.rigs.items()})
    else:
        data = sample_sets(stack, 150 if poses is None else poses, rng)
    reference = sample_sets(stack, {n: len(d) for n, d in data.sets.items()}, np.random.default_rng([seed, 1]))
    analysis = analyze_design(stack, data, options, reference)  # held-out poses of each set: seeded
    report = analysis.joint.report
    say(analysis.to_text())
    if json_out is not None:
        doc = analysis.as_dict()
        for name, entry in doc["sets"].items():
            entry["file"] = str(files[name]) if name in files else None
        atomic_write(json_out, json.dumps({**doc, "seed": seed}, indent=2) + "\n", force=force, inputs=inputs)
        say(f"wrote {json_out}")
    if base_setup is not None:
        source = (", ".join(f"measurements {p}" for p in files.values()) if files else
                  f"{len(data)} random poses, seed {seed}")
        write_base_setup(stack, report.base, base_setup, force=force,
                         comments=[f"base parameter set ({len(report.base)} of {report.n_parameters}, rule "
                                   f"'{base_method}') from calib analyze on {source}",
                                   f"copied from {stack.setup.path}; only [parameters] differs"])
        say(f"wrote {base_setup} ({len(report.base)} parameters)")


POOL_FLAGS = {"limit_margin": "--limit-margin", "screen_margin": "--screen-margin", "robust_sigmas": "--robust-sigmas"}
"""The options of a kind's candidate pool (:func:`calib.measurements.kinds.pool_options`) and their flags."""


@app.command("poses")
@guarded
def poses_command(
    ctx: typer.Context,
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    count: List[str] = typer.Option(..., "--count", help="Number of poses to choose (per set with several "
                                                         "measurement sets; NAME=N for one set's own)."),
    criterion: str = typer.Option("d", "--criterion", help="d (log det), o1, o3 (smallest singular value) or i "
                                                           "(mean predicted model error over reference poses)."),
    pool: Optional[int] = typer.Option(None, "--pool", min=1, help="Candidate poses per set drawn with --seed "
                                                                   "(default: the kind's, 2000 for laser spots, 300 "
                                                                   "for the others, whose poses mostly come from "
                                                                   "inverse kinematics)."),
    reference: Optional[int] = typer.Option(None, "--reference", min=1, help="Reference poses per set for -c i and "
                                                                            "for the report, drawn after the "
                                                                            "candidates (default: the candidates "
                                                                            "themselves)."),
    seed: int = SEED_OPT,
    limit_margin: Optional[float] = typer.Option(None, "--limit-margin", min=0.0, help="Laser spots' pool: extra "
                                                 "joint-limit margin [rad or m] (default 0)."),
    screen_margin: Optional[float] = typer.Option(None, "--screen-margin", min=0.0, help="Laser spots' pool: spots "
                                                  "this far inside the screen [m] (default 0)."),
    robust_sigmas: Optional[float] = typer.Option(None, "--robust-sigmas", min=0.0, help="Laser spots' pool: "
                                                  "candidates stay measurable when spots and incidences move by this "
                                                  "many prior sigmas (0 = nominal only; default 2)."),
    prior: bool = typer.Option(False, "--prior/--no-prior", help="Bayesian design: include the setup's [prior]."),
    given: Optional[List[str]] = typer.Option(None, "--given", help="Poses already measured (measurement or pose "
                                                                    "file; several sets: NAME=FILE per set): choose "
                                                                    "--count more that complement them."),
    exclude: Optional[List[str]] = typer.Option(None, "--exclude", help="Pose file whose poses must not be chosen, "
                                                                        "e.g. an earlier selection whose poses were "
                                                                        "lost (several sets: NAME=FILE)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the poses: laser spots' as a CSV of joint values "
                                                           "[rad or m], the other kinds' in their file format with "
                                                           "the nominal robot's values (several sets: <out "
                                                           "stem>.NAME.csv per set)."),
    force: bool = FORCE_OPT,
) -> None:
    """Choose poses to measure: greedy + exchange on an observability criterion, from a pool of poses valid for
    each measurement set's kind (spots on the screen, a ball in a socket, a point on a plane, ...), judged on the
    information of every set together with each set's nuisance estimated."""
    from calib.analysis.pose_selection import CRITERIA, SelectionOptions
    from calib.cli.sets import load_stack, read_setup, set_files
    from calib.files import check_writable
    from calib.measurements.kinds import KINDS, kind_of, pool_options, pool_size
    from calib.measurements.simulated import simulation_files
    from calib.model.rig import default_setup_path

    if criterion not in CRITERIA:
        raise InputError(f"--criterion must be one of {', '.join(CRITERIA)}, not '{criterion}'.", key="--criterion")
    options = SelectionOptions(criterion=criterion)
    urdf, setup = resolve_rig_paths(urdf, setup)
    spec = read_setup(urdf, setup)
    names = spec.set_names
    counts = _set_counts(count, names)
    given_files = set_files(given, names, "--given", required=False)
    exclude_files = set_files(exclude, names, "--exclude", required=False)
    inputs = [urdf, setup if setup is not None else default_setup_path(urdf), *given_files.values(),
              *exclude_files.values()]
    outs = simulation_files(names, out) if out is not None else {}
    for path in outs.values():
        check_writable(path, force=force, inputs=inputs)
    stack, _ = load_stack(urdf, spec)
    taken = {name: pool_options(kind_of(rig)) for name, rig in stack.rigs.items()}
    unused = {option: flag for option, flag in POOL_FLAGS.items() if not any(option in t for t in taken.values())}
    takers = ", ".join(k for k, m in KINDS.items() if any(option in pool_options(m) for option in unused))
    refuse(ctx, unused, (f"to measurement.kind = \"{stack.rigs[names[0]].kind}\"" if len(names) == 1 else
                         "to a setup whose measurement sets are of kind "
                         + ", ".join(dict.fromkeys(stack.kinds.values())))
           + f" (options of the candidate pool of measurement kind {takers})")
    values = {"limit_margin": limit_margin, "screen_margin": screen_margin, "robust_sigmas": robust_sigmas}
    chosen_options = {name: {o: v for o, v in values.items() if v is not None and o in t} for name, t in taken.items()}
    pools = {name: pool if pool is not None else pool_size(rig) for name, rig in stack.rigs.items()}
    _set_poses(stack, counts, options, pools, seed, prior, exclude_files, outs, force, inputs, given=given_files,
               reference=reference, pool_options=chosen_options,
               pool_given=pool is not None)


def _set_counts(values: list[str], names: tuple[str, ...]) -> dict[str, int]:
    """``{set name: poses to choose}`` from ``--count``: ``N`` for every set, ``NAME=N`` for one set's own.

    Raises:
        InputError: naming ``--count``: a value that is not a positive integer, an unknown set, a set given twice.
    """
    from calib.cli.sets import SET_ARGUMENT
    from calib.errors import suggest

    default, own = None, {}
    for value in values:
        match = SET_ARGUMENT.match(value)
        name, number = match.groups() if match is not None else (None, value)
        if name is not None and name not in names:
            raise InputError(f"--count {value}: '{name}' is not a measurement set of this setup."
                             f"{suggest(name, names)}", key="--count", hint=f"The setup's sets: {', '.join(names)}.")
        try:
            n = int(number)
        except ValueError:
            n = 0
        if n < 1:
            raise InputError(f"--count {value}: the number of poses must be a positive integer.", key="--count")
        if (name is None and default is not None) or name in own:
            raise InputError(f"--count gives {'set ' + repr(name) if name else 'the number of poses'} twice.",
                             key="--count")
        if name is None:
            default = n
        else:
            own[name] = n
    missing = [n for n in names if n not in own and default is None]
    if missing:
        raise InputError(f"--count gives no number of poses for the set{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(missing)}.", key="--count", hint="Give --count N for every set, or "
                                                                       "--count NAME=N per set.")
    return {n: own.get(n, default) for n in names}


def _set_poses(stack, counts: dict[str, int], options, pools_n: dict[str, int], seed: int, prior: bool,
               exclude: dict, outs: dict, force: bool, inputs: list, *, given: dict, reference: Optional[int] = None,
               pool_options: Optional[dict] = None, pool_given: bool = False) -> None:
    """`calib poses` from each set's own candidates: ``pools_n[name]`` poses of its kind
    (:func:`calib.analysis.design_analysis.candidate_sets`, with ``pool_options[name]``), the criterion's choice
    on the stacked information (with the poses of ``given`` counted), each set's file of planned poses in its
    kind's format. The I-criterion and the predicted figures use ``reference`` poses of each kind drawn after the
    pools, or the pools themselves."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    import numpy as np

    from calib.analysis.design_analysis import analyze_case, candidate_sets, sample_sets
    from calib.analysis.set_pose_selection import select_set_poses
    from calib.estimators import Prior
    from calib.files import atomic_write_all
    from calib.measurements.kinds import kind_of, planned_csv, read_planned
    from calib.measurements.kinds import pool_options as options_of
    from calib.measurements.stack import SetsData

    names, one = stack.names, len(stack.names) == 1
    for name, n in counts.items():
        if n > pools_n[name]:
            raise InputError(f"--count {n}{'' if one else f' (set {name})'} is larger than the pool of "
                             f"{pools_n[name]} candidates.", key="--count")
    rng = np.random.default_rng(seed)
    candidates = candidate_sets(stack, pools_n, rng, pool_options)
    measured = {name: read_planned(path, stack.rigs[name]) for name, path in given.items()}
    ref = candidates if reference is None else sample_sets(stack, reference, rng)
    pools = dict(candidates.sets)
    for name, path in exclude.items():
        gone = read_planned(path, stack.rigs[name]).q
        far = np.array([not np.any(np.all(np.abs(gone - q) <= 1e-9, axis=1)) for q in pools[name].q], dtype=bool)
        pools[name] = pools[name].subset(np.flatnonzero(far))
        if counts[name] > len(pools[name]):
            raise InputError(f"--count {counts[name]} is larger than the {len(pools[name])} candidates left after "
                             f"--exclude {path}.", key="--count")
    pools = SetsData(pools)
    the_prior = Prior.from_spec(stack if not one else stack.rigs[names[0]]) if prior else None
    try:
        sel = select_set_poses(stack, pools, counts, options, prior=the_prior,
                               given=SetsData(measured) if measured else None, reference=ref)
    except ValueError as e:  # a given file of other joints or markers than the pool's
        files = ", ".join(str(given[n]) for n in measured)
        raise InputError(f"{files}: its poses cannot be counted with the candidates ({e}).", key="--given") from None
    chosen = {name: pools.sets[name].subset(rows) for name, rows in sel.chosen.items()}

    def with_given(data: dict) -> SetsData:
        return SetsData({n: measured[n].appended(d) if n in measured else d for n, d in data.items()})

    random = {name: pools.sets[name].subset(np.arange(counts[name])) for name in names}
    figures = {label: analyze_case(stack, with_given(data), reference=ref)
               for label, data in (("selected", chosen), ("random", random))}
    named = {"d": "Ds-optimality", "o1": "Ds-optimality (o1)", "o3": "E-optimality of the robot block (o3)",
             "i": "I-optimality (i)"}[options.criterion]
    value = "" if options.criterion in ("d", "o1") else (
        f"smallest singular value {1e3 * sel.value:.4g} mm per scaled unit, " if options.criterion == "o3" else
        f"mean predicted model error {1e3 * sel.value:.4g} mm, ")
    n_given = sum(len(d) for d in measured.values())
    if one:
        what = (f"chose {counts[names[0]]} of {len(pools.sets[names[0]])} candidate poses valid for measurement kind "
                f"{stack.rigs[names[0]].kind}")
        n_ref = f"{len(ref.sets[names[0]])} {'candidate' if reference is None else 'reference'} poses"

        def rms(label: str) -> str:
            return f"{1e3 * figures[label].predicted[names[0]].rms:.4g} mm"

        first = f"the first {counts[names[0]]} candidates"
    else:
        what = "chose " + ", ".join(f"{counts[n]} of {len(pools.sets[n])} candidate poses of set {n} (measurement "
                                    f"kind {stack.rigs[n].kind})" for n in names) + " on the information of every set"
        n_ref = (f"{'the candidate' if reference is None else f'{reference} reference'} poses of each set, every "
                 "set's data together")

        def rms(label: str) -> str:
            return ", ".join(f"{n} {1e3 * figures[label].predicted[n].rms:.4g} mm" for n in names)

        first = "each set's first candidates"
    lines = [(f"given {n_given} measured poses, " if measured else "") +
             f"{what} by {named} (seed {seed}): {value}log det {sel.log_det:.2f} after greedy "
             f"{sel.greedy_log_det:.2f}, {sel.exchanges} exchanges ({sel.stop_reason}), {sel.wall_time:.2f} s",
             f"predicted held-out RMS model error over {n_ref} (Cramér-Rao, nuisance re-fitted): {rms('selected')} "
             f"({first}, a random design: {rms('random')})"]
    worse = [n for n in names if figures["selected"].predicted[n].rms > figures["random"].predicted[n].rms]
    if worse and options.criterion != "i":
        lines.append(f"{named} does not minimise that figure, and the random design predicts less "
                     f"{'here' if one else 'for ' + ', '.join(worse)}: --criterion i (I-optimality) minimises it.")
    say("\n".join(lines))
    report = figures["selected"].report
    if not report.identifiable and the_prior is None:
        # what no pose of the pool sees either (a redundant selection's re-parameterisations) is not the design's doing
        seen = report if report.rank == report.n_parameters else \
            analyze_case(stack, with_given(dict(pools.sets))).report
        lost = [d for d in report.null_space if d.dependent not in {n.dependent for n in seen.null_space}]
        if report.rank < seen.rank:
            pool_rank = (f", where the {sum(len(d) for d in pools.sets.values())} candidates determine {seen.rank}"
                         if seen.rank < report.n_parameters else "")
            err_console.print(
                f"warning: these poses cannot determine every parameter (rank {report.rank} of {report.n_parameters} "
                f"once the gauge and the nuisance are set aside{pool_rank}); not identifiable: "
                + "; ".join(d.describe() for d in (lost or report.null_space)[:8])
                + ". See `calib analyze`, or use --prior.", markup=False, highlight=False, soft_wrap=True)
    if outs:
        effective = {}  # every pool option of the sets' kinds, with the value it had
        for name, rig in stack.rigs.items():
            effective.update({**options_of(kind_of(rig)), **(pool_options or {}).get(name, {})})
        command = (f"calib poses --criterion {options.criterion} --seed {seed}"
                   + (f" --pool {next(iter(pools_n.values()))}" if pool_given else "")
                   + "".join(f" --{o.replace('_', '-')} {v:g}" for o, v in effective.items())
                   + (" --prior" if prior else "") + "".join(f" --given {p}" for p in given.values()))
        comments = (f"{' + '.join(str(counts[n]) for n in names)} poses chosen by {command}",
                    "planned poses: joint values [rad or m] of the nominal robot; any measured columns hold the "
                    "nominal robot's predictions, to be replaced by measurements", *lines)
        written = atomic_write_all({outs[n]: planned_csv(stack.rigs[n], chosen[n], comments) for n in names},
                                   force=force, inputs=inputs)
        say(f"wrote {', '.join(str(p) for p in written)}")
        for name in names:
            if name in measured:
                continue  # the selection made a complete file with the given poses
            try:  # the kind's reader: a socket with one pose, a plane with too few touches, ...
                read_planned(outs[name], stack.rigs[name])
            except InputError as e:
                err_console.print(f"warning: the chosen poses{'' if one else f' of set {name}'} do not make a "
                                  f"complete file of measurement kind {stack.rigs[name].kind}: {e.format()} Choose "
                                  "more poses (--count).", markup=False, highlight=False, soft_wrap=True)
# --- end analyze/poses ---
