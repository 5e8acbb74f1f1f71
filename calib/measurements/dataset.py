"""Measurement sets and the measurement CSV file.

The file is what real data comes in, so its format is exact (docs/measurements.md):

* ``#`` starts a comment line; blank lines are skipped;
* the first other line is the header: one column per actuated joint, named as
  in the URDF [rad or m], and ``<laser>_y``, ``<laser>_z`` per laser [m, screen frame];
  a column named after a URDF joint off the calibrated chain (a gripper) is
  read, checked as numbers and ignored, with one logged note;
* every further line is one pose.

The reader rejects what it cannot trust with a :class:`MeasurementFileError`
naming the file, line and column.
"""

from __future__ import annotations

import csv
import io
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from calib.measurements.records import PoseRecords
from calib.errors import MeasurementFileError, suggest
from calib.files import atomic_write, decode_text, read_input
from calib.model.rig import Rig
from calib.measurements.screen import OK, OUTSIDE, REASONS

log = logging.getLogger(__name__)

DEGREE_HINT = 2 * math.pi + 1e-9


@dataclass(frozen=True)
class MeasurementSet(PoseRecords):
    """Joint values and measured spots of n poses.

    Attributes:
        joint_names: Column names of ``q``.
        laser_names: Laser order of ``spots``.
        q: (n, n_joints) joint values [rad or m].
        spots: (n, L, 2) measured (y, z) of each beam in the screen frame [m].
        source: The file the set was read from, if any.
        lines: (n,) line number of each pose in ``source`` (0 when not from a file).
    """

    joint_names: tuple[str, ...]
    laser_names: tuple[str, ...]
    q: np.ndarray
    spots: np.ndarray
    source: Path | None = None
    lines: np.ndarray | None = None

    PER_POSE = ("q", "spots", "lines")

    @property
    def columns(self) -> tuple[str, ...]:
        """CSV header: joints, then ``<laser>_y, <laser>_z``."""
        return self.joint_names + tuple(f"{l}_{c}" for l in self.laser_names for c in "yz")

    def to_csv(self, comments: Iterable[str] = ()) -> str:
        """The set as CSV text, with ``repr`` floats (exact round trip)."""
        return csv_text(self.columns, np.hstack([self.q, self.spots.reshape(len(self), -1)]), comments)


def csv_text(columns: Iterable[str], values: np.ndarray, comments: Iterable[str] = ()) -> str:
    """CSV text: ``#`` comment lines, the header, one row of ``values`` (n, n_columns) per line, ``repr`` floats."""
    out = io.StringIO()
    for line in comments:
        out.write(f"# {line}\n")
    out.write(",".join(columns) + "\n")
    for row in np.atleast_2d(values):
        out.write(",".join(repr(float(v)) for v in row) + "\n")
    return out.getvalue()


def columns_for(rig: Rig) -> tuple[str, ...]:
    """The header a measurement file of this rig must have."""
    return rig.joint_names + tuple(f"{l}_{c}" for l in rig.frame_names for c in "yz")


def write_measurements(path: str | Path, data: MeasurementSet, *, comments: Iterable[str] = (), force: bool = False,
                       inputs: Iterable[str | Path] = ()) -> Path:
    """Write a measurement file atomically; never over one of ``inputs``."""
    return atomic_write(path, data.to_csv(comments), force=force, inputs=inputs)


def read_measurements(path: str | Path, rig: Rig) -> MeasurementSet:
    """Read and check a measurement file for ``rig``.

    Raises:
        MeasurementFileError: naming the file, line and column, for a missing,
            unreadable or empty file, a file without header or without poses,
            a missing, unknown or duplicate column, a short or long row, a
            non-numeric, empty, NaN or infinite cell, a joint value outside its
            limits (or one that looks like degrees), a spot that looks like
            millimetres, a duplicate row, or a row whose beams the nominal
            model cannot bring to the screen.
    """
    path = Path(path)
    raw = read_input(path, MeasurementFileError, "measurement file")
    text = decode_text(raw, path, MeasurementFileError, "measurement file", hint="Save it as UTF-8 CSV.")
    return parse_measurements(text, rig, path)


def parse_measurements(text: str, rig: Rig, path: Path | None = None) -> MeasurementSet:
    """Parse measurement CSV text (see :func:`read_measurements`)."""
    values, lines = _table(text, columns_for(rig), (), off_chain_joints(rig), path,
                           "one line of joint values and spots per pose")
    nj = len(rig.joints)
    q, spots = values[:, :nj], values[:, nj:].reshape(len(values), len(rig.frame_names), 2)
    _check_joints(q, lines, rig, path)
    _check_spots(spots, lines, rig, path)
    _check_duplicates(values, lines, path)
    _check_nominal(q, spots, lines, rig, path)
    return MeasurementSet(rig.joint_names, rig.frame_names, q, spots, path, lines)


