"""``calib run`` for the measurement kinds with nuisance parameters (sockets, ...).

The run fixes the gauge and keeps a base set of the setup's selection
(:mod:`calib.analysis.gauge`), estimates it jointly with the kind's nuisance
parameters by damped least squares with the setup's weak prior, lists the
outlying poses, and, for held-out data (``--test``), re-estimates only the
held-out nuisance parameters with the calibrated kinematics fixed.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from calib.analysis.gauge import GaugeSelection, select_base, without_gauge
from calib.analysis.outliers import MAD_TO_SIGMA, THRESHOLD
from calib.estimators import CalibrationResult, LMOptions, Prior, calibrate
from calib.estimators.lm_normal import normal_lm
from calib.estimators.problem import Problem
from calib.measurements.kinds import kind_of, sockets
from calib.model.rig import Rig
from calib.model.urdf_writer import calibrated_urdf, with_fixed_links
from calib.report.tables import Table
from calib.report.outputs import RunOutput, output_stem
from calib.threads import single_threaded


@dataclass(frozen=True)
class KindRunOptions:
    """Options of :func:`calibrate_kind`.

    Attributes:
        loss: ``linear``, ``huber``, ``soft_l1`` or ``cauchy``.
        use_prior: Add the setup's weak Gaussian prior on the robot errors (default on: it bounds the gauge's
            near-null directions).
        sigma: Noise per coordinate [m]; None = the setup's ``measurement.sigma``.
        outlier_threshold: Poses whose residual distance exceeds this many σ are listed.
        selection: ``"base"`` (the gauge fixed and a base set of the rest, :mod:`calib.analysis.gauge`) or
            ``"all"`` (the gauge fixed, every other candidate estimated: the damped solver handles the
            redundant directions, and the fit is exact where a base set of the Rx·Ry·Rz convention is only
            first-order exact, see docs/real-data.md). None: the kind's ``DEFAULT_SELECTION``.
    """

    loss: str = "linear"
    use_prior: bool = True
    sigma: float | None = None
    outlier_threshold: float = THRESHOLD
    selection: str | None = None

    def __post_init__(self) -> None:
        if self.selection not in (None, "base", "all"):
            raise ValueError(f"selection must be 'base' or 'all', not {self.selection!r}")


@dataclass(frozen=True)
class KindCalibration:
    """A calibration of a kind with nuisance parameters.

    Attributes:
        selection: The gauge and the base set (``selection.rig`` is the calibrated rig).
        result: The estimator's result (``result.dk`` on ``selection.rig.parameters``).
        sigma: Noise per coordinate used for the prior and the covariance [m].
        rig: The rig whose selection was estimated (``result.dk``'s layout).
    """

    selection: GaugeSelection
    result: CalibrationResult
    sigma: float
    rig: Rig

    @property
    def converged(self) -> bool:
        """The estimator's stopping rule was met."""
        return self.result.converged


@single_threaded
def fit(rig: Rig, data, options: KindRunOptions = KindRunOptions()) -> KindCalibration:
    """Fix the gauge, choose the base set, and estimate it with the nuisance parameters.

    The linear loss uses Levenberg-Marquardt on the normal equations (:mod:`calib.estimators.lm_normal`,
    the same minimum as scipy's MINPACK LM in a fraction of the time on these tall problems); a robust
    loss uses scipy's ``trf`` through :func:`calib.estimators.calibrate`.
    """
    selection = select_base(rig, data)
    rule = options.selection or kind_of(rig).DEFAULT_SELECTION
    base = selection.rig if rule == "base" else without_gauge(rig)
    sigma = options.sigma if options.sigma is not None else Problem(base, data).observation.sigma
    prior = Prior.from_spec(base) if options.use_prior else None
    if options.loss == "linear":
        result = normal_lm(Problem(base, data, prior=prior, sigma=sigma), sigma=sigma)
    else:
        result = calibrate(base, data, "lm", sigma=sigma, prior=prior, options=LMOptions(loss=options.loss))
    return KindCalibration(selection, result, sigma, base)


def pose_outliers(result: CalibrationResult, data, threshold: float = THRESHOLD) -> list[dict]:
    """Poses whose residual distance exceeds ``threshold`` robust σ, largest first.

    σ is ``1.4826 · median(|e|)`` over every coordinate (insensitive to the outliers themselves).
    """
    r = np.asarray(result.residuals, dtype=float).reshape(len(data), -1)
    sigma = float(MAD_TO_SIGMA * np.median(np.abs(r)))
    distance = np.linalg.norm(r, axis=1)
    bad = np.flatnonzero(distance > threshold * max(sigma, np.finfo(float).tiny))
    rows = [{"pose": int(i), "line": int(data.lines[i]), "residual_mm": round(1e3 * float(distance[i]), 3),
             "sigmas": round(float(distance[i] / sigma), 2)} for i in bad]
    return sorted(rows, key=lambda row: -row["residual_mm"]) + [{"sigma_m": sigma}]


def _placements(rig: Rig, data, dk: np.ndarray) -> list[dict]:
    nominal = sockets.evaluate_placements(rig, data, np.zeros(len(rig.parameters)))
    calibrated = sockets.evaluate_placements(rig, data, dk)
    return [{"placement": a.placement, "poses": a.poses,
             "nominal": {"consistency_rms_mm": 1e3 * a.consistency_rms, "distance_error_mm": 1e3 * a.distance_error},
             "calibrated": {"consistency_rms_mm": 1e3 * b.consistency_rms,
                            "distance_error_mm": 1e3 * b.distance_error}} for a, b in zip(nominal, calibrated)]


def _table(title: str, rows: list[dict]) -> Table:
    cells = tuple((r["placement"], str(r["poses"]), f"{r['nominal']['consistency_rms_mm']:.3f}",
                   f"{r['calibrated']['consistency_rms_mm']:.3f}", f"{r['nominal']['distance_error_mm']:.3f}",
                   f"{r['calibrated']['distance_error_mm']:.3f}") for r in rows)
    return Table(title, ("Placement", "Poses", "RMS nominal [mm]", "RMS calibrated [mm]", "Distance error nominal [mm]",
                         "Distance error calibrated [mm]"), cells,
                 note="RMS: distance of the ball positions to their socket centre (the centres re-estimated with "
                      "the kinematics fixed); distance error: | ||c0 - c1|| - d |.")


def held_out_residuals(rig: Rig, train, test, result: CalibrationResult) -> dict:
    """Residuals of held-out data with every estimate of the calibration fixed (nuisance included) [mm]."""
    observation = Problem(rig, train).observation.held_out(test)
    e, _ = observation.evaluate(result.dk, result.nuisance_estimate)
    r = np.asarray(observation.data_residual(e)).reshape(len(test), -1)
    distance = np.linalg.norm(r, axis=1)
    return {"poses": len(test), "rms_mm": 1e3 * float(np.sqrt(np.mean(distance**2))),
            "max_mm": 1e3 * float(distance.max())}


def _residual_table(figures: dict) -> Table:
    return Table("Held-out poses", ("Poses", "RMS residual [mm]", "Max residual [mm]"),
                 ((str(figures["poses"]), f"{figures['rms_mm']:.4f}", f"{figures['max_mm']:.4f}"),),
                 note="Every estimate of the calibration is kept fixed, the nuisance parameters included.")


def nuisance_entries(result: CalibrationResult) -> list[dict]:
    """``results.json`` entries of the nuisance parameters: name, unit, estimate, std (SI)."""
    std = result.std[len(result.parameters):]
    return [{"name": n, "unit": u, "estimate": float(v), "std": float(s) if math.isfinite(s) else None}
            for n, u, v, s in zip(result.nuisance.names, result.nuisance.units, result.nuisance_estimate, std)]


def output_names(rig: Rig) -> list[str]:
    """The files :func:`calibrate_kind` writes."""
    return ["report.md", "results.json", f"{output_stem(rig)}_calibrated.urdf"]


def calibrate_kind(rig: Rig, data, options: KindRunOptions = KindRunOptions(), test=None) -> RunOutput:
    """Calibrate from a data set of a kind with nuisance parameters; evaluate on ``test`` when given."""
    cal = fit(rig, data, options)
    base, result = cal.rig, cal.result
    lines = pose_outliers(result, data, options.outlier_threshold)
    sigma_robust = lines.pop()["sigma_m"]
    figures = {"calibration": _placements(base, data, result.dk)} if rig.kind == "sockets" else {}
    if test is not None and rig.kind == "sockets":
        figures["testing"] = _placements(base, test, result.dk)
    elif test is not None:
        figures["testing"] = held_out_residuals(base, data, test, result)
    tables = [_table(f"{name.capitalize()} placements", rows) if rig.kind == "sockets" else _residual_table(rows)
              for name, rows in figures.items()]
    tables.append(Table("Outlying poses", ("Line", "Residual [mm]", "Residual [σ]"),
                        tuple((str(o["line"]), f"{o['residual_mm']:.3f}", f"{o['sigmas']:.1f}") for o in lines[:20]),
                        note=f"{len(lines)} of {len(data)} poses beyond {options.outlier_threshold:g} σ "
                             f"(σ = {sigma_robust * 1e3:.3f} mm, robust estimate)."))
    std = result.std
    results = {
        "kind": f"calibration from {rig.kind}",
        "robot": rig.robot.name, "urdf": str(rig.robot.path), "setup": str(rig.setup.path),
        "measurements": str(data.source) if data.source else None,
        "test_measurements": str(test.source) if test is not None and test.source else None,
        "method": result.method, "loss": options.loss, "prior": options.use_prior,
        "converged": result.converged, "stop_reason": result.stop_reason, "message": result.message,
        "wall_time_s": result.wall_time, "sigma_m": cal.sigma,
        "units": {"distances": "mm", "parameters": "m, rad", "nuisance": "m, rad"},
        "gauge": {"fixed_at_nominal": list(cal.selection.gauge),
                  "sigma_over_sigma_max": cal.selection.gauge_sigma_ratio,
                  "rank_without_gauge": cal.selection.rank, "rank_total": cal.selection.total_rank,
                  "dropped": [d.describe() for d in cal.selection.null]},
        "sets": figures,
        "outliers": {"threshold_sigmas": options.outlier_threshold, "sigma_m": sigma_robust, "poses": lines},
        "parameters": [{"name": p.name, "unit": p.unit, "estimate": float(v),
                        "std": float(s) if math.isfinite(s) else None}
                       for p, v, s in zip(base.parameters, result.dk, std)],
        "nuisance": nuisance_entries(result),
    }
    observation = Problem(base, data).observation
    links = observation.fixed_links(result.nuisance_estimate) if hasattr(observation, "fixed_links") else []
    files = {f"{output_stem(rig)}_calibrated.urdf": with_fixed_links(calibrated_urdf(base, result.dk), links)}
    intro = [f"Calibration of `{rig.robot.name}` from `{data.source}` ({rig.kind}, {len(data)} poses) with "
             f"damped least squares, loss `{options.loss}`, prior {'on' if options.use_prior else 'off'}: "
             f"{'converged' if result.converged else 'did NOT converge'}; {result.message}",
             f"Gauge fixed at nominal: {', '.join(cal.selection.gauge) or 'none'}; {len(base.parameters)} base "
             f"parameters estimated with {len(result.nuisance)} nuisance parameters (docs/real-data.md)."]
    files["report.md"] = "\n".join([f"# calib run — {rig.robot.name} ({rig.kind})", "", *intro, ""]
                                   + [t.markdown() for t in tables])
    files["results.json"] = json.dumps(_clean(results), indent=1) + "\n"
    return RunOutput(cal, tuple(tables), tuple(tables), results, files)


def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return obj
