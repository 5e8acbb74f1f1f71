"""Tables II-IV of the simulated study, ours beside the paper's, from a :class:`~calib.runs.study.StudyRun`.

:func:`report_tables` are the full tables of ``report.md`` (mean / STD / max per
beam); :func:`terminal_tables` are the same figures condensed to fit 100
columns (mean distances, one row per estimator), every number with its unit.
"""

from __future__ import annotations

from typing import Mapping

from calib.report.tables import Table, cell, selection_table
from calib.runs.study import StudyRun
from calib.study.figures import BeamStats, NoiseFreeFit, Number, Spread
from calib.study.paper_figures import TABLE_II, TABLE_III, TABLE_IV

SETS = ("calibration", "testing")
RECOVERED = {"lse": 1e-9, "lm": 1e-9, "ekf": 1e-5}
"""Largest max |dk error| [m, rad] counted as exact recovery in Table III."""

METHOD_LABELS = {"lm": "LM (damped least squares)", "lse": "GN (Gauss-Newton)", "ekf": "EKF (paper settings)"}
"""How each estimator is named in tables and plots; the method ``lse`` is the paper's LSE, Gauss-Newton."""
SHORT_LABELS = {"lm": "LM", "lse": "GN", "ekf": "EKF"}
"""Short names for the terminal tables."""
PAPER_LABELS = {"lse": "paper's LSE (= GN)", "ekf": "paper's EKF"}
"""The paper's columns: its LSE is Gauss-Newton."""
PREDICTION_LABEL = "Cramér–Rao prediction (mean)"

NOISE_FREE_ORDER = ("lse", "lm", "ekf")
NOISY_ORDER = ("lm", "lse", "ekf")


# ------------------------------------------------------------------ cells
def _beams(stats: Mapping[str, BeamStats] | None, lasers: tuple[str, ...], digits: int = 2) -> list[str]:
    """mean / STD / max per beam, each as a cell."""
    out = []
    for l in lasers:
        s = (stats or {}).get(l)
        out.append("—" if s is None else f"{cell(s.mean, digits)} / {cell(s.std, digits)} / {cell(s.max, digits)}")
    return out


def _means(stats: Mapping[str, BeamStats], lasers: tuple[str, ...], digits: int = 2) -> list[str]:
    return [cell(stats[l].mean, digits) for l in lasers]


def _values(values: Mapping[str, Number], lasers: tuple[str, ...], digits: int = 2) -> list[str]:
    return [cell(values[l], digits) for l in lasers]


def _paper_stats(table: dict, n: int) -> Mapping[str, BeamStats] | None:
    stats = table.get(int(n))
    return None if stats is None else {l: BeamStats(**v) for l, v in stats.items()}


def _worst(value: Number) -> float:
    return value.mean + value.std if isinstance(value, Spread) else float(value)


def _all_converged(fit: NoiseFreeFit) -> bool:
    c = fit.converged
    return c if isinstance(c, bool) else c.fraction_true == 1.0


def _reasons(fit: NoiseFreeFit) -> str:
    return fit.stop_reason if isinstance(fit.stop_reason, str) else ", ".join(fit.stop_reason)


def _error_cell(method: str, fit: NoiseFreeFit, verbose: bool) -> str:
    text = cell(fit.max_abs_error, 1, sci=True)
    if _worst(fit.max_abs_error) > RECOVERED[method]:
        text += " ✗ not recovered" if verbose else " ✗"
    if not _all_converged(fit):
        text += f" (stopped: {_reasons(fit)})"
    return text


TABLE_III_NOTE = ("Without noise: exact recovery means max |δk − δk_true| ≤ 1e-9 (m, rad) for GN and LM, ≤ 1e-5 for "
                  "the EKF; '✗' marks a case that misses it (with several trials: mean + std). The EKF's steps shrink "
                  "geometrically near the solution, so the paper's stopping rule (||step|| and ||e|| < 1e-7) ends it "
                  "before machine precision. The paper's LSE is Gauss-Newton; its times are MATLAB's.")


