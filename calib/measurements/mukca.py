"""Reading MUKCa's folder layout (platonics-delft/kinematics_calibration) as sockets data.

MUKCa stores one folder per placement of its two-socket tool, each with
``hole_0.csv`` and ``hole_1.csv``: one pose per row, the joint angles [rad],
no header. The socket label is the number after ``hole_``; the placement
label is the folder name.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from calib.errors import MeasurementFileError
from calib.files import decode_text, read_input
from calib.measurements.kinds.sockets import SocketSet

PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
_HOLE = re.compile(r"^hole_(\w+)\.csv$")


def mukca_files(folder: str | Path) -> dict[str, dict[str, Path]]:
    """The hole files of a MUKCa folder: ``{placement: {socket: path}}``, placements and sockets in name order.

    Raises:
        MeasurementFileError: ``folder`` is not a folder, holds no ``<placement>/hole_<socket>.csv``, or a
            placement folder lacks a socket file that the others have (or has fewer than two).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise MeasurementFileError("not a folder.", path=folder, hint="Give the folder that holds one sub-folder "
                                   "per placement, each with hole_0.csv and hole_1.csv.")
    files: dict[str, dict[str, Path]] = {}
    for sub in sorted(p for p in folder.iterdir() if p.is_dir()):
        holes = {m.group(1): path for path in sorted(sub.iterdir()) if (m := _HOLE.match(path.name))}
        if holes:
            files[sub.name] = holes
    if not files:
        raise MeasurementFileError("no <placement>/hole_<socket>.csv file under the folder.", path=folder)
    sockets = sorted({s for holes in files.values() for s in holes})
    for placement, holes in files.items():
        missing = [f"hole_{s}.csv" for s in sockets if s not in holes]
        if missing or len(holes) < 2:
            have = ", ".join(p.name for p in holes.values())
            raise MeasurementFileError(f"placement '{placement}' has {have} but no {' or '.join(missing) or 'second hole file'}"
                                       ": every placement needs a file per socket (hole_0.csv and hole_1.csv).",
                                       path=folder / placement, hint="Add the missing file, or move the placement "
                                       "folder out of the data folder.")
    return files


def read_mukca(folder: str | Path, joint_names: tuple[str, ...] = PANDA_JOINTS) -> SocketSet:
    """All placements under ``folder`` as one :class:`SocketSet`, placements in name order.

    Raises:
        MeasurementFileError: see :func:`mukca_files`; a file that is not UTF-8 text, whose rows do not hold one
            number per joint, or with a bad number (naming the file and line).
    """
    q, placement, socket = [], [], []
    for sub, holes in mukca_files(folder).items():
        for label, path in holes.items():
            rows = _read_rows(path, len(joint_names))
            q.append(rows)
            placement += [sub] * len(rows)
            socket += [label] * len(rows)
    return SocketSet(tuple(joint_names), np.concatenate(q), np.array(placement), np.array(socket))


def _read_rows(path: Path, n_joints: int) -> np.ndarray:
    """(n, n_joints) joint angles of one hole file [rad]."""
    text = decode_text(read_input(path, MeasurementFileError, "hole file"), path, MeasurementFileError, "hole file",
                       hint="MUKCa's hole files are comma-separated joint angles, one pose per line.")
    rows, numbers = [], []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = line.split(",")
        if len(cells) != n_joints:
            raise MeasurementFileError(f"{len(cells)} values where {n_joints} joint angles are expected.", path=path,
                                       line=number)
        try:
            rows.append([float(c) for c in cells])
            numbers.append(number)
        except ValueError:
            raise MeasurementFileError("a value is not a number.", path=path, line=number) from None
    if not rows:
        raise MeasurementFileError("the file holds no pose.", path=path)
    values = np.array(rows)
    if not np.all(np.isfinite(values)):
        raise MeasurementFileError("a value is not finite.", path=path,
                                   line=numbers[int(np.argwhere(~np.isfinite(values))[0, 0])])
    return values
