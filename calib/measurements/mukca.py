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
from calib.measurements.kinds.sockets import SocketSet

PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
_HOLE = re.compile(r"^hole_(\w+)\.csv$")


def read_mukca(folder: str | Path, joint_names: tuple[str, ...] = PANDA_JOINTS) -> SocketSet:
    """All placements under ``folder`` as one :class:`SocketSet`, placements in name order.

    Raises:
        MeasurementFileError: no placement folder with ``hole_*.csv`` files, a
            file whose rows do not hold one number per joint, or a bad number.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise MeasurementFileError("not a folder.", path=folder, hint="Give the folder that holds one sub-folder "
                                   "per placement, each with hole_0.csv and hole_1.csv.")
    q, placement, socket = [], [], []
    for sub in sorted(p for p in folder.iterdir() if p.is_dir()):
        for path in sorted(sub.iterdir()):
            m = _HOLE.match(path.name)
            if not m:
                continue
            rows = _read_rows(path, len(joint_names))
            q.append(rows)
            placement += [sub.name] * len(rows)
            socket += [m.group(1)] * len(rows)
    if not q:
        raise MeasurementFileError("no <placement>/hole_<socket>.csv file under the folder.", path=folder)
    return SocketSet(tuple(joint_names), np.concatenate(q), np.array(placement), np.array(socket))


def _read_rows(path: Path, n_joints: int) -> np.ndarray:
    rows = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = line.split(",")
        if len(cells) != n_joints:
            raise MeasurementFileError(f"{len(cells)} values where {n_joints} joint angles are expected.", path=path,
                                       line=number)
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            raise MeasurementFileError("a value is not a number.", path=path, line=number) from None
    if not rows:
        raise MeasurementFileError("the file holds no pose.", path=path)
    values = np.array(rows)
    if not np.all(np.isfinite(values)):
        raise MeasurementFileError("a value is not finite.", path=path, line=1 + int(np.argwhere(~np.isfinite(values))[0, 0]))
    return values
