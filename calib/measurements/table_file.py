"""The CSV layout shared by the measurement kinds other than laser spots.

One row per pose: one column per actuated joint (named as in the URDF) [rad or
m], then the kind's own columns, numeric (metres, unit quaternions) or labels
(a socket, a placement, a plane). ``#`` starts a comment line; blank lines are
skipped. Columns may come in any order; a column named after a URDF joint off the
chain (a gripper, the other arm) is read past and ignored. Every problem raises a
:class:`~calib.errors.MeasurementFileError` naming the file, line and column.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.errors import MeasurementFileError, suggest
from calib.files import decode_text, read_input
from calib.measurements.dataset import _bad_length, _check_duplicates, _check_joints, _is_number, _number, _rows
from calib.model.rig import Rig


@dataclass(frozen=True)
class Table:
    """The rows of a measurement table.

    Attributes:
        q: (n, n_joints) joint values [rad or m], in the rig's joint order.
        values: (n, n_numeric) the numeric columns, in the order asked for.
        labels: ``{column: (n,) str array}`` of the label columns.
        lines: (n,) 1-based line of each row.
        path: The file.
    """

    q: np.ndarray
    values: np.ndarray
    labels: dict[str, np.ndarray]
    lines: np.ndarray
    path: Path | None


def read_table(path: str | Path, rig: Rig, numeric: tuple[str, ...], labels: tuple[str, ...] = ()) -> Table:
    """Read a table of joints, ``numeric`` and ``labels`` columns for ``rig``.

    Raises:
        MeasurementFileError: a missing or empty file, a missing, unknown or
            duplicate column, a short or long row, a bad number, a joint value
            outside its limits, an empty label, or a duplicate row.
    """
    path = Path(path)
    raw = read_input(path, MeasurementFileError, "measurement file")
    text = decode_text(raw, path, MeasurementFileError, "measurement file", hint="Save it as UTF-8 CSV.")
    return parse_table(text, rig, numeric, labels, path)


def parse_table(text: str, rig: Rig, numeric: tuple[str, ...], labels: tuple[str, ...] = (),
                path: Path | None = None) -> Table:
    """Parse table text (see :func:`read_table`)."""
    if "\x00" in text:
        raise MeasurementFileError("the file holds NUL bytes; it is not a CSV text file.", path=path)
    expected = rig.joint_names + numeric + labels
    must = f"The header must be: {','.join(expected)}."
    rows = _rows(text.removeprefix("\ufeff"), path)
    if not rows:
        raise MeasurementFileError("the file is empty: no header and no poses.", path=path, hint=must)
    header_line, header = rows[0]
    names = [h.strip() for h in header]
    ignored = frozenset(rig.robot.joints) - set(rig.joint_names)  # joints off the chain (a gripper, the other arm)
    _check_header(names, expected, header_line, path, must, ignored)
    if len(rows) == 1:
        raise MeasurementFileError("the file has a header but no poses.", path=path, line=header_line,
                                   hint="Add one line per pose.")
    n, last = len(rows) - 1, len(text.splitlines())
    numbers = np.empty((n, len(rig.joint_names) + len(numeric)))
    label_values = {name: np.empty(n, dtype=object) for name in labels}
    lines = np.empty(n, dtype=int)
    where = {name: names.index(name) for name in expected}
    for r, (line, cells) in enumerate(rows[1:]):
        if len(cells) != len(names):
            _bad_length(cells, len(names), line, line == last, path)
        for c, name in enumerate(rig.joint_names + numeric):
            numbers[r, c] = _number(cells[where[name]], name, line, path)
        for name in labels:
            value = cells[where[name]].strip()
            if not value:
                raise MeasurementFileError("the label is empty.", path=path, line=line, column=name,
                                           hint="Give every pose its label.")
            label_values[name][r] = value
        lines[r] = line
    nj = len(rig.joint_names)
    q = numbers[:, :nj]
    _check_joints(q, lines, rig, path)
    keyed = np.column_stack([numbers] + [np.unique(v, return_inverse=True)[1] for v in label_values.values()])
    _check_duplicates(keyed, lines, path)
    return Table(q, numbers[:, nj:], {k: v.astype(str) for k, v in label_values.items()}, lines, path)


def _check_header(names: list[str], expected: tuple[str, ...], line: int, path: Path | None, must: str,
                  ignored: frozenset[str] = frozenset()) -> None:
    if all(_is_number(name) for name in names if name):
        raise MeasurementFileError("the first line holds numbers, not column names: the header line is missing.",
                                   path=path, line=line, hint=f"Add it above the first pose. {must}")
    seen: set[str] = set()
    for col, name in enumerate(names, start=1):
        if not name:
            raise MeasurementFileError(f"header column {col} has no name (a stray comma?).", path=path, line=line,
                                       column=col, hint=must)
        if name in seen:
            raise MeasurementFileError(f"column '{name}' appears twice in the header.", path=path, line=line,
                                       column=col, hint=must)
        seen.add(name)
        if name not in expected and name not in ignored:
            raise MeasurementFileError(f"unknown column '{name}'.{suggest(name, expected)}", path=path, line=line,
                                       column=col, hint=must)
    missing = [name for name in expected if name not in seen]
    if missing:
        raise MeasurementFileError(f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}.",
                                   path=path, line=line, hint=must)


def table_csv(joint_names: tuple[str, ...], q: np.ndarray, numeric: dict[str, np.ndarray],
              labels: dict[str, np.ndarray], comments: tuple[str, ...] = ()) -> str:
    """CSV text of a table, ``repr`` floats (exact round trip)."""
    out = io.StringIO()
    for line in comments:
        out.write(f"# {line}\n")
    out.write(",".join((*joint_names, *numeric, *labels)) + "\n")
    for i in range(len(q)):
        cells = [repr(float(v)) for v in q[i]] + [repr(float(v[i])) for v in numeric.values()]
        cells += [str(v[i]) for v in labels.values()]
        out.write(",".join(cells) + "\n")
    return out.getvalue()
