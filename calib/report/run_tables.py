"""The tables of a calibration run from one measurement set or several, of any kind, from a
:class:`~calib.runs.run.Run`.

The columns come from the kind: its figures (``observation.figures``: per beam for laser spots, per marker for
a tracker, heights and tilts for flush contacts), its placements when it has some, its items in the outlier
table. ``report.md`` gets the tables with full headers; the terminal gets the same figures under short headers,
so that each fits 100 columns.
"""

from __future__ import annotations

import numpy as np

from calib.report.tables import Table, selection_table
from calib.runs.kinds import PlacementRow, PoseOutliers
from calib.runs.run import Run, SetRun

PLACEMENT_NOTE = ("RMS: distance of the ball positions to their socket centre (the centres re-estimated with the "
                  "kinematics fixed); distance error: | ||c0 - c1|| - d |.")


PLACEMENT_HEADER = ("Placement", "Poses", "RMS nominal [mm]", "RMS calibrated [mm]", "Distance error nominal [mm]",
                    "Distance error calibrated [mm]")
TERMINAL_PLACEMENT_HEADER = ("Placement", "Poses", "RMS nom. [mm]", "RMS cal. [mm]", "Dist. err. nom. [mm]",
                             "Dist. err. cal. [mm]")
TERMINAL_PLACEMENT_NOTE = "RMS: ball positions to their socket centre; dist. err.: | ||c0 - c1|| - d |."


def placement_table(title: str, rows: tuple[PlacementRow, ...], terminal: bool = False) -> Table:
    """Per placement: RMS to the socket centre and distance error, nominal against calibrated [mm]."""
    cells = tuple((r.placement, str(r.poses), f"{1e3 * r.nominal.consistency_rms:.3f}",
                   f"{1e3 * r.calibrated.consistency_rms:.3f}", f"{1e3 * r.nominal.distance_error:.3f}",
                   f"{1e3 * r.calibrated.distance_error:.3f}") for r in rows)
    if terminal:
        return Table(title, TERMINAL_PLACEMENT_HEADER, cells, note=TERMINAL_PLACEMENT_NOTE)
    return Table(title, PLACEMENT_HEADER, cells, note=PLACEMENT_NOTE)


def figure_table(run: SetRun, terminal: bool = False, title: str = "Figures") -> Table:
    """Registration-only and calibrated figures of a set's poses, as the kind states them (``terminal``: short)."""
    names = list(dict.fromkeys(k for row in run.figures for k, v in row.figures.items()
                               if v is None and row.reason is not None or
                               isinstance(v, (int, float)) and not isinstance(v, bool)))
    short = {"registration only": "reg. only", "calibrated": "cal.", "calibration": "cal."} if terminal else {}
    cells = tuple((short.get(row.set, row.set).replace("testing: ", "test: "), short.get(row.model, row.model),
                   str(row.poses), *("n/a" if row.reason is not None and name in row.figures else
                                     _figure(row.figures.get(name)) for name in names)) for row in run.figures)
    reasons = [f"n/a ({row.set}, {row.model}): {row.reason}" for row in run.figures if row.reason is not None]
    note = ("Registration only: the nominal robot, the kind's nuisance (tracker, planes, centres) fitted to the set. "
            "Held out, the calibrated rows keep every estimate fixed (a held-out set with nuisance of its own, "
            "such as other socket placements, refits it with the robot fixed); a re-registered row refits the "
            "nuisance on the held-out set (optimistic). Predicted RMS: the Cramér–Rao prediction of the held-out "
            "RMS from the estimate's covariance and the run's σ, the held-out noise included, in the column's own "
            "measure (a marker's 3-D distance, a spot's 2-D distance, a height); `calib analyze` predicts the model "
            "error alone, per residual row.")
    if terminal:
        note = ("reg. only: nominal robot, nuisance fitted to the set; cal.: calibrated; predicted: Cramér–Rao, "
                "the noise included, in the column's own measure (report.md says more).")
    if reasons:
        note += " " + "; ".join(reasons) + ("." if terminal else
                                             " (results.json: null figures and this `reason`).")
    header = tuple(_short(_header(name)) if terminal else _header(name) for name in names)
    return Table(title, ("Set", "Model", "Poses", *header), cells, note=note)


def _short(header: str) -> str:
    """A terminal header: ``l1 mean [mm]`` -> ``l1 [mm]``, ``predicted RMS [mm]`` -> ``pred. rms [mm]``."""
    return header.replace(" RMS", " rms").replace(" mean", "").replace("predicted", "pred.")


def _figure(value) -> str:
    if value is None:
        return ""
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _header(name: str) -> str:
    """``height_rms_mm`` -> ``height RMS [mm]``."""
    for suffix, unit in (("_mm", "mm"), ("_deg", "deg")):
        if name.endswith(suffix):
            return f"{name[: -len(suffix)].replace('_rms', ' RMS').replace('_max', ' max').replace('_', ' ')} [{unit}]"
    return name.replace("_", " ")


