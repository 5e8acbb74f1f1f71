"""``results.json`` of ``calib run``, written from the typed run objects.

The keys are documented in docs/running.md; :data:`SCHEMA` is the version of a calibration's document. Distances are in mm, times in s,
parameters in m and rad; a number that is not finite (an empty testing set)
is ``null``. Figures aggregated over trials are ``{"mean", "std", "n"}``,
yes/no figures ``{"fraction_true"}``, stop reasons the list of distinct reasons.
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Mapping

import numpy as np

from calib.analysis.auto_selection import BaseSelection
from calib.model.rig import Rig
from calib.runs.fit import SigmaEstimate
from calib.runs.kinds import PlacementRow
from calib.runs.run import Run, SetRun
from calib.runs.study import StudyRun
from calib.study.figures import StudyCase, StudyFigures


SCHEMA = 1
"""Version of the calibration's ``results.json`` (key ``schema``): one document for every measurement kind."""


def plain(obj):
    """``obj`` as JSON-ready data: dataclasses and mappings as dicts, NaN and inf as None."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def dumps(doc: dict) -> str:
    """The JSON text of ``doc``, indented, with a final newline."""
    return json.dumps(plain(doc), indent=1) + "\n"


def parameter_entries(rig: Rig, estimate: np.ndarray, std: np.ndarray, true: np.ndarray | None = None) -> list[dict]:
    """``results.json`` entries: name, symbol, unit, estimate, std, true (if known), paper_index (paper model)."""
    out = []
    for i, p in enumerate(rig.parameters):
        entry = {"name": p.name, "symbol": p.symbol, "unit": p.unit, "estimate": float(estimate[i]),
                 "std": plain(float(std[i]))}
        if true is not None:
            entry["true"] = float(true[i])
        if p.paper_index is not None:
            entry["paper_index"] = p.paper_index
        out.append(entry)
    return out


# ------------------------------------------------------------------ study
def _table4_row(case: StudyCase) -> dict:
    row: dict = {}
    for method, fit in case.noisy.items():
        row[method] = {"calibration": fit.after.calibration, "testing": fit.after.testing,
                       "iterations": fit.iterations, "time_s": fit.time_s, "converged": fit.converged,
                       "stop_reason": fit.stop_reason}
    row["predicted"] = {"calibration": case.predicted.calibration, "testing": case.predicted.testing}
    return row


def figures_json(figures: StudyFigures) -> dict:
    """Tables II-IV keyed as ``table2[n][set][laser]``, ``table3[n][method]``, ``table4[n][method][set][laser]``."""
    return plain({
        "table2": {c.n_calibration: {"calibration": c.before.calibration, "testing": c.before.testing}
                   for c in figures.cases},
        "table3": {c.n_calibration: c.noise_free for c in figures.cases},
        "table4": {c.n_calibration: _table4_row(c) for c in figures.cases},
    })


def study_results(run: StudyRun) -> dict:
    """The study's ``results.json`` document."""
    o, rig, first = run.options, run.rig, run.first
    return plain({
        "schema": SCHEMA, "job": "simulated study", "kind": "simulated study",
        "robot": rig.robot.name, "urdf": str(rig.robot.path), "setup": str(rig.setup.path),
        "options": {"seed": o.seed, "trials": o.trials, "n_poses": o.n_poses, "cases": list(o.cases),
                    "errors": o.errors, "noise": run.noise.describe(),
                    "ekf": {"q": o.ekf.q, "r": o.ekf.r, "p0": o.ekf.p0, "tol": o.ekf.tol}},
        "units": {"distances": "mm", "times": "s", "parameters": "m, rad"},
        "methods": {"lm": "damped least squares (Levenberg-Marquardt)", "lse": "Gauss-Newton (the paper's LSE)",
                    "ekf": "the paper's iterated EKF"},
        "trials": [{"seed": t.seed, **figures_json(t.figures)} for t in run.trials],
        **({"aggregate": figures_json(run.figures)} if run.aggregated else {}),
        "parameters_case": run.largest_case, "parameters_seed": first.seed,
        "parameters": parameter_entries(rig, first.estimate, first.std, first.dk_true),
        **selection_entry(rig, run.selection),
    })


# ------------------------------------------------------------------ calibration
def _placement_json(row: PlacementRow) -> dict:
    def figures(f) -> dict:
        return {"consistency_rms_mm": 1e3 * f.consistency_rms, "distance_error_mm": 1e3 * f.distance_error}

    return {"placement": row.placement, "poses": row.poses, "nominal": figures(row.nominal),
            "calibrated": figures(row.calibrated)}


def nuisance_entries(run: Run) -> list[dict]:
    """``nuisance``: name, unit, estimate, std of each nuisance parameter (SI; std None when not finite); with
    several sets each name starts with its set's (``tracker.marker.m1.z``)."""
    r = run.result
    std = r.std[len(r.parameters):]
    return [{"name": n, "unit": u, "estimate": float(v), "std": plain(float(s))}
            for n, u, v, s in zip(r.nuisance.names, r.nuisance.units, r.nuisance_estimate, std)]


