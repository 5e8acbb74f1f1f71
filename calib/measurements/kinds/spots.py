"""Laser spots on a screen (the paper's measurement): no nuisance parameters and no gauge (the screen is known).

The file format is :mod:`calib.measurements.dataset`; simulation is
:mod:`calib.measurements.simulation`; the residual and Jacobian (eqs. 12-13)
are :meth:`calib.model.rig.Rig.spots_and_jacobian`. The observation's σ is the setup's camera noise
(``[noise]``, :data:`DEFAULT_SIGMA` for a noise-free setup): the start of the run's σ estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.measurements.dataset import MeasurementSet, read_measurements
from calib.measurements.kinds.base import Nuisance
from calib.model.rig import Rig

NAME = "spots"
DATA = MeasurementSet
DEFAULT_SELECTION = "base"
"""No gauge: a base set is the selection itself wherever the poses determine it."""
FULL_RANK = True
"""The data must determine every selected parameter (no gauge, no nuisance: a direction left to the prior means
poses too few or too alike, or a preset the spots cannot see), by the rank rule of
:func:`calib.analysis.identifiability.check_identifiable`."""
DEFAULT_SIGMA = 0.001
"""σ per spot coordinate [m] when the setup's ``[noise]`` is ``none``: the start of the run's σ estimate."""


@dataclass(frozen=True)
class BeamFigures:
    """The spot distances of a set of poses, per beam: the paper's figure (Tables II and IV).

    Attributes:
        poses: Number of poses.
        beams: Laser names.
        distances: (n, L) distance between measured and predicted spot of each beam [m].
    """

    poses: int
    beams: tuple[str, ...]
    distances: np.ndarray

    def as_dict(self) -> dict:
        """RMS and largest spot distance of all beams, and each beam's mean distance [mm]."""
        d = np.asarray(self.distances, dtype=float)
        doc = {"rms_mm": 1e3 * float(np.sqrt(np.mean(d**2))), "max_mm": 1e3 * float(d.max())}
        doc.update({f"{b}_mean_mm": 1e3 * float(d[:, k].mean()) for k, b in enumerate(self.beams)})
        return doc


class SpotsObservation:
    """Measured spots ``(n, L, 2)`` against the rig's predicted spots [m]."""

    def __init__(self, rig: Rig, data: MeasurementSet) -> None:
        self.rig, self.data = rig, data
        self.nuisance = Nuisance()
        self.n_data = data.spots.size
        self.sigma = float(rig.setup.noise.sigma) or DEFAULT_SIGMA
        self.item_names = tuple(data.laser_names)

    def residual(self, dk: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """(n_data,) ``e`` alone (one forward kinematics per pose, no Jacobian)."""
        return (self.data.spots - self.rig.spots(self.data.q, dk, check=False)).ravel()

    def evaluate(self, dk: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        spots, J = self.rig.spots_and_jacobian(self.data.q, dk)
        return (self.data.spots - spots).ravel(), J.reshape(-1, J.shape[-1])

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        """(n, L, 2) measured minus predicted spots [m]."""
        return e[: self.n_data].reshape(self.data.spots.shape)

    def fit_nuisance(self, dk: np.ndarray) -> np.ndarray:
        return np.zeros(0)

    def figures(self, dk: np.ndarray, nu: np.ndarray) -> BeamFigures:
        """The distance of each beam's spot at ``dk`` (no nuisance)."""
        r = self.data_residual(self.residual(dk, nu))
        return BeamFigures(len(self.data), self.item_names, np.linalg.norm(r, axis=-1))

    def held_out(self, data: MeasurementSet) -> "SpotsObservation":
        """The observation of held-out spots (nothing to carry over: the screen is known)."""
        return SpotsObservation(self.rig, data)


def observe(rig: Rig, data: MeasurementSet) -> SpotsObservation:
    return SpotsObservation(rig, data)


def read(path: str | Path, rig: Rig) -> MeasurementSet:
    return read_measurements(path, rig)