def read_poses(path: str | Path, rig: Rig) -> np.ndarray:
    """Read a pose file: the joint columns alone, or a whole measurement file (its spots are ignored).

    Returns:
        (n, n_joints) poses in the rig's joint order [rad or m].

    Raises:
        MeasurementFileError: as :func:`read_measurements` for the joint columns.
    """
    path = Path(path)
    raw = read_input(path, MeasurementFileError, "pose file")
    text = decode_text(raw, path, MeasurementFileError, "pose file", hint="Save it as UTF-8 CSV.")
    spot_columns = columns_for(rig)[len(rig.joints):]
    values, lines = _table(text, rig.joint_names, spot_columns, off_chain_joints(rig), path,
                           "one line of joint values per pose")
    q = values[:, :len(rig.joints)]
    _check_joints(q, lines, rig, path)
    return q


def write_poses(path: str | Path, rig: Rig, q: np.ndarray, *, comments: Iterable[str] = (), force: bool = False,
                inputs: Iterable[str | Path] = ()) -> Path:
    """Write poses (n, n_joints) [rad or m] atomically as the measurement file's joint columns."""
    return atomic_write(path, csv_text(rig.joint_names, q, comments), force=force, inputs=inputs)


def off_chain_joints(rig: Rig) -> frozenset[str]:
    """URDF joints that are not actuated joints of the calibrated chain (a gripper's): their columns are ignored."""
    return frozenset(rig.robot.joints) - set(rig.joint_names)


def _table(text: str, required: tuple[str, ...], optional: tuple[str, ...], ignored: frozenset[str],
           path: Path | None, what: str) -> tuple[np.ndarray, np.ndarray]:
    """The checked numeric table of a CSV text.

    Args:
        required: Columns that must be present.
        optional: Columns that may be present (all or none of them).
        ignored: Columns that may be present and are skipped, with a logged note.
        what: What one line holds, for the hint of a file without rows.

    Returns:
        values: (n, len(required) [+ len(optional)]) in that column order.
        lines: (n,) the file line of each row.
    """
    if "\x00" in text:
        raise MeasurementFileError("the file holds NUL bytes; it is not a CSV text file.", path=path)
    rows = _rows(text.removeprefix("\ufeff"), path)
    if not rows:
        raise MeasurementFileError("the file is empty: no header and no poses.", path=path,
                                   hint=f"The header must be: {','.join(required)}.")
    header_line, header = rows[0]
    order = _header(header, header_line, required, optional, ignored, path)
    if len(rows) == 1:
        raise MeasurementFileError("the file has a header but no poses.", path=path, line=header_line,
                                   hint=f"Add {what}.")
    values, lines = _cells(rows[1:], header, path, last_line=len(text.splitlines()))
    return values[:, order], lines


def _rows(text: str, path: Path | None) -> list[tuple[int, list[str]]]:
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        try:
            rows.append((number, next(csv.reader([line]))))
        except csv.Error as e:
            raise MeasurementFileError(f"the line is not valid CSV: {e}.", path=path, line=number) from e
    return rows


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _header(header: list[str], line: int, required: tuple[str, ...], optional: tuple[str, ...],
            ignored: frozenset[str], path: Path | None) -> np.ndarray:
    """Column index of each required column; ``ignored`` names (URDF joints off the chain) are noted and skipped."""
    names = [h.strip() for h in header]
    expected = required + optional
    must = f"The header must be: {','.join(required)}" + (f" (optionally followed by {','.join(optional)})."
                                                          if optional else ".")
    if all(_is_number(name) for name in names if name):
        raise MeasurementFileError("the first line holds numbers, not column names: the header line is missing.",
                                   path=path, line=line, hint=f"Add it above the first pose. {must}")
    if len(names) == 1:
        for sep, label in ((";", "semicolons"), ("\t", "tabs"), (" ", "spaces")):
            if sep in names[0].strip():
                raise MeasurementFileError(f"the header is separated by {label}, not commas.", path=path, line=line,
                                           hint=f"Save the file as comma-separated values. {must}")
    seen: set[str] = set()
    off_chain = []
    for col, name in enumerate(names, start=1):
        if name in seen:
            raise MeasurementFileError(f"column '{name}' appears twice in the header.", path=path, line=line,
                                       column=col, hint=must)
        seen.add(name)
        if not name:
            raise MeasurementFileError(f"header column {col} has no name (a stray comma?).", path=path, line=line,
                                       column=col, hint=must)
        if name not in expected and name in ignored:
            off_chain.append(name)
        elif name not in expected:
            raise MeasurementFileError(f"unknown column '{name}'.{suggest(name, expected)}", path=path, line=line,
                                       column=col, hint=must)
    if off_chain:
        log.warning("%s: column%s %s: URDF joint%s off the calibrated chain (root to the laser module), ignored.",
                    path or "measurements", "s" if len(off_chain) > 1 else "", ", ".join(off_chain),
                    "s" if len(off_chain) > 1 else "")
    missing = [name for name in required if name not in seen]
    if missing:
        raise MeasurementFileError(f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}.",
                                   path=path, line=line, hint=must)
    return np.array([names.index(name) for name in required])


