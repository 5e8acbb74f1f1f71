"""Tables of a calibration from measurements, from a :class:`~calib.runs.calibration.CalibrationRun`.

:func:`report_tables` are the full tables of ``report.md``; :func:`terminal_tables`
condense the distances to means so that every table fits 100 columns.
"""

from __future__ import annotations

import numpy as np

from calib.analysis.accuracy import DistanceStats
from calib.analysis.outliers import OutlierReport
from calib.report.tables import Table, cell, selection_table
from calib.runs.calibration import CalibrationRun, SetFigures

SETS = ("calibration", "testing")
PREDICTION_NOTE = ("Predictions come from the estimate's covariance σ²(JᵀJ)⁻¹: the model error is the expected "
                   "distance between the calibrated model and the true spots; the distance to measured spots adds "
                   "the camera noise, and is what 'after' should show on the testing set.")


def _mm(value: float) -> float:
    return float(value) * 1e3


def _stats_cells(stats: DistanceStats) -> list[str]:
    return [f"{_mm(stats.mean[i]):.3f} / {_mm(stats.std[i]):.3f} / {_mm(stats.max[i]):.3f}"
            for i in range(len(stats.lasers))]


def _sets(run: CalibrationRun) -> list[tuple[str, SetFigures]]:
    """The sets with figures: no testing row when no pose is held out."""
    return [(name, f) for name, f in (("calibration", run.calibration), ("testing", run.testing)) if f is not None]


def measured_table(run: CalibrationRun) -> Table:
    """Distances between model and measured spots, before and after, and the predictions (mean / STD / max)."""
    lasers, rows = run.rig.laser_names, []
    for name, f in _sets(run):
        for when in ("before", "after"):
            rows.append((name, str(f.poses), when, *_stats_cells(getattr(f, when))))
        rows.append((name, str(f.poses), "predicted distance to measured spots (mean)",
                     *[cell(_mm(v), 3) for v in f.predicted_measured_distance]))
        rows.append((name, str(f.poses), "predicted model error (Cramér–Rao, mean)",
                     *[cell(_mm(v), 3) for v in f.predicted_model_error]))
    return Table("Distance between model and measured spots (mm: mean / STD / max)",
                 ("Set", "Poses", "When", *(f"{l} [mm]" for l in lasers)), tuple(rows), note=PREDICTION_NOTE)


def outlier_table(report: OutlierReport, rejected_lines: tuple[int, ...], limit: int = 20) -> Table:
    """The largest outlying spots of the calibration set, and the rejected poses."""
    rows = tuple((str(o.line or o.pose), o.beam, f"{o.distance_mm:.2f}", f"{o.sigmas:.1f}")
                 for o in report.outliers[:limit])
    sigma = f"σ = {report.sigma * 1e3:.3f} mm, {'estimated from the residuals' if report.sigma_estimated else 'given'}"
    if rows:
        note = (f"{len(report)} of {report.n_spots} spots lie beyond {report.threshold:g} σ ({sigma})"
                + (f"; showing the {limit} largest" if len(report) > limit else "") + ".")
    else:
        note = f"No outliers beyond {report.threshold:g} σ among the {report.n_spots} spots ({sigma})."
    if rejected_lines:
        note += f" Rejected poses (file lines): {', '.join(map(str, rejected_lines))}."
    return Table("Outliers in the calibration set", ("Line", "Beam", "Residual [mm]", "Residual [σ]"), rows, note=note)


def parameter_table(run: CalibrationRun) -> Table:
    """Every estimated error with its standard deviation, lengths in mm and angles in degrees."""
    paper = any(p.paper_index for p in run.rig.parameters)  # the paper's index k: MyBot's parameters only
    rows = []
    for p, v, s in zip(run.rig.parameters, run.result.estimate, run.result.std):
        f, unit = (1e3, "mm") if p.unit == "m" else (180 / np.pi, "deg")
        k = (str(p.paper_index or ""),) if paper else ()
        rows.append((*k, p.name, p.symbol, f"{v * f:+.4f} {unit}", f"{s * f:.4f} {unit}"))
    header = ("k",) * paper + ("Parameter", "Symbol", "Estimate", "σ")
    return Table("Estimated errors", header, tuple(rows))


def report_tables(run: CalibrationRun) -> tuple[Table, ...]:
    """Every table of the calibration's ``report.md``."""
    return (measured_table(run), outlier_table(run.outliers, run.rejected_lines), parameter_table(run),
            *selection_table(run.selection))


def terminal_measured_table(run: CalibrationRun) -> Table:
    """The distances condensed to the mean per beam [mm]."""
    lasers, rows = run.rig.laser_names, []
    for name, f in _sets(run):
        rows.append((name, str(f.poses), "before (nominal model)", *[cell(_mm(v), 3) for v in f.before.mean]))
        rows.append((name, str(f.poses), "after (calibrated model)", *[cell(_mm(v), 3) for v in f.after.mean]))
        rows.append((name, str(f.poses), "predicted, to measured spots",
                     *[cell(_mm(v), 3) for v in f.predicted_measured_distance]))
        rows.append((name, str(f.poses), "predicted model error",
                     *[cell(_mm(v), 3) for v in f.predicted_model_error]))
    return Table("Mean distance between model and measured spots", ("Set", "Poses", "Distance",
                                                                    *(f"{l} [mm]" for l in lasers)), tuple(rows),
                 note="Predictions: Cramér–Rao, from the estimate's covariance. Mean / STD / max: report.md.")


def terminal_tables(run: CalibrationRun) -> tuple[Table, ...]:
    """The calibration's tables for a 100-column terminal."""
    return terminal_measured_table(run), outlier_table(run.outliers, run.rejected_lines), parameter_table(run)