def compliance_table(run: SetRun, title: str = "Joint compliances") -> Table | None:
    """The estimated joint compliances (``[parameters] elasticity``), or None without them."""
    r = run.result
    span = r.nuisance.groups.get("elasticity")
    if span is None:
        return None
    p = len(r.parameters)
    rows = tuple((name.removeprefix("elasticity."), unit, f"{value:.4g}", f"{std:.2g}")
                 for name, unit, value, std in zip(r.nuisance.names[span[0]:span[1]], r.nuisance.units[span[0]:span[1]],
                                                   r.nuisance_estimate[span[0]:span[1]], r.std[p + span[0]: p + span[1]]))
    return Table(title, ("Joint", "Unit", "Compliance", "Std"), rows,
                 note="Each joint deflects by its compliance times its gravity torque; not written into the URDF.")


def outlier_table(outliers: PoseOutliers, rejected_lines: tuple[int, ...] = (), limit: int = 20,
                  title: str = "Outlying poses") -> Table:
    """The largest outlying poses of the calibration data (by their largest item: a beam, a marker), and the
    poses outlier rejection dropped."""
    items = any(o.item for o in outliers.poses)
    rows = tuple((str(o.line), *((o.item,) if items else ()), f"{1e3 * o.residual:.3f}", f"{o.sigmas:.1f}")
                 for o in outliers.poses[:limit])
    sigma = f"σ = {outliers.sigma * 1e3:.4g} mm, the run's σ"
    note = (f"{len(outliers)} of {outliers.n_poses} poses beyond {outliers.threshold:g} σ ({sigma})" +
            (f"; showing the {limit} largest." if len(outliers) > limit else ".") if rows else
            f"No outliers beyond {outliers.threshold:g} σ among the {outliers.n_poses} poses ({sigma}).")
    if rejected_lines:
        note += f" Rejected poses (file lines): {', '.join(map(str, rejected_lines))}."
    return Table(title, ("Line", *(("Item",) if items else ()), "Residual [mm]", "Residual [σ]"), rows,
                 note=note)


def parameter_table(run: Run) -> Table:
    """Every estimated error with its standard deviation, lengths in mm and angles in degrees."""
    params, r = run.base.parameters, run.result
    index = {p.name: p.paper_index for p in run.rig.parameters}  # the paper's index k: MyBot's parameters only
    paper = any(index.get(p.name) for p in params)
    rows = []
    for p, v, s in zip(params, r.dk, r.std):
        f, unit = (1e3, "mm") if p.unit == "m" else (180 / np.pi, "deg")
        k = (str(index.get(p.name) or ""),) if paper else ()
        rows.append((*k, p.name, p.symbol, f"{v * f:+.4f} {unit}", f"{s * f:.4f} {unit}"))
    header = ("k",) * paper + ("Parameter", "Symbol", "Estimate", "σ")
    return Table("Estimated errors", header, tuple(rows))


def sets_table(run: Run, terminal: bool = False) -> Table:
    """Per set: kind, poses, the σ used [mm] and how it was obtained, the setup's σ [mm], its redundancy."""
    rows = []
    for name, s in run.sets.items():
        est = s.calibration.sigma_estimate
        rows.append((name, s.kind, str(len(s.data)), f"{1e3 * est.value:.4g}", est.source, f"{1e3 * est.setup:.4g}",
                     str(est.dof)))
    note = "" if terminal else ("Each set's rows are weighed by its own σ; σ is estimated from the set's residuals "
                                "over its redundancy (its rows less its nuisance's rank and its share of the "
                                "directions the data determine, the prior included), unless --fixed-sigma keeps the "
                                "setup's (docs/fusion.md).")
    return Table("Measurement sets", ("Set", "Kind", "Poses", "σ [mm]", "σ from", "Setup σ [mm]", "Redundancy"),
                 tuple(rows), note=note)


def set_tables(s: SetRun, terminal: bool = False, several: bool = False) -> list[Table]:
    """One set's tables: its figures, its placements, its joint compliances and its outlying poses (titles with the
    set's name when the run has ``several`` sets)."""
    of = f" of set {s.name}" if several else ""
    tables = [figure_table(s, terminal, f"Figures{of} ({s.kind})" if several else "Figures")] if s.figures else []
    for name, figures in s.placements.items():
        tables.append(placement_table(f"{s.name}: {name} placements" if several else f"{name.capitalize()} placements",
                                      figures, terminal))
    compliances = compliance_table(s, f"Joint compliances{of}")
    if compliances is not None:
        tables.append(compliances)
    tables.append(outlier_table(s.outliers, s.rejected_lines, title=f"Outlying poses{of}"))
    return tables


def report_tables(run: Run, terminal: bool = False) -> tuple[Table, ...]:
    """Every table of the run's ``report.md`` (``terminal``: with the terminal's short headers): per set, then the
    estimated errors (with several sets, first the sets' σ)."""
    tables = [sets_table(run, terminal)] if run.several else []
    for s in run.sets.values():
        tables += set_tables(s, terminal, run.several)
    return (*tables, parameter_table(run), *selection_table(run.auto_selection))


def terminal_tables(run: Run) -> tuple[Table, ...]:
    """The run's tables for a 100-column terminal."""
    return report_tables(run, terminal=True)