def _cells(rows: list[tuple[int, list[str]]], header: list[str], path: Path | None,
           last_line: int) -> tuple[np.ndarray, np.ndarray]:
    values = np.empty((len(rows), len(header)))
    lines = np.empty(len(rows), dtype=int)
    for r, (line, cells) in enumerate(rows):
        if len(cells) != len(header):
            _bad_length(cells, len(header), line, line == last_line, path)
        for c, cell in enumerate(cells):
            values[r, c] = _number(cell, header[c].strip(), line, path)
        lines[r] = line
    return values, lines


def _bad_length(cells: list[str], n: int, line: int, last: bool, path: Path | None) -> None:
    if len(cells) < n:
        hint = ("The file may have been cut off while being written: complete or delete the line." if last
                else "Complete the row or delete it.")
        raise MeasurementFileError(f"the row is truncated: {len(cells)} cells where the header has {n}.", path=path,
                                   line=line, hint=hint)
    stray = " (a trailing comma?)" if all(not c.strip() for c in cells[n:]) else ""
    raise MeasurementFileError(f"the row is too long: {len(cells)} cells where the header has {n}{stray}.",
                               path=path, line=line)


def _number(cell: str, column: str, line: int, path: Path | None) -> float:
    text = cell.strip()
    if not text:
        raise MeasurementFileError("the cell is empty.", path=path, line=line, column=column,
                                   hint="Fill it in, or drop the pose.")
    try:
        value = float(text)
    except ValueError:
        comma = " (decimal commas are not allowed: write 0.5, not 0,5)" if "," in text else ""
        raise MeasurementFileError(f"'{text[:40]}' is not a number{comma}.", path=path, line=line,
                                   column=column) from None
    if not math.isfinite(value):
        raise MeasurementFileError(f"'{text}' is not a finite number.", path=path, line=line, column=column,
                                   hint="Drop the pose or measure it again.")
    return value


def _check_joints(q: np.ndarray, lines: np.ndarray, rig: Rig, path: Path | None) -> None:
    revolute = np.array([j.type == "revolute" for j in rig.joints])
    lo, hi = rig.lower - 1e-9, rig.upper + 1e-9
    tolerance = rig.setup.measurement.limit_tolerance
    # beyond ±2π and beyond the joint's own range (a UR10's ±2π joint at its limit is radians)
    span = np.where(np.isfinite(lo) & np.isfinite(hi), np.maximum(np.abs(lo), np.abs(hi)), 0.0)  # continuous: none
    hint = np.maximum(DEGREE_HINT, span + tolerance)[revolute]
    if np.any(np.abs(q[:, revolute]) > hint):
        r, c = np.argwhere(np.abs(q[:, revolute]) > hint)[0]
        c = np.flatnonzero(revolute)[c]
        raise MeasurementFileError(f"joint value {q[r, c]:g} is beyond ±2π: it looks like degrees, but the file is in "
                                   "radians.", path=path, line=int(lines[r]), column=rig.joint_names[c],
                                   hint="Convert the joint columns to radians (multiply by π/180)."
                                   + (" A continuous joint turned more than once: wrap the value into [-π, π]."
                                      if rig.joints[c].continuous else ""))
    bad = np.argwhere((q < lo - tolerance) | (q > hi + tolerance))
    if bad.size:
        r, c = bad[0]
        j = rig.joints[c]
        raise MeasurementFileError(f"joint value {q[r, c]:g} is outside the limits [{j.lower:g}, {j.upper:g}] of "
                                   f"joint '{j.name}' by more than measurement.limit_tolerance = {tolerance:g}."
                                   f"{_unit_guess(q, c, rig)}", path=path, line=int(lines[r]),
                                   column=j.name, hint="Check the column order and units, or the URDF limits.")
    _warn_past_limits(q, lo, hi, rig, path, tolerance)