def parameter_count(run: Run) -> dict:
    """How many parameters the run estimated, in the words and numbers the report and ``results.json`` share.

    ``candidates``: the setup's selection (several sets: the union of theirs); ``gauge``: fixed at nominal;
    ``estimated``: the columns of the fit (``selection`` ``"base"``: a base set; ``"all"``: every candidate but
    the gauge); ``rank``: the directions the data determine once the nuisance is fitted (the rest the prior
    holds); ``nuisance``: the sets' own unknowns; ``base_first_order_sigma_m``: per set, the σ a base set's fit
    reached when it fitted only to first order and every candidate was estimated instead
    (:func:`calib.runs.fit.fit_stack`), else empty.
    """
    cal = run.calibration
    sel = cal.selection
    return {"candidates": len(run.stack.parameters), "gauge": list(sel.gauge), "selection": cal.rule,
            "estimated": len(run.base.parameters), "rank": int(sel.rank), "nuisance": len(run.result.nuisance),
            "base_first_order_sigma_m": {n: float(v) for n, v in cal.first_order.items()}}


def _split_json(s: SetRun) -> dict | None:
    split = s.split
    if split is None:
        return None
    return {"seed": split.seed, "test_fraction": split.test_fraction,
            "calibration_lines": list(split.calibration_lines), "testing_lines": list(split.testing_lines),
            "test_measurements": split.test_source, "rejected_lines": list(s.rejected_lines)}


def _outliers_json(s: SetRun) -> dict:
    outliers = s.outliers
    return {"threshold_sigmas": outliers.threshold, "sigma_m": outliers.sigma,
            "poses": [{"pose": p.pose, "line": p.line, "item": p.item,
                       "residual_mm": round(1e3 * p.residual, 3), "sigmas": round(p.sigmas, 2)}
                      for p in outliers.poses],
            "rejected_lines": list(s.rejected_lines)}


def set_entry(s: SetRun) -> dict:
    """One measurement set of the run: its kind, files, poses, σ (value and how obtained), figures, placements,
    split, outliers and geometry.

    ``figures`` rows are the training and held-out figures of each model, the "registration only" baseline
    (the nominal robot, the nuisance fitted) first; a calibrated held-out row has ``predicted_rms_mm``. A row whose
    nuisance, fitted to its own poses, fits them exactly has null figures and a ``reason``
    (:func:`calib.runs.kinds.exact_fit`).
    """
    data, test = s.data, s.test
    return {"kind": s.kind, "poses": len(data), "test_poses": len(test) if test is not None else 0,
            "measurements": str(data.source) if data.source else None,
            "test_measurements": str(test.source) if test is not None and test.source else None,
            "sigma": sigma_entry(s.calibration.sigma_estimate),
            "figures": [{"set": f.set, "model": f.model, "poses": f.poses, **f.figures,
                         **({"reason": f.reason} if f.reason is not None else {})} for f in s.figures],
            "placements": {k: [_placement_json(row) for row in f] for k, f in s.placements.items()},
            "split": _split_json(s), "outliers": _outliers_json(s), "geometry": s.geometry.as_dict(),
            "away_from_data": s.workspace.as_dict() if s.workspace is not None else None}


