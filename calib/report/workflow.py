"""The two jobs behind ``calib run``, as library functions.

* :func:`paper_study`: the paper's simulated study on any rig (Tables II-IV,
  Fig. 4, the parameter chart, the calibrated URDF of the largest case).
* :func:`calibrate_measurements`: calibration of a real robot from a
  measurement file, with a seeded held-out test set.

Both return an object holding the figures and the output files' contents;
:func:`write_outputs` writes them, each atomically, after checking that none
would overwrite an input or (without ``force``) an existing file.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from calib.report import plots
from calib.analysis.accuracy import distance_stats, predicted_mean
from calib.analysis.auto_selection import BaseSelection
from calib.estimators import CalibrationResult, LMOptions, Prior, calibrate
from calib.analysis.identifiability import AnalysisOptions, analyze, check_identifiable
from calib.files import atomic_write_all, check_writable
from calib.analysis.outliers import THRESHOLD, OutlierReport, find_outliers, reject_outliers
from calib.measurements.dataset import MeasurementSet
from calib.model.rig import Rig
from calib.study.trials import StudyOptions, aggregate, run_study
from calib.report.study_tables import table2, table3, table4
from calib.report.tables import Table, cell
from calib.model.urdf_writer import calibrated_setup, calibrated_urdf, module_is_in_setup

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunOutput:
    """What a run computed and the files it would write.

    Attributes:
        rig: The rig used.
        tables: Tables for the terminal and the report.
        results: The JSON document (``results.json``).
        files: ``{file name: contents}`` (str or bytes), written by :func:`write_outputs`.
        converged: False when the calibration did not converge (exit code 1).
        message: One line on how it ended.
    """

    rig: Rig
    tables: tuple[Table, ...]
    results: dict
    files: dict[str, str | bytes] = field(repr=False)
    converged: bool = True
    message: str = ""


def parameter_entries(rig: Rig, estimate: np.ndarray, std: np.ndarray, true: np.ndarray | None = None) -> list[dict]:
    """``results.json`` entries: name, symbol, unit, estimate, std, true (if known), paper_index (paper model)."""
    out = []
    for i, p in enumerate(rig.parameters):
        entry = {"name": p.name, "symbol": p.symbol, "unit": p.unit, "estimate": float(estimate[i]),
                 "std": _finite(std[i])}
        if true is not None:
            entry["true"] = float(true[i])
        if p.paper_index is not None:
            entry["paper_index"] = p.paper_index
        out.append(entry)
    return out


def _finite(v: float) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def output_stem(rig: Rig) -> str:
    """Stem of the calibrated files: the URDF file's stem (the ``<robot name>`` only for a URDF built in code)."""
    return Path(rig.robot.path).stem if rig.robot.path is not None else rig.robot.name


def _urdf_name(rig: Rig) -> str:
    return f"{output_stem(rig)}_calibrated.urdf"


def _calibrated_files(rig: Rig, dk: np.ndarray) -> dict[str, str]:
    """The calibrated URDF and, beside it with the same stem, its setup (so that it loads as it is)."""
    files = {_urdf_name(rig): calibrated_urdf(rig, dk)}
    if rig.setup.path is not None:
        setup = calibrated_setup(rig, dk) if module_is_in_setup(rig) else (
            "# Setup of the calibrated URDF beside it (copied unchanged: the URDF holds the calibrated module).\n"
            + Path(rig.setup.path).read_text(encoding="utf-8"))
        files[f"{output_stem(rig)}_calibrated.toml"] = setup
    return files


SCENE_POSES = 30
"""Poses animated in ``scene.html`` (the file grows by about 13 kB a pose for MyBot)."""


def _scene(rig: Rig, data: MeasurementSet, dk: np.ndarray) -> str:
    """The meshcat scene of the rig as a standalone HTML page (docs/visualization.md)."""
    from calib.viz.show import build_scene, scene_html

    return scene_html(build_scene(rig, data, dk))