def _warn_past_limits(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, rig: Rig, path: Path | None,
                      tolerance: float) -> None:
    """One warning for the joint values past their limits but within the tolerance (kept as recorded)."""
    beyond = np.maximum(lo - q, q - hi) + 1e-9  # (n, n_joints) > 0 past a limit (lo, hi have 1e-9 of slack)
    past = beyond > 1e-9
    beyond = np.where(past, beyond, 0.0)
    if not past.any():
        return
    worst = [f"{rig.joint_names[c]} by {beyond[:, c].max() * 1e3:.3g} "
             f"{'mrad' if rig.joints[c].type == 'revolute' else 'mm'}" for c in np.flatnonzero(past.any(axis=0))]
    log.warning("%s: %d joint value%s past the URDF limits, within measurement.limit_tolerance = %g, kept as "
                "recorded (at most: %s).", path if path is not None else "measurements", int(past.sum()),
                "s" if past.sum() > 1 else "", tolerance, ", ".join(worst))


def _unit_guess(q: np.ndarray, c: int, rig: Rig) -> str:
    """A sentence saying the column looks like degrees (or millimetres), or an empty string.

    Said when most of the column is outside the limits and all of it fits once converted.
    """
    joint = rig.joints[c]
    factor, unit, fix = ((np.pi / 180, "degrees", "radians") if joint.type == "revolute"
                         else (1e-3, "millimetres", "metres"))
    raw = q[:, c]
    outside = np.mean((raw < joint.lower - 1e-9) | (raw > joint.upper + 1e-9))
    converted = raw * factor
    if outside > 0.5 and np.all((converted >= joint.lower - 1e-9) & (converted <= joint.upper + 1e-9)):
        return (f" {outside:.0%} of the column is outside the limits, and all of it fits once converted from "
                f"{unit}: it looks like {unit}, but the file is in {fix}.")
    return ""


def _check_spots(spots: np.ndarray, lines: np.ndarray, rig: Rig, path: Path | None) -> None:
    from calib.measurements.kinds.laser_screen import laser_screen  # here: the kinds' package imports this module

    screen = laser_screen(rig).screen
    bounds = screen.bounds
    tol = 0.05 * np.max(screen.size)
    lo, hi = bounds[:, 0] - tol, bounds[:, 1] + tol
    out = (spots < lo) | (spots > hi)  # (n, L, 2)
    if not np.any(out):
        return
    r, l, a = np.argwhere(out)[0]
    where = dict(path=path, line=int(lines[r]), column=f"{rig.frame_names[l]}_{'yz'[a]}")
    value = spots[r, l, a]
    reach = np.max(np.abs(bounds)) + np.max(screen.size)
    scaled_inside = np.all((spots / 1000 >= lo) & (spots / 1000 <= hi))
    if scaled_inside and np.mean(out) > 0.5:
        raise MeasurementFileError(f"spot {value:g} lies outside the screen, as do {np.mean(out):.0%} of the spot "
                                   "values, and all of them divided by 1000 lie inside it: the spots look like "
                                   "millimetres, but the file is in metres.", hint="Divide the spot columns by 1000.",
                                   **where)
    if abs(value) > 10 * reach:
        raise MeasurementFileError(f"spot {value:g} is far beyond the screen ({reach:g} m): it looks like "
                                   "millimetres, but spots are in metres.", hint="Divide the spot by 1000.", **where)
    raise MeasurementFileError(f"spot {value:g} m lies outside the screen, whose {'yz'[a]} range is "
                               f"[{bounds[a, 0]:g}, {bounds[a, 1]:g}] m.",
                               hint="Check the [screen] section of the setup, or drop the pose.", **where)


def _check_duplicates(values: np.ndarray, lines: np.ndarray, path: Path | None) -> None:
    _, first, counts = np.unique(values, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        row = values[first[np.argmax(counts > 1)]]
        same = np.flatnonzero(np.all(values == row, axis=1))
        raise MeasurementFileError(f"the row repeats line {lines[same[0]]} exactly.", path=path, line=int(lines[same[1]]),
                                   hint="Remove the duplicate: a repeated row counts one pose twice.")


def _check_nominal(q: np.ndarray, spots: np.ndarray, lines: np.ndarray, rig: Rig, path: Path | None) -> None:
    from calib.measurements.kinds.laser_screen import laser_screen  # here: the kinds' package imports this module

    codes = laser_screen(rig).measurability(q)
    impossible = (codes != OK) & (codes != OUTSIDE)  # behind or grazing: no spot at all
    if np.any(impossible):
        r, l = np.argwhere(impossible)[0]
        raise MeasurementFileError(f"at these joint values the nominal beam '{rig.frame_names[l]}' cannot reach the "
                                   f"screen ({REASONS[int(codes[r, l])]}), yet the file gives it a spot.",
                                   path=path, line=int(lines[r]), column=f"{rig.frame_names[l]}_y",
                                   hint="Check the joint columns (order, units) and the setup's [screen] section.")