def calibration_results(run: Run) -> dict:
    """The ``results.json`` document of a calibration from one measurement set or several (schema :data:`SCHEMA`).

    ``sets`` holds each measurement set by its name (kind, poses, σ, figures, placements, split, outliers,
    geometry); ``parameters`` are the estimated robot errors, one vector over every set's chain
    (``parameter_count`` says how many and what the data determine); ``nuisance`` every set's nuisance values
    about their references. With one set, its ``measurements``, ``sigma_m``, ``split``, ``outliers`` and
    ``geometry`` (the frames and points the nuisance places, in the chain base's ``frame``,
    :class:`~calib.measurements.kinds.geometry.KindGeometry`) are also at the top.
    """
    o, r, cal = run.options, run.result, run.calibration
    rig = next(iter(run.stack.rigs.values()))
    count = parameter_count(run)
    index = {p.name: p.paper_index for p in run.stack.parameters}
    one = None if run.several else run.only
    doc = {
        "schema": SCHEMA, "job": "calibration",
        "kind": one.kind if one is not None else "calibration from several measurement sets",
        "robot": rig.robot.name, "urdf": str(rig.robot.path), "setup": str(run.stack.setup.path),
        **({"measurements": str(one.data.source) if one.data.source else None} if one is not None else {}),
        "method": r.method, "loss": o.loss, "prior": o.use_prior, "prior_on": _prior_on(run),
        "prior_scale": prior_scale_entry(run),
        "converged": r.converged, "stop_reason": r.stop_reason, "message": r.message,
        "estimate_is_last_good": not r.converged or not r.best_estimate_is_last,
        "iterations": r.iterations, "wall_time_s": r.wall_time,
        **({"sigma_m": one.calibration.sigma, "split": _split_json(one)} if one is not None else {}),
        **selection_entry(run.base, run.auto_selection),
        "units": {"distances": "mm", "parameters": "m, rad", "nuisance": "m, rad", "sigma": "m"},
        "parameter_count": count,
        "gauge": {"fixed_at_nominal": list(cal.selection.gauge),
                  "sigma_over_sigma_max": cal.selection.gauge_sigma_ratio,
                  "rank_without_gauge": cal.selection.rank, "rank_total": cal.selection.total_rank,
                  "dropped": [d.describe() for d in cal.selection.null]},
        "not_seen": [{"direction": d.describe(), "terms": [[n, c] for n, c in d.terms]} for d in cal.blind],
        "sets": {name: set_entry(s) for name, s in run.sets.items()},
        **({"outliers": _outliers_json(one)} if one is not None else {}),
        "parameters": [{"name": p.name, "symbol": p.symbol, "unit": p.unit, "estimate": float(v),
                        "std": plain(float(s)), **({"paper_index": index[p.name]} if index.get(p.name) else {})}
                       for p, v, s in zip(run.base.parameters, r.dk, r.std)],
        "nuisance": nuisance_entries(run),
        **({"geometry": one.geometry.as_dict()} if one is not None else {}),
    }
    return plain(doc)


SIGMA_RULES = {"estimated": "from the set's own residuals, sqrt(sum e^2 / r) with r its redundancy (its rows less "
                            "its nuisance's rank and its share of the directions the data determine, prior included; "
                            "inliers only with a robust loss), iterated with the fit at the setup's prior scale",
               "evidence": "the same rule with the prior's scale chosen from the data too (lambda^2 = |u|^2 / gamma): "
                           "sqrt(sum e^2 / r), r = rows - nuisance rank - the set's share of gamma",
               "floor": "the estimate fell to its floor (1e-3 of the setup's sigma): the set is fitted exactly",
               "setup": "the setup's sigma, kept fixed (--fixed-sigma)", "given": "given as an option, kept fixed",
               "setup (online EKF)": "the setup's sigma and prior, kept: the online EKF takes the poses one at a "
                                     "time and cannot see the residuals of poses to come",
               "setup (no degrees of freedom)": "the setup's: the set's redundancy is below 1"}
"""How a set's σ was obtained, in words (:mod:`calib.runs.fit`)."""


def sigma_entry(est: SigmaEstimate | None) -> dict | None:
    """How a set's σ was obtained (:class:`~calib.runs.fit.SigmaEstimate`), with the rule in words (``dof``: the
    set's redundancy, rounded)."""
    if est is None:
        return None
    return {"value_m": est.value, "source": est.source, "setup_m": est.setup, "iterations": est.iterations,
            "dof": est.dof, "rule": SIGMA_RULES.get(est.source, est.source)}


def prior_scale_entry(run: Run) -> dict | None:
    """The multiplier of the setup's prior scales (:class:`~calib.estimators.evidence.PriorScale`), None without
    a prior: ``value`` times ``[prior]`` (10 mm, 1 deg by default) per physical error."""
    if not run.options.use_prior:
        return None
    scale = run.calibration.prior_scale
    prior = run.stack.setup.prior
    rules = {"setup": "the setup's [prior] as given",
             "evidence": "chosen from the data: the fixed point of the evidence (lambda^2 = |u|^2 / gamma), "
                         "u the estimate in the setup prior's units"}
    return {"value": scale.value, "rule": scale.rule, "how": rules.get(scale.rule, scale.rule),
            "length_sigma_m": scale.value * prior.length_sigma, "angle_sigma_rad": scale.value * prior.angle_sigma,
            "effective_parameters": plain(scale.effective_parameters), "fits": scale.fits}


def _prior_on(run: Run) -> str | None:
    """What the prior is on, in words (None without a prior)."""
    if not run.options.use_prior:
        return None
    if run.calibration.selection.dependent and run.base is run.calibration.selection.rig:
        return "the physical errors (setup [prior]); on the base set as its marginal, correlated"
    return "the physical errors (setup [prior]), independent per parameter"


def selection_entry(rig: Rig, selection: BaseSelection | None) -> dict:
    """``parameter_selection``: what was estimated, and for ``preset = "auto"`` what was dropped and why."""
    if selection is not None:
        return {"parameter_selection": selection.as_dict()}
    return {"parameter_selection": {"preset": rig.preset, "error_model": rig.parameters.error_model,
                                    "n_base": len(rig.parameters), "base": list(rig.parameters.names)}}
