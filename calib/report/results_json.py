"""``results.json`` of ``calib run``, written from the typed run objects.

The keys are documented in docs/running.md. Distances are in mm, times in s,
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
from calib.runs.calibration import CalibrationRun, SetFigures
from calib.runs.kinds import HeldOutResiduals, KindRun, PlacementRow
from calib.runs.study import StudyRun
from calib.study.figures import StudyCase, StudyFigures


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
        "kind": "simulated study",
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
def _set_json(rig: Rig, f: SetFigures) -> dict:
    mm = {l: float(v * 1e3) for l, v in zip(rig.laser_names, f.predicted_model_error)}
    measured = {l: float(v * 1e3) for l, v in zip(rig.laser_names, f.predicted_measured_distance)}
    return {"poses": f.poses, "before": f.before.as_dict(), "after": f.after.as_dict(),
            "predicted_model_error": mm, "predicted_measured_distance": measured}


def calibration_results(run: CalibrationRun) -> dict:
    """The calibration's ``results.json`` document."""
    rig, data, o, r = run.rig, run.data, run.options, run.result
    return plain({
        "kind": "calibration from measurements",
        "robot": rig.robot.name, "urdf": str(rig.robot.path), "setup": str(rig.setup.path),
        "measurements": str(data.source) if data.source else None,
        "method": r.method, "loss": o.loss, "prior": o.use_prior,
        "converged": r.converged, "stop_reason": r.stop_reason, "message": r.message,
        "estimate_is_last_good": not r.converged or not r.best_estimate_is_last,
        "iterations": r.iterations, "wall_time_s": r.wall_time,
        "sigma_m": r.sigma, "sigma_estimated": r.sigma_estimated,
        "split": {"seed": run.split.seed, "test_fraction": run.split.test_fraction,
                  "calibration_lines": data.lines[run.split.calibration].tolist(),
                  "testing_lines": data.lines[run.split.testing].tolist(),
                  "test_measurements": str(run.test.source) if run.test is not None and run.test.source else None},
        "identifiability": {"rank": run.identifiability.rank, "n_parameters": run.identifiability.n_parameters,
                            "condition": run.identifiability.condition_number,
                            "unidentifiable": list(run.identifiability.redundant),
                            "rule": run.identifiability.rule_text()},
        "units": {"distances": "mm", "parameters": "m, rad"},
        "sets": {"calibration": _set_json(rig, run.calibration),
                 **({"testing": _set_json(rig, run.testing)} if run.testing is not None else {})},
        "outliers": {"threshold_sigmas": run.outliers.threshold, "sigma_m": run.outliers.sigma,
                     "spots": run.outliers.rows(), "rejected_lines": list(run.rejected_lines)},
        "parameters": parameter_entries(rig, r.estimate, r.std),
        **selection_entry(rig, run.selection),
    })


# ------------------------------------------------------------------ kinds with nuisance parameters
def _placement_json(row: PlacementRow) -> dict:
    def figures(f) -> dict:
        return {"consistency_rms_mm": 1e3 * f.consistency_rms, "distance_error_mm": 1e3 * f.distance_error}

    return {"placement": row.placement, "poses": row.poses, "nominal": figures(row.nominal),
            "calibrated": figures(row.calibrated)}


def _kind_set_json(figures) -> dict | list:
    if isinstance(figures, HeldOutResiduals):
        return {"poses": figures.poses, "rms_mm": 1e3 * figures.rms, "max_mm": 1e3 * figures.max}
    return [_placement_json(row) for row in figures]


def nuisance_entries(run: KindRun) -> list[dict]:
    """``nuisance``: name, unit, estimate, std of each nuisance parameter (SI; std None when not finite)."""
    r = run.result
    std = r.std[len(r.parameters):]
    return [{"name": n, "unit": u, "estimate": float(v), "std": plain(float(s))}
            for n, u, v, s in zip(r.nuisance.names, r.nuisance.units, r.nuisance_estimate, std)]


def kind_results(run: KindRun) -> dict:
    """The ``results.json`` document of a kind with nuisance parameters (sockets, points, poses, plane).

    ``parameters`` are the estimated base set; ``nuisance`` the nuisance values about their references;
    ``geometry`` the frames and points they place, in the URDF root frame
    (:class:`~calib.measurements.kinds.geometry.KindGeometry`).
    """
    rig, data, test, o, r, cal = run.rig, run.data, run.test, run.options, run.result, run.calibration
    outliers = run.outliers
    return plain({
        "kind": f"calibration from {rig.kind}",
        "robot": rig.robot.name, "urdf": str(rig.robot.path), "setup": str(rig.setup.path),
        "measurements": str(data.source) if data.source else None,
        "test_measurements": str(test.source) if test is not None and test.source else None,
        "method": r.method, "loss": o.loss, "prior": o.use_prior,
        "converged": r.converged, "stop_reason": r.stop_reason, "message": r.message,
        "wall_time_s": r.wall_time, "sigma_m": cal.sigma, "sigma": sigma_entry(run),
        "prior_on": _prior_on(run),
        **selection_entry(run.base, None),
        "units": {"distances": "mm", "parameters": "m, rad", "nuisance": "m, rad"},
        "gauge": {"fixed_at_nominal": list(cal.selection.gauge),
                  "sigma_over_sigma_max": cal.selection.gauge_sigma_ratio,
                  "rank_without_gauge": cal.selection.rank, "rank_total": cal.selection.total_rank,
                  "dropped": [d.describe() for d in cal.selection.null]},
        "sets": {name: _kind_set_json(f) for name, f in run.sets.items()},
        "figures": [{"set": f.set, "model": f.model, "poses": f.poses, **f.figures} for f in run.figures],
        "outliers": {"threshold_sigmas": outliers.threshold, "sigma_m": outliers.sigma,
                     "poses": [{"pose": p.pose, "line": p.line, "residual_mm": round(1e3 * p.residual, 3),
                                "sigmas": round(p.sigmas, 2)} for p in outliers.poses]},
        "parameters": [{"name": p.name, "unit": p.unit, "estimate": float(v), "std": plain(float(s))}
                       for p, v, s in zip(run.base.parameters, r.dk, r.std)],
        "nuisance": nuisance_entries(run),
        "geometry": run.geometry.as_dict(),
    })


def sigma_entry(run: KindRun) -> dict | None:
    """How the run's σ was obtained (:class:`~calib.runs.kinds.SigmaEstimate`), with the rule in words."""
    est = run.calibration.sigma_estimate
    if est is None:
        return None
    rule = {"estimated": "estimated from the training residuals (sqrt(sum e^2 / dof), linear loss; "
                         "1.4826 median |e|, robust loss), iterated with the fit",
            "floor": "the estimate fell to its floor (1e-3 of the setup's sigma): the data are fitted exactly",
            "setup": "the setup's measurement.sigma, kept fixed", "given": "given as an option, kept fixed"}
    return {"value_m": est.value, "source": est.source, "setup_m": est.setup, "iterations": est.iterations,
            "dof": est.dof, "rule": rule.get(est.source, est.source)}


def _prior_on(run: KindRun) -> str | None:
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