def _table4_note(noise: str) -> str:
    return (f"Noise {noise} per coordinate. Distances between the calibrated model's spots and the actual robot's "
            "noise-free spots, as in the paper. The prediction is the expected distance from the estimate's "
            "covariance σ²(JᵀJ)⁻¹. The paper's LSE is Gauss-Newton (our GN row).")


# ------------------------------------------------------------------ report.md
def table2(run: StudyRun) -> list[Table]:
    """Table II: distance errors before calibration, per set (mean / STD / max)."""
    lasers, tables = run.rig.frame_names, []
    for name in SETS:
        rows = []
        for k, case in enumerate(run.figures.cases, start=1):
            stats = case.before.of(name)
            if not stats[lasers[0]].empty:
                rows.append((f"{k}", f"{case.n_calibration}", "ours", *_beams(stats, lasers, 1)))
            paper = _paper_stats(TABLE_II[name], case.n_calibration) if run.paper else None
            if paper:
                rows.append((f"{k}", f"{case.n_calibration}", "paper", *_beams(paper, lasers, 1)))
        tables.append(Table(f"Table II — distance errors before calibration, {name} set (mm: mean / STD / max)",
                            ("Case", "Cal. poses", "Source", *(f"{l} [mm]" for l in lasers)), tuple(rows),
                            note="Ours: nominal-model spots against the actual robot's noise-free spots."))
    return tables


def table3(run: StudyRun) -> Table:
    """Table III: noise-free convergence, iterations / time / max |dk error| of every estimator."""
    header = ["Case", "Cal. poses"]
    for method in NOISE_FREE_ORDER:
        header += [f"{SHORT_LABELS[method]} iterations", "time [s]", "max |δk err| [m, rad]"]
    if run.paper:
        header += ["paper's LSE (GN) iterations", "time [s]", "paper's EKF iterations", "time [s]"]
    rows = []
    for k, case in enumerate(run.figures.cases, start=1):
        cells = [f"{k}", f"{case.n_calibration}"]
        for method in NOISE_FREE_ORDER:
            fit = case.noise_free[method]
            cells += [cell(fit.iterations, 0), cell(fit.time_s, 4), _error_cell(method, fit, verbose=True)]
        if run.paper:
            p = TABLE_III.get(case.n_calibration)
            cells += [str(p["lse"][0]), f"{p['lse'][1]}", f"{p['ekf'][0]:,}", f"{p['ekf'][1]:.0f}"] if p else ["—"] * 4
        rows.append(tuple(cells))
    return Table("Table III — convergence without measurement noise", tuple(header), tuple(rows), note=TABLE_III_NOTE)


def table4(run: StudyRun) -> list[Table]:
    """Table IV: distance errors after calibration with noise, per set (mean / STD / max)."""
    lasers, tables = run.rig.frame_names, []
    for name in SETS:
        rows = []
        for k, case in enumerate(run.figures.cases, start=1):
            if case.noisy["lm"].after.of(name)[lasers[0]].empty:
                continue
            for method in NOISY_ORDER:
                rows.append((f"{k}", f"{case.n_calibration}", METHOD_LABELS[method],
                             *_beams(case.noisy[method].after.of(name), lasers)))
            rows.append((f"{k}", f"{case.n_calibration}", PREDICTION_LABEL,
                         *_values(case.predicted.of(name), lasers)))
            if run.paper:
                for method in ("lse", "ekf"):
                    paper = _paper_stats(TABLE_IV[name][method], case.n_calibration)
                    if paper:
                        rows.append((f"{k}", f"{case.n_calibration}", PAPER_LABELS[method], *_beams(paper, lasers)))
        tables.append(Table(f"Table IV — distance errors after calibration, {name} set (mm: mean / STD / max)",
                            ("Case", "Cal. poses", "Method", *(f"{l} [mm]" for l in lasers)), tuple(rows),
                            note=_table4_note(run.noise.label())))
    return tables


