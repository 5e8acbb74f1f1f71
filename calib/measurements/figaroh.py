"""Reading FIGAROH's calibration files (thanhndv212/figaroh-examples) as calib measurement tables.

Two layouts:

* **mocap points**: a header ``x1,y1,z1,...,xK,yK,zK`` (K markers [m], in the tracker's frame), then
  joint columns, then bookkeeping columns (row numbers, timestamps, ...): the ``points`` kind;
* **table contact**: a first line ``,,,,joint_names,<joint>,...``, then one row per posture with five
  leading fields (``gripper``, the end effector, ``handle``, ``<plane>/<posture>``, ``joint_states``) and
  the joint positions [rad]: the ``flush`` kind, the plane label being the part before ``/``.

Which columns are joints: the names of the URDF when one is given, else the names ending in ``_joint``
(FIGAROH's robots); any other column is left out and named in :attr:`FigarohTable.skipped`.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.errors import MeasurementFileError
from calib.files import decode_text, read_input
from calib.measurements.table_file import table_csv

_MARKER = re.compile(r"^([xyz])(\d+)$")
LEADING = 5
"""Fields before the joints in the table-contact layout."""


@dataclass(frozen=True)
class FigarohTable:
    """One FIGAROH file as calib columns.

    Attributes:
        layout: ``"points"`` (mocap) or ``"flush"`` (table contact): the calib kind it goes with.
        joint_names: The joint columns kept.
        q: (n, n_joints) joint values [rad or m].
        markers: points: the marker names kept, in file order.
        points: points: (n, n_markers, 3) positions [m] in the tracker frame.
        plane: flush: (n,) plane labels.
        posture: flush: (n,) posture labels (``contact_21``), for messages.
        skipped: Columns left out (not a joint, not a kept marker).
        effector: flush: the end effector the file names (``talos/left_gripper``).
    """

    layout: str
    joint_names: tuple[str, ...]
    q: np.ndarray
    markers: tuple[str, ...] = ()
    points: np.ndarray | None = None
    plane: np.ndarray | None = None
    posture: np.ndarray | None = None
    skipped: tuple[str, ...] = ()
    effector: str = ""

    def to_csv(self, comments: tuple[str, ...] = ()) -> str:
        """calib's CSV of the table's kind (:mod:`calib.measurements.table_file`)."""
        if self.layout == "points":
            numeric = {f"{m}_{a}": self.points[:, k, i] for k, m in enumerate(self.markers) for i, a in enumerate("xyz")}
            return table_csv(self.joint_names, self.q, numeric, {}, comments)
        return table_csv(self.joint_names, self.q, {}, {"plane": self.plane}, comments)


def read_figaroh(path: str | Path, joints: frozenset[str] | None = None,
                 markers: tuple[str, ...] | None = None) -> FigarohTable:
    """Read a FIGAROH file of either layout.

    Args:
        path: The CSV file.
        joints: The URDF's joint names (which columns are joints); None = the names ending in ``_joint``.
        markers: points: names of the first markers, in file order (the others are left out); None = all,
            named ``m1``, ``m2``, ...

    Raises:
        MeasurementFileError: neither layout, no joint column, a short row or a bad number (with its line).
    """
    path = Path(path)
    text = decode_text(read_input(path, MeasurementFileError, "FIGAROH file"), path, MeasurementFileError,
                       "FIGAROH file")
    rows = [(i, row) for i, row in enumerate(csv.reader(io.StringIO(text.removeprefix("\ufeff"))), start=1)
            if any(cell.strip() for cell in row)]
    if len(rows) < 2:
        raise MeasurementFileError("the file has no header and postures.", path=path)
    header = [h.strip() for h in rows[0][1]]
    is_joint = (lambda name: name in joints) if joints is not None else (lambda name: name.endswith("_joint"))
    if len(header) > LEADING and header[LEADING - 1] == "joint_names" and not any(header[:LEADING - 1]):
        return _contact(path, header, rows[1:], is_joint)
    if header[:3] == ["x1", "y1", "z1"]:
        return _mocap(path, header, rows[1:], is_joint, markers)
    raise MeasurementFileError("neither of FIGAROH's layouts: a mocap file starts with x1,y1,z1; a table-contact "
                               f"file with ',,,,joint_names'.", path=path, line=rows[0][0])


def _numbers(path: Path, rows: list[tuple[int, list[str]]], columns: list[int], names: list[str],
             width: int) -> np.ndarray:
    out = np.empty((len(rows), len(columns)))
    for r, (line, cells) in enumerate(rows):
        if len(cells) != width:
            raise MeasurementFileError(f"the row has {len(cells)} fields, the header {width}.", path=path, line=line)
        for c, col in enumerate(columns):
            try:
                out[r, c] = float(cells[col])
            except ValueError:
                raise MeasurementFileError(f"'{cells[col]}' is not a number.", path=path, line=line,
                                           column=names[c]) from None
    return out


def _mocap(path: Path, header: list[str], rows, is_joint, markers: tuple[str, ...] | None) -> FigarohTable:
    groups: dict[int, dict[str, int]] = {}
    for col, name in enumerate(header):
        m = _MARKER.match(name)
        if m:
            groups.setdefault(int(m.group(2)), {})[m.group(1)] = col
    numbers = sorted(k for k, g in groups.items() if len(g) == 3)
    names = markers if markers is not None else tuple(f"m{k}" for k in numbers)
    if len(names) > len(numbers):
        raise MeasurementFileError(f"{len(names)} marker names for {len(numbers)} markers (x1,y1,z1 ...).", path=path,
                                   key="--markers")
    kept = numbers[:len(names)]
    marker_cols = [groups[k][a] for k in kept for a in "xyz"]
    joint_cols = [c for c, name in enumerate(header) if is_joint(name)]
    _need_joints(path, joint_cols)
    used = set(marker_cols) | set(joint_cols)
    skipped = tuple(name for c, name in enumerate(header) if c not in used)
    values = _numbers(path, rows, joint_cols + marker_cols, [header[c] for c in joint_cols + marker_cols], len(header))
    nj = len(joint_cols)
    return FigarohTable("points", tuple(header[c] for c in joint_cols), values[:, :nj], tuple(names),
                        values[:, nj:].reshape(len(rows), len(kept), 3), skipped=skipped)


def _contact(path: Path, header: list[str], rows, is_joint) -> FigarohTable:
    joint_cols = [c for c in range(LEADING, len(header)) if is_joint(header[c])]
    _need_joints(path, joint_cols)
    q = _numbers(path, rows, joint_cols, [header[c] for c in joint_cols], len(header))
    labels = [cells[LEADING - 2].strip() for _, cells in rows]
    for (line, _), label in zip(rows, labels):
        if not label:
            raise MeasurementFileError("the posture field (4th) is empty.", path=path, line=line)
    plane = np.array([label.split("/")[0] for label in labels])
    posture = np.array([label.split("/", 1)[-1] for label in labels])
    skipped = tuple(header[c] for c in range(LEADING, len(header)) if c not in joint_cols)
    return FigarohTable("flush", tuple(header[c] for c in joint_cols), q, plane=plane, posture=posture,
                        skipped=skipped, effector=rows[0][1][1].strip())


def _need_joints(path: Path, columns: list[int]) -> None:
    if not columns:
        raise MeasurementFileError("no joint column: none of the header's names is a joint.", path=path,
                                   hint="Give the robot's URDF with --urdf, whose joint names the columns use.")


def starter_setup(table: FigarohTable) -> str:
    """A starter setup for the table's kind; the links the file cannot name are left to fill in."""
    if table.layout == "points":
        markers = ", ".join(f'{m} = "TOOL_LINK"' for m in table.markers)
        return ("[measurement]\n"
                'kind = "points"\n'
                f"markers = {{ {markers} }}   # the link each marker is fixed to (one link for all)\n"
                "sigma = 0.0005                 # [m] per coordinate\n")
    return ("[chain]\n"
            'base = "SOLE_LINK"               # the link the robot stands on, e.g. left_sole_link\n\n'
            "[measurement]\n"
            'kind = "flush"\n'
            f'contact_link = "CONTACT_LINK"   # the link whose face is flush ({table.effector or "the effector"})\n'
            "offset = [0.0, 0.0, 0.0]         # [m] the contact frame's origin in that link\n"
            "sigma = 0.001                    # [m] of height\n"
            "sigma_angle = 0.001              # [rad] of roll and pitch\n")


__all__ = ["FigarohTable", "read_figaroh", "starter_setup"]