def _report(title: str, intro: list[str], tables: Iterable[Table], images: Iterable[tuple[str, str]]) -> str:
    parts = [f"# {title}", "", *intro, ""]
    for name, caption in images:
        parts += [f"![{caption}]({name})", ""]
    parts += [t.markdown() for t in tables]
    return "\n".join(parts)


# ------------------------------------------------------------------ simulated study
def paper_study(rig: Rig, options: StudyOptions = StudyOptions(),
                progress: Callable[[int], None] | None = None, selection: BaseSelection | None = None) -> RunOutput:
    """The paper's Section V on ``rig``: see :mod:`calib.study.trials`; ``selection``: what ``preset = "auto"`` chose."""
    trials = run_study(rig, options, progress)
    figures = trials[0].figures if len(trials) == 1 else aggregate([t.figures for t in trials])
    paper = (rig.robot.name == "mybot" and rig.laser_names == ("l1", "l2", "l3") and len(rig.parameters) == 34
             and rig.preset == "paper")
    noise = (rig.setup.noise if options.noise is None else options.noise).describe()
    tables = (*table2(figures["table2"], rig.laser_names, paper), table3(figures["table3"], paper),
              *table4(figures["table4"], rig.laser_names, paper, noise), *_selection_table(selection))
    first = trials[0]
    largest = max(options.cases)
    results = {
        "kind": "simulated study",
        "robot": rig.robot.name, "urdf": str(rig.robot.path), "setup": str(rig.setup.path),
        "options": {"seed": options.seed, "trials": options.trials, "n_poses": options.n_poses,
                    "cases": list(options.cases), "errors": options.errors, "noise": noise,
                    "ekf": {"q": options.ekf.q, "r": options.ekf.r, "p0": options.ekf.p0, "tol": options.ekf.tol}},
        "units": {"distances": "mm", "times": "s", "parameters": "m, rad"},
        "trials": [{"seed": t.seed, **t.figures} for t in trials],
        **({"aggregate": figures} if len(trials) > 1 else {}),
        "parameters_case": largest, "parameters_seed": first.seed,
        "parameters": parameter_entries(rig, first.estimate, first.std, first.dk_true),
        **_selection_entry(rig, selection),
    }
    title = f"{rig.robot.name}: estimated against true errors, {largest} noisy poses (seed {first.seed})"
    files: dict[str, str | bytes] = {
        "accuracy.png": plots.accuracy_png(figures["table4"], rig.laser_names, paper,
                                           f"{rig.robot.name}: accuracy after calibration (noise {noise})"),
        "parameters.png": plots.parameters_png(rig.parameters.names, rig.parameters.is_length, first.estimate,
                                               first.std, first.dk_true, title),
        **_calibrated_files(rig, first.estimate),
        "scene.html": _scene(rig, first.measurements.subset(np.arange(min(SCENE_POSES, len(first.measurements)))),
                             first.estimate),
    }
    intro = [f"Simulated study of the paper's Section V on `{rig.robot.name}` ({len(rig.parameters)} parameters, "
             f"{options.n_poses} measurable poses, errors `{options.errors}`, noise `{noise}`, "
             f"{options.trials} trial(s) from seed {options.seed}).",
             "With several trials every figure is mean ± standard deviation over the seeds.",
             f"The calibrated URDF `{_urdf_name(rig)}` holds the damped least-squares estimate of the {largest}-pose "
             "noisy case of the first trial."]
    intro.append(f"`scene.html` shows the rig in 3-D (meshcat, no server needed) for the first {SCENE_POSES} poses: "
                 "measured, nominal and calibrated spots, and magnified error lines.")
    files["report.md"] = _report(f"calib run — {rig.robot.name}", intro, tables,
                                 [("accuracy.png", "Fig. 4: accuracy after calibration"),
                                  ("parameters.png", "estimated against true errors")])
    files["results.json"] = json.dumps(_jsonable(results), indent=1) + "\n"
    return RunOutput(rig, tables, results, files)