def report_tables(run: StudyRun) -> tuple[Table, ...]:
    """Every table of the study's ``report.md``."""
    return (*table2(run), table3(run), *table4(run), *selection_table(run.selection))


# ------------------------------------------------------------------ terminal
def terminal_table2(run: StudyRun) -> Table:
    """Table II condensed: mean distance before calibration per beam, both sets in one table [mm]."""
    lasers, rows = run.rig.frame_names, []
    for case in run.figures.cases:
        for name in SETS:
            stats = case.before.of(name)
            if not stats[lasers[0]].empty:
                rows.append((f"{case.n_calibration}", name, "ours", *_means(stats, lasers, 1)))
            paper = _paper_stats(TABLE_II[name], case.n_calibration) if run.paper else None
            if paper:
                rows.append((f"{case.n_calibration}", name, "paper", *_means(paper, lasers, 1)))
    return Table("Table II — mean distance before calibration", ("Cal. poses", "Set", "Source",
                                                                 *(f"{l} [mm]" for l in lasers)), tuple(rows),
                 note="Nominal model against the actual robot's noise-free spots. Mean / STD / max: report.md.")


def terminal_table3(run: StudyRun) -> Table:
    """Table III condensed: one row per case and estimator, the paper's figures beside GN and the EKF."""
    header = ("Cal. poses", "Method", "Iterations", "Time [ms]", "max |δk err| [m, rad]")
    if run.paper:
        header += ("Paper it.", "Paper [s]")
    rows = []
    for case in run.figures.cases:
        p = TABLE_III.get(case.n_calibration) if run.paper else None
        for method in NOISE_FREE_ORDER:
            fit = case.noise_free[method]
            cells = [f"{case.n_calibration}", SHORT_LABELS[method], cell(fit.iterations, 0), _ms(fit.time_s),
                     _error_cell(method, fit, verbose=False)]
            if run.paper:
                paper = p.get(method) if p else None
                cells += [f"{paper[0]:,}", f"{paper[1]:g}"] if paper else ["—", "—"]
            rows.append(tuple(cells))
    note = ("Without noise. ✗: max |δk − δk_true| above 1e-9 (GN, LM) or 1e-5 (EKF). GN is the paper's LSE; "
            "the paper's times are MATLAB's. Full table: report.md.")
    return Table("Table III — convergence without measurement noise", header, tuple(rows), note=note)


def _ms(value: Number) -> str:
    if isinstance(value, Spread):
        return cell(Spread(value.mean * 1e3, value.std * 1e3, value.n), 1)
    return cell(float(value) * 1e3, 1)


def terminal_table4(run: StudyRun) -> list[Table]:
    """Table IV condensed: mean distance after calibration per beam and estimator, per set [mm]."""
    lasers, tables = run.rig.frame_names, []
    for name in SETS:
        rows = []
        for case in run.figures.cases:
            if case.noisy["lm"].after.of(name)[lasers[0]].empty:
                continue
            n = f"{case.n_calibration}"
            rows += [(n, SHORT_LABELS[m], *_means(case.noisy[m].after.of(name), lasers)) for m in NOISY_ORDER]
            rows.append((n, "Cramér–Rao", *_values(case.predicted.of(name), lasers)))
            if run.paper:
                for method in ("lse", "ekf"):
                    paper = _paper_stats(TABLE_IV[name][method], case.n_calibration)
                    if paper:
                        rows.append((n, PAPER_LABELS[method], *_means(paper, lasers)))
        tables.append(Table(f"Table IV — mean distance after calibration, {name} set",
                            ("Cal. poses", "Method", *(f"{l} [mm]" for l in lasers)), tuple(rows),
                            note=f"Noise {run.noise.label()}; against the noise-free true spots. "
                                 "Mean / STD / max: report.md."))
    return tables


def terminal_tables(run: StudyRun) -> tuple[Table, ...]:
    """The study's tables for a 100-column terminal."""
    return (terminal_table2(run), terminal_table3(run), *terminal_table4(run))
