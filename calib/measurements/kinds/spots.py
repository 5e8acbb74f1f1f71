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
from calib.measurements.simulation import sample_poses as measurable_poses
from calib.model.rig import Rig

NAME = "spots"
MEASURED = "the spots"
"""What the kind measures, in messages (``calib analyze``: "moves the spots like ...")."""
DATA = MeasurementSet
NOISE_MODEL = True
"""The kind's noise is the setup's ``[noise]`` model (``calib simulate --noise``), not a ``measurement.sigma``."""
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


def sample_poses(rig: Rig, n: int, rng: np.random.Generator, dk: np.ndarray | None = None) -> np.ndarray:
    """(n, n_joints) poses whose every beam is measurable, for the nominal robot and the actual one (``dk``)
    (:func:`calib.measurements.simulation.sample_poses`)."""
    return measurable_poses(rig, n, rng, dk_true=dk)


def simulate_set(rig: Rig, q: np.ndarray, dk: np.ndarray, rng: np.random.Generator, noise: bool = True
                 ) -> tuple[MeasurementSet, dict]:
    """The actual robot's spots at ``q`` (n, n_joints), plus the setup's ``[noise]`` when ``noise``.

    Returns:
        The set, and its truth: no nuisance, only ``noise`` (the CLI spelling of what was added).
    """
    spots = rig.spots(q, dk)
    if noise:
        spots = spots + rig.setup.noise.sample(rng, spots.shape)
    data = MeasurementSet(rig.joint_names, rig.laser_names, np.asarray(q, dtype=float), spots)
    return data, {"noise": rig.setup.noise.describe() if noise else "none"}