# ------------------------------------------------------------------ real data
@dataclass(frozen=True)
class CalibrationOptions:
    """Options of :func:`calibrate_measurements`.

    Attributes:
        method: ``lm`` (default), ``lse``, ``ekf`` or ``online-ekf``.
        test_fraction: Fraction of poses held out for testing (seeded split).
        seed: Seed of the split.
        loss: ``linear``, ``huber``, ``soft_l1`` or ``cauchy`` (``lm`` only).
        use_prior: Add the setup's Gaussian prior (MAP); needs ``sigma``.
        sigma: Camera noise per coordinate [m]; None = estimated from the residuals.
        reject: Iterative outlier rejection (whole poses; see :func:`calib.analysis.outliers.reject_outliers`).
        outlier_threshold: Spots further than this many σ from the model are listed as outliers.
    """

    method: str = "lm"
    test_fraction: float = 0.2
    seed: int = 0
    loss: str = "linear"
    use_prior: bool = False
    sigma: float | None = None
    reject: bool = False
    outlier_threshold: float = THRESHOLD


def split(n: int, test_fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Seeded split of ``n`` poses into sorted calibration and testing indices."""
    n_test = int(round(test_fraction * n))
    order = rng.permutation(n)
    return np.sort(order[n_test:]), np.sort(order[:n_test])


def calibrate_measurements(rig: Rig, data: MeasurementSet, options: CalibrationOptions = CalibrationOptions(),
                           selection: BaseSelection | None = None) -> RunOutput:
    """Calibrate from measured spots, hold out a test set, report before/after and the prediction.

    ``selection``: what ``preset = "auto"`` chose (:mod:`calib.analysis.auto_selection`), for the outputs.
    """
    cal_idx, test_idx = split(len(data), options.test_fraction, np.random.default_rng(options.seed))
    cal, test = data.subset(cal_idx), data.subset(test_idx)
    prior = Prior.from_spec(rig) if options.use_prior else None
    rule = AnalysisOptions(noise_sigma=options.sigma)  # the one rank rule (calib.analysis.identifiability)
    if prior is None:
        check_identifiable(rig, cal, rule)  # raises, naming the minimum poses or the parameters and the fix
    elif len(cal):
        report = analyze(rig, cal.q, options=rule)
        if report.redundant:
            log.warning("only the prior determines %s", ", ".join(report.redundant))
    lm_options = LMOptions(loss=options.loss) if options.method == "lm" else None
    rejected_lines: list[int] = []
    if options.reject:
        rejection = reject_outliers(rig, cal, options.method, sigma=options.sigma, prior=prior, options=lm_options,
                                    threshold=options.outlier_threshold)
        result = rejection.result
        rejected_lines = cal.lines[rejection.rejected].tolist()
        cal = cal.subset(rejection.kept)
    else:
        result = calibrate(rig, cal, options.method, sigma=options.sigma, prior=prior, options=lm_options)
    outliers = find_outliers(result, cal, threshold=options.outlier_threshold)
    sets = {"calibration": cal, "testing": test}
    figures = {}
    for name, s in sets.items():
        if len(s) == 0:
            continue  # --test-fraction 0: no held-out set, no row of nan
        before = distance_stats(rig.spots(s.q, check=False), s.spots, rig.laser_names).as_dict()
        after = distance_stats(rig.spots(s.q, result.estimate, check=False), s.spots, rig.laser_names).as_dict()
        model = predicted_mean(rig, s.q, result.estimate, result.covariance)
        measured = predicted_mean(rig, s.q, result.estimate, result.covariance, noise_sigma=result.sigma)
        figures[name] = {"poses": len(s), "before": before, "after": after,
                         "predicted_model_error": {l: float(v * 1e3) for l, v in zip(rig.laser_names, model)},
                         "predicted_measured_distance": {l: float(v * 1e3) for l, v in zip(rig.laser_names, measured)}}
    tables = (_measured_table(figures, rig.laser_names, result), _outlier_table(outliers, rejected_lines),
              _parameter_table(rig, result), *_selection_table(selection))
    status = "converged" if result.converged else "did NOT converge — the file holds the last good estimate"
    results = {
        "kind": "calibration from measurements",
        "robot": rig.robot.name, "urdf": str(rig.robot.path), "setup": str(rig.setup.path),
        "measurements": str(data.source) if data.source else None,
        "method": result.method, "loss": options.loss, "prior": options.use_prior,
        "converged": result.converged, "stop_reason": result.stop_reason, "message": result.message,
        "estimate_is_last_good": not result.converged or not result.best_estimate_is_last,
        "iterations": result.iterations, "wall_time_s": result.wall_time,
        "sigma_m": result.sigma, "sigma_estimated": result.sigma_estimated,
        "split": {"seed": options.seed, "test_fraction": options.test_fraction,
                  "calibration_lines": data.lines[cal_idx].tolist(), "testing_lines": data.lines[test_idx].tolist()},
        "units": {"distances": "mm", "parameters": "m, rad"},
        "sets": figures,
        "outliers": {"threshold_sigmas": outliers.threshold, "sigma_m": outliers.sigma,
                     "spots": outliers.rows(), "rejected_lines": rejected_lines},
        "parameters": parameter_entries(rig, result.estimate, result.std),
        **_selection_entry(rig, selection),
    }
    files: dict[str, str | bytes] = {
        "parameters.png": plots.parameters_png(rig.parameters.names, rig.parameters.is_length, result.estimate,
                                               result.std, None, f"{rig.robot.name}: estimated errors ({status})"),
        **_calibrated_files(rig, result.estimate),
        "scene.html": _scene(rig, data.subset(np.arange(min(SCENE_POSES, len(data)))), result.estimate),
    }
    intro = [f"Calibration of `{rig.robot.name}` from `{data.source}` with `{result.method}` "
             f"(loss `{options.loss}`, prior {'on' if options.use_prior else 'off'}): {status}; "
             f"{result.message}",
             f"{len(cal)} calibration poses, {len(test)} held-out poses (seed {options.seed}). Noise σ = "
             f"{result.sigma * 1e3:.3f} mm per coordinate ({'estimated from the residuals' if result.sigma_estimated else 'given'}).",
             "Distances are against the measured spots, so even a perfect model shows the camera noise "
             f"(about {1.2533 * result.sigma * 1e3:.2f} mm for Gaussian noise of that σ)."]
    intro.append(f"`scene.html` shows the rig in 3-D (meshcat, no server needed) for the first {SCENE_POSES} poses.")
    files["report.md"] = _report(f"calib run — {rig.robot.name} from measurements", intro, tables,
                                 [("parameters.png", "estimated errors ± 2σ")])
    files["results.json"] = json.dumps(_jsonable(results), indent=1) + "\n"
    return RunOutput(rig, tables, results, files, converged=result.converged, message=result.message)


def _measured_table(figures: dict, lasers: tuple[str, ...], result: CalibrationResult) -> Table:
    rows = []
    for name, f in figures.items():
        for when in ("before", "after"):
            cells = [f"{f[when][l]['mean']:.3f} / {f[when][l]['std']:.3f} / {f[when][l]['max']:.3f}" for l in lasers]
            rows.append((name, str(f["poses"]), when, *cells))
        rows.append((name, str(f["poses"]), "predicted distance to measured spots (mean)",
                     *[cell(f["predicted_measured_distance"][l], 3) for l in lasers]))
        rows.append((name, str(f["poses"]), "predicted model error (Cramér–Rao, mean)",
                     *[cell(f["predicted_model_error"][l], 3) for l in lasers]))
    return Table("Distance between model and measured spots (mm: mean / STD / max)",
                 ("Set", "Poses", "When", *lasers), tuple(rows),
                 note="Predictions come from the estimate's covariance σ²(JᵀJ)⁻¹: the model error is the expected "
                      "distance between the calibrated model and the true spots; the distance to measured spots adds "
                      "the camera noise, and is what 'after' should show on the testing set.")


def _selection_entry(rig: Rig, selection: BaseSelection | None) -> dict:
    """``results.json``'s ``parameter_selection``: what was estimated, and for ``auto`` what was dropped and why."""
    if selection is not None:
        return {"parameter_selection": selection.as_dict()}
    return {"parameter_selection": {"preset": rig.preset, "error_model": rig.parameters.error_model,
                                    "n_base": len(rig.parameters), "base": list(rig.parameters.names)}}


def _selection_table(selection: BaseSelection | None) -> tuple[Table, ...]:
    """The report's table of the parameters ``preset = "auto"`` left out (none for other presets)."""
    if selection is None:
        return ()
    rows = tuple((name, " and ".join(like) or "not seen by the measurements") for name, like in selection.dropped)
    return (Table(f"Parameters left out by preset auto ({len(selection.base)} of {selection.n_full} estimated)",
                  ("Parameter", "Moves the spots like"), rows, note=f"Rank rule: {selection.rule}."),)


def _outlier_table(report: OutlierReport, rejected_lines: list[int], limit: int = 20) -> Table:
    rows = tuple((str(o.line or o.pose), o.beam, f"{o.distance_mm:.2f}", f"{o.sigmas:.1f}")
                 for o in report.outliers[:limit])
    note = (f"{len(report)} of {report.n_spots} spots lie beyond {report.threshold:g} σ "
            f"(σ = {report.sigma * 1e3:.3f} mm, {'robust estimate from the residuals' if report.sigma_estimated else 'given'})"
            + (f"; showing the {limit} largest" if len(report) > limit else "") + ".")
    if rejected_lines:
        note += f" Rejected poses (file lines): {', '.join(map(str, rejected_lines))}."
    return Table("Outliers in the calibration set", ("Line", "Beam", "Residual [mm]", "Residual [σ]"), rows, note=note)


def _parameter_table(rig: Rig, result: CalibrationResult) -> Table:
    rows = []
    for p, v, s in zip(rig.parameters, result.estimate, result.std):
        f, unit = (1e3, "mm") if p.unit == "m" else (180 / np.pi, "deg")
        rows.append((str(p.paper_index or ""), p.name, p.symbol, f"{v * f:+.4f} {unit}", f"{s * f:.4f} {unit}"))
    return Table("Estimated errors", ("k", "Parameter", "Symbol", "Estimate", "σ"), tuple(rows))


# ------------------------------------------------------------------ output
def check_outputs(out_dir: Path, names: Iterable[str], *, force: bool, inputs: Iterable[Path]) -> None:
    """Fail before any work when an output would overwrite an input, or an existing file without ``force``."""
    inputs = [p for p in inputs if p is not None]
    for name in names:
        path = out_dir / name
        if out_dir.exists():
            check_writable(path, force=force, inputs=inputs)
        else:
            for item in inputs:
                if Path(item).resolve() == path.resolve():
                    check_writable(path, force=force, inputs=inputs)


def write_outputs(run: RunOutput, out_dir: str | Path, *, force: bool = False,
                  inputs: Iterable[str | Path] = ()) -> list[Path]:
    """Write every file of ``run`` into ``out_dir`` (created if missing), all or none.

    Every file goes to a temporary file first; the renames follow with Ctrl-C
    held back (:func:`calib.files.atomic_write_all`), so an interrupted run leaves
    the old outputs or the complete new ones.
    """
    out_dir = Path(out_dir)
    inputs = [Path(p) for p in inputs if p is not None]
    check_outputs(out_dir, run.files, force=force, inputs=inputs)
    out_dir.mkdir(parents=True, exist_ok=True)
    return atomic_write_all({out_dir / name: data for name, data in run.files.items()}, force=force, inputs=inputs)

