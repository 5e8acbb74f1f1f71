"""Laser spots on a screen (the paper's measurement): no nuisance parameters.

The file format is :mod:`calib.measurements.dataset`; simulation is
:mod:`calib.measurements.simulation`; the residual and Jacobian (eqs. 12-13)
are :meth:`calib.model.rig.Rig.spots_and_jacobian`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calib.measurements.dataset import MeasurementSet, read_measurements
from calib.measurements.kinds.base import Nuisance
from calib.model.rig import Rig

NAME = "spots"
DATA = MeasurementSet
DEFAULT_SELECTION = "base"
"""The screen is known, so nothing is a gauge: a base set of the selection (the paper's 34 parameters are one)."""
DEFAULT_SIGMA = 0.002 / np.sqrt(3.0)
"""σ per spot coordinate [m] when the setup's ``[noise]`` is ``none``: the paper's camera (uniform ±2 mm)."""


class SpotsObservation:
    """Measured spots ``(n, L, 2)`` against the rig's predicted spots [m]."""

    def __init__(self, rig: Rig, data: MeasurementSet) -> None:
        self.rig, self.data = rig, data
        self.nuisance = Nuisance()
        self.n_data = data.spots.size
        noise = rig.setup.noise.sigma
        self.sigma = noise if noise > 0 else DEFAULT_SIGMA  # [m] the camera's, per spot coordinate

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

    def held_out(self, data: MeasurementSet) -> "SpotsObservation":
        """The observation of held-out spots (no nuisance: the calibrated kinematics alone predict them)."""
        return SpotsObservation(self.rig, data)


def observe(rig: Rig, data: MeasurementSet) -> SpotsObservation:
    return SpotsObservation(rig, data)


def read(path: str | Path, rig: Rig) -> MeasurementSet:
    return read_measurements(path, rig)
