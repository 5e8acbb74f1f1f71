"""Tables II-IV of the simulated study, ours beside the paper's."""

from __future__ import annotations

from calib.study.paper_figures import TABLE_II, TABLE_III, TABLE_IV
from calib.report.tables import Table, cell

SETS = ("calibration", "testing")
RECOVERED = {"lse": 1e-9, "lm": 1e-9, "ekf": 1e-5}
"""Largest max |dk error| [m, rad] counted as exact recovery in Table III."""
METHOD_LABELS = {"lm": "LSE (damped LM)", "lse": "LSE (Gauss-Newton)", "ekf": "EKF (paper settings)"}


def _beams(stats: dict | None, lasers: tuple[str, ...], digits: int = 2) -> list[str]:
    """mean / STD / max per beam, each as a cell."""
    out = []
    for l in lasers:
        s = (stats or {}).get(l)
        out.append("—" if s is None else f"{cell(s['mean'], digits)} / {cell(s['std'], digits)} / {cell(s['max'], digits)}")
    return out


def _mean_only(values: dict | None, lasers: tuple[str, ...], digits: int = 2) -> list[str]:
    return ["—" if not values else f"{cell(values[l], digits)}" for l in lasers]


def table2(figures: dict, lasers: tuple[str, ...], paper: bool) -> list[Table]:
    """Table II: distance errors before calibration, per set."""
    tables = []
    for name in SETS:
        rows = []
        for case, (n, sets) in enumerate(figures.items(), start=1):
            if sets[name] and not _empty(sets[name]):
                rows.append((f"{case}", f"{n}", "ours", *_beams(sets[name], lasers, 1)))
            if paper and int(n) in TABLE_II[name]:
                rows.append((f"{case}", f"{n}", "paper", *_beams(TABLE_II[name][int(n)], lasers, 1)))
        tables.append(Table(f"Table II — distance errors before calibration, {name} set (mm: mean / STD / max)",
                            ("Case", "Cal. poses", "Source", *lasers), tuple(rows),
                            note="Ours: nominal-model spots against the actual robot's noise-free spots."))
    return tables


def _empty(stats: dict) -> bool:
    first = next(iter(stats.values()))
    m = first["mean"]
    m = m["mean"] if isinstance(m, dict) else m
    return isinstance(m, float) and m != m  # NaN: no poses in the set


def table3(figures: dict, paper: bool) -> Table:
    """Table III: noise-free convergence, iterations / time / max |dk error|."""
    header = ("Case", "Poses", "LSE (GN) it.", "time [s]", "max abs(δk err)", "LM it.", "time [s]", "max abs(δk err)",
              "EKF it.", "time [s]", "max abs(δk err)")
    if paper:
        header += ("paper LSE it.", "time [s]", "paper EKF it.", "time [s]")
    rows = []
    for case, (n, row) in enumerate(figures.items(), start=1):
        cells = [f"{case}", f"{n}"]
        for method in ("lse", "lm", "ekf"):
            r = row[method]
            err = cell(r["max_abs_error"], 1, sci=True)
            worst = r["max_abs_error"]["mean"] + r["max_abs_error"]["std"] if isinstance(r["max_abs_error"], dict) \
                else r["max_abs_error"]
            if worst > RECOVERED[method]:
                err += " ✗ not recovered"
            if not _all_converged(r):
                err += f" (stopped: {', '.join(r['stop_reason']) if isinstance(r['stop_reason'], list) else r['stop_reason']})"
            cells += [cell(r["iterations"], 0), cell(r["time_s"], 4), err]
        if paper:
            p = TABLE_III.get(int(n))
            cells += [str(p["lse"][0]), f"{p['lse'][1]}", f"{p['ekf'][0]:,}", f"{p['ekf'][1]:.0f}"] if p else ["—"] * 4
        rows.append(tuple(cells))
    note = ("Without noise: exact recovery means max abs(δk − δk_true) ≤ 1e-9 (m, rad) for LSE and LM, ≤ 1e-5 for "
            "the EKF; '✗ not recovered' marks a case that misses it (with several trials: mean + std). "
            "The EKF's steps shrink geometrically near the solution, so the paper's stopping rule (||step|| and ||e|| "
            "< 1e-7) ends it before machine precision. Paper times are MATLAB's.")
    return Table("Table III — convergence without measurement noise", header, tuple(rows), note=note)


def _all_converged(r: dict) -> bool:
    c = r["converged"]
    return c if isinstance(c, bool) else c.get("fraction_true", 0.0) == 1.0


def table4(figures: dict, lasers: tuple[str, ...], paper: bool, noise: str) -> list[Table]:
    """Table IV: distance errors after calibration with noise, per set."""
    tables = []
    for name in SETS:
        rows = []
        for case, (n, row) in enumerate(figures.items(), start=1):
            if _empty(row["lm"][name]):
                continue
            for method in ("lm", "lse", "ekf"):
                rows.append((f"{case}", f"{n}", METHOD_LABELS[method], *_beams(row[method][name], lasers)))
            rows.append((f"{case}", f"{n}", "Cramér–Rao prediction (mean)", *_mean_only(row["predicted"][name], lasers)))
            if paper:
                for method in ("lse", "ekf"):
                    p = TABLE_IV[name][method].get(int(n))
                    if p:
                        rows.append((f"{case}", f"{n}", f"paper {method.upper()}", *_beams(p, lasers)))
        note = (f"Noise {noise} per coordinate. Distances between the calibrated model's spots and the actual robot's "
                "noise-free spots, as in the paper. The prediction is the expected distance from the estimate's "
                "covariance σ²(JᵀJ)⁻¹.")
        tables.append(Table(f"Table IV — distance errors after calibration, {name} set (mm: mean / STD / max)",
                            ("Case", "Cal. poses", "Method", *lasers), tuple(rows), note=note))
    return tables
