"""The files of ``calib run`` for several measurement sets (:class:`~calib.runs.sets.SetsRun`).

``report.md`` and ``results.json`` give, per set, its kind, the σ its rows were weighed with and how it was
obtained, and its registration-only and calibrated figures (training and held out); then the robot's estimate,
one vector over the union of the sets' parameters, and each set's nuisance. The calibrated URDF carries every
estimated origin of every set's chain.
"""

from __future__ import annotations

from calib.estimators import METHOD_NAMES
from calib.measurements.kinds.base import fixed_links_of
from calib.measurements.stack import stacked_urdf
from calib.model.urdf_writer import with_fixed_links
from calib.report.run_tables import figure_table
from calib.report.outputs import RunOutput, _report, urdf_name
from calib.report.results_json import SCHEMA, dumps, plain
from calib.report.tables import Table
from calib.runs.kinds import SigmaEstimate
from calib.runs.sets import SetsRun

SIGMA_RULES = {"estimated": "from the set's own residuals, sqrt(RSS / redundancy), iterated with the fit",
               "floor": "the estimate's floor, 1e-3 of the setup's: the set is fitted exactly",
               "setup": "the setup's, kept fixed (--fixed-sigma)",
               "setup (no degrees of freedom)": "the setup's: the set has no redundancy"}
"""How each set's σ was obtained, in words (:func:`calib.runs.sets.fit_sets`)."""


def sets_output_names(stack) -> tuple[str, ...]:
    """The files a run of several sets writes."""
    return ("report.md", "results.json", urdf_name(next(iter(stack.rigs.values()))))


def calibrated_urdf_of_sets(run: SetsRun) -> str:
    """The URDF text with the estimated errors of every set's chain written in place (shared origins once), and
    each set's estimated frames (markers, a tracked frame, a touching point) as fixed links; a name two sets
    share gets its set's name in front (``tracker_m1``)."""
    cal = run.calibration
    obs = cal.observation
    per_set = {name: fixed_links_of(obs.observations[name], obs.split(cal.result.dk, cal.result.nuisance_estimate)[name][1])
               for name in cal.rig.names}
    counts: dict[str, int] = {}
    for links in per_set.values():
        for link in links:
            counts[link[0]] = counts.get(link[0], 0) + 1
    links = [(f"{name}_{n}" if counts[n] > 1 else n, parent, M) for name, ls in per_set.items() for n, parent, M in ls]
    return with_fixed_links(stacked_urdf(cal.rig, cal.result.dk), links)


def sigma_json(est: SigmaEstimate) -> dict:
    """One set's σ: value, how obtained (with the rule in words), the setup's, fits, redundancy."""
    return {"value_m": est.value, "source": est.source, "setup_m": est.setup, "iterations": est.iterations,
            "dof": est.dof, "rule": SIGMA_RULES.get(est.source, est.source)}


def sets_results(run: SetsRun) -> dict:
    """The ``results.json`` document of a run of several measurement sets."""
    cal, r, o = run.calibration, run.result, run.options
    rig = next(iter(run.stack.rigs.values()))
    std = r.std
    p = len(r.parameters)
    sets = {}
    for name, data in run.data.sets.items():
        held = run.test.get(name)
        sets[name] = {"kind": run.stack.rigs[name].kind, "poses": len(data), "test_poses": len(held) if held else 0,
                      "measurements": str(data.source) if data.source else None,
                      "test_measurements": str(held.source) if held is not None and held.source else None,
                      "sigma": sigma_json(cal.sigmas[name]),
                      "figures": [{"set": f.set, "model": f.model, "poses": f.poses, **f.figures}
                                  for f in run.figures[name]]}
    return plain({
        "schema": SCHEMA, "job": "calibration", "kind": "calibration from several measurement sets",
        "robot": rig.robot.name, "urdf": str(rig.robot.path), "setup": str(run.stack.setup.path),
        "method": r.method, "loss": o.loss, "prior": o.use_prior,
        "converged": r.converged, "stop_reason": r.stop_reason, "message": r.message, "wall_time_s": r.wall_time,
        "units": {"distances": "mm", "parameters": "m, rad", "nuisance": "m, rad", "sigma": "m"},
        "sets": sets,
        "parameter_count": {"candidates": len(run.stack.parameters), "gauge": list(cal.selection.gauge),
                            "estimated": p, "rank": int(cal.selection.rank), "nuisance": len(r.nuisance)},
        "gauge": {"fixed_at_nominal": list(cal.selection.gauge), "rank_without_gauge": cal.selection.rank,
                  "rank_total": cal.selection.total_rank},
        "parameter_selection": {"preset": cal.rig.preset, "error_model": cal.rig.parameters.error_model,
                                "n_estimated": p, "estimated": list(cal.rig.parameters.names)},
        "parameters": [{"name": q.name, "unit": q.unit, "estimate": float(v), "std": plain(float(s))}
                       for q, v, s in zip(r.parameters, r.dk, std[:p])],
        "nuisance": [{"name": n, "unit": u, "estimate": float(v), "std": plain(float(s))}
                     for n, u, v, s in zip(r.nuisance.names, r.nuisance.units, r.nuisance_estimate, std[p:])],
    })


