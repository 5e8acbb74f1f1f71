"""Lengths given in millimetres where metres are expected: caught for every measurement kind.

Joint values in degrees are caught by the joint limits (:mod:`calib.measurements.dataset`); lengths have no
limits, so they are compared with the robot: a measured set of positions spreads about as much as the nominal
robot's, whatever the frame they are measured in, and a tool offset or a distance on a tool is well below
:data:`SETUP_LENGTH_LIMIT`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from calib.errors import MeasurementFileError, SetupError

SETUP_LENGTH_LIMIT = 5.0
"""[m] a length of the setup (a tool offset, a distance between sockets) beyond this is taken for millimetres."""
SPREAD_RATIO = 20.0
"""Measured positions that spread this many times more than the nominal robot's are taken for millimetres."""


def check_setup_lengths(values: Iterable[float], path: Path | None, key: str) -> None:
    """Refuse a setup length beyond :data:`SETUP_LENGTH_LIMIT` [m] (it looks like millimetres).

    Raises:
        SetupError: naming the file and ``key``.
    """
    for v in values:
        if abs(v) > SETUP_LENGTH_LIMIT:
            raise SetupError(f"'{key}' holds {v:g}, more than {SETUP_LENGTH_LIMIT:g} m: it looks like millimetres, "
                             "but the setup is in metres.", path=path, key=key, hint="Divide it by 1000.")


def spread(points: np.ndarray) -> float:
    """RMS distance of (..., 3) points from their centroid [same unit as the points]."""
    flat = np.asarray(points, dtype=float).reshape(-1, 3)
    return float(np.sqrt(np.mean(np.sum((flat - flat.mean(axis=0)) ** 2, axis=1))))


def check_positions(measured: np.ndarray, nominal: np.ndarray, path: Path | None, line: int, column: str) -> None:
    """Refuse measured positions that spread :data:`SPREAD_RATIO` times more than the nominal robot's.

    The spread (:func:`spread`) does not depend on the frame of the measurements, so it compares positions in
    a tracker's frame with the forward kinematics in the root frame.

    Args:
        measured: (n, k, 3) positions read from the file [m].
        nominal: (n, k, 3) the nominal robot's positions of the same points [m] (any frame).
        path: The file.
        line: The line to name (the header's).
        column: The first position column.

    Raises:
        MeasurementFileError: naming the file, the line and the column.
    """
    robot, data = spread(nominal), spread(measured)
    if robot > 0 and data > SPREAD_RATIO * robot:
        raise MeasurementFileError(f"the positions spread over {data:.4g} (RMS about their centre), {data / robot:.0f} "
                                   f"times the nominal robot's {robot:.3g} m: they look like millimetres, but the file "
                                   "is in metres.", path=path, line=line, column=column,
                                   hint="Divide the position columns by 1000.")