def sets_table(run: SetsRun, terminal: bool = False) -> Table:
    """Per set: kind, poses, the σ used [mm] and how it was obtained, the setup's σ [mm], its redundancy."""
    cal = run.calibration
    rows = tuple((name, run.stack.rigs[name].kind, str(len(data)), f"{1e3 * cal.sigmas[name].value:.4g}",
                  cal.sigmas[name].source, f"{1e3 * cal.sigmas[name].setup:.4g}", str(cal.sigmas[name].dof))
                 for name, data in run.data.sets.items())
    note = "" if terminal else ("Each set's rows are weighed by its own σ; σ is estimated from the set's residuals "
                                "over its redundancy (its rows less its share of the unknowns), unless "
                                "--fixed-sigma keeps the setup's (docs/fusion.md).")
    return Table("Measurement sets", ("Set", "Kind", "Poses", "σ [mm]", "σ from", "Setup σ [mm]", "Redundancy"),
                 rows, note=note)


def set_figure_tables(run: SetsRun, terminal: bool = False) -> tuple[Table, ...]:
    """Each set's registration-only and calibrated figures (:func:`calib.report.run_tables.figure_table`)."""
    out = []
    for name, rows in run.figures.items():
        table = figure_table(_Rows(rows), terminal)
        out.append(Table(f"Figures of set {name} ({run.stack.rigs[name].kind})", table.header, table.rows,
                         note=table.note))
    return tuple(out)


class _Rows:
    """The figure rows of one set, as :func:`~calib.report.run_tables.figure_table` reads a run's."""

    def __init__(self, figures) -> None:
        self.figures = figures


def parameter_table(run: SetsRun) -> Table:
    """The estimated robot errors and their standard deviations [mm, deg]."""
    import numpy as np

    r = run.result
    rows = []
    for q, v, s in zip(r.parameters, r.dk, r.std):
        factor, unit = (1e3, "mm") if q.unit == "m" else (float(np.rad2deg(1.0)), "deg")
        rows.append((q.name, unit, f"{factor * v:.4f}", f"{factor * s:.4f}" if np.isfinite(s) else "inf"))
    return Table("Estimated errors", ("Parameter", "Unit", "Estimate", "Std"), tuple(rows))


def sets_outputs(run: SetsRun) -> RunOutput:
    """report.md, results.json and the calibrated URDF of a run of several measurement sets."""
    cal, r, o = run.calibration, run.result, run.options
    rig = next(iter(run.stack.rigs.values()))
    described = ", ".join(f"`{n}` ({run.stack.rigs[n].kind}, {len(d)} poses)" for n, d in run.data.sets.items())
    intro = [f"Calibration of `{rig.robot.name}` from {len(run.data.sets)} measurement sets: {described}, with "
             f"{METHOD_NAMES[o.method]}, loss `{o.loss}`, prior {'on' if o.use_prior else 'off'}: "
             f"{'converged' if r.converged else 'did NOT converge'}; {r.message}",
             f"One vector of {len(r.parameters)} robot errors over the union of the sets' parameters, with "
             f"{len(r.nuisance)} nuisance parameters (each set's own); the data determine "
             f"{cal.selection.rank} independent combinations of them (the rank once the nuisance is fitted); gauge "
             f"fixed at nominal: {', '.join(cal.selection.gauge) or 'none'}."]
    tables = (sets_table(run), *set_figure_tables(run), parameter_table(run))
    results = sets_results(run)
    files = {"report.md": _report(f"calib run — {rig.robot.name} (several measurement sets)", intro, tables, ()),
             "results.json": dumps(results), urdf_name(rig): calibrated_urdf_of_sets(run)}
    terminal = (sets_table(run, terminal=True), *set_figure_tables(run, terminal=True))
    return RunOutput(run, tables, terminal, results, files)


__all__ = ["calibrated_urdf_of_sets", "sets_output_names", "sets_outputs", "sets_results"]
