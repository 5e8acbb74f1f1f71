"""Laser spots on a screen (the paper's measurement): no nuisance parameters and no gauge (the screen is known).

The instrument, the laser module and the screen, is :class:`~calib.measurements.kinds.laser_screen.LaserScreen`:
the residual and Jacobian (eqs. 12-13) are its
:meth:`~calib.measurements.kinds.laser_screen.LaserScreen.spots_and_jacobian`. The file format is
:mod:`calib.measurements.dataset`; simulation is :mod:`calib.measurements.simulation`. The observation's σ is the setup's camera noise
(``[noise]``, :data:`DEFAULT_SIGMA` for a noise-free setup): the start of the run's σ estimate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from calib.measurements.dataset import MeasurementSet, csv_text, read_measurements, read_poses
from calib.measurements.kinds.base import FileLayout, Nuisance
from calib.measurements.kinds.laser_screen import laser_screen
from calib.measurements.simulation import sample_poses as measurable_poses
from calib.model.rig import Rig

if TYPE_CHECKING:  # the 3-D view's: calib.measurements.kinds.spot_view imports them when something is drawn
    from calib.measurements.kinds.marks import Model, SceneOptions, View

NAME = "spots"
MEASURED = "the spots"
"""What the kind measures, in messages (``calib analyze``: "moves the spots like ...")."""
CHAIN_END = None
"""Measured with the laser module: the chain ends at the module (``[module]``), and ``[measurement]`` names
no link."""
DATA = MeasurementSet
LAYOUT = FileLayout(per_item=("_y", "_z"), item="laser")
"""The file's columns besides the joints: ``<laser>_y,<laser>_z`` per laser."""
NOISE_MODEL = True
"""The kind's noise is the setup's ``[noise]`` model (``calib simulate --noise``), not a ``measurement.sigma``."""
DEFAULT_SELECTION = "base"
"""The screen is known, so nothing is a gauge: a base set of the selection (the paper's 34 parameters are one)."""
FULL_RANK = True
"""The data must determine every selected parameter (no gauge, no nuisance: a direction left to the prior means
poses too few or too alike, or a preset the spots cannot see), by the rank rule of
:func:`calib.analysis.identifiability.check_identifiable`."""
DEFAULT_SIGMA = 0.002 / np.sqrt(3.0)
"""σ per spot coordinate [m] when the setup's ``[noise]`` is ``none``: the paper's camera (uniform ±2 mm)."""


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
    """Measured spots ``(n, L, 2)`` against the spots the rig's laser module and screen predict [m]."""

    def __init__(self, rig: Rig, data: MeasurementSet) -> None:
        self.rig, self.data = rig, data
        self.instrument = laser_screen(rig)
        self.nuisance = Nuisance()
        self.n_data = data.spots.size
        noise = rig.setup.noise.sigma
        self.sigma = noise if noise > 0 else DEFAULT_SIGMA  # [m] the camera's, per spot coordinate
        self.item_names = tuple(data.laser_names)

    def residual(self, dk: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """(n_data,) ``e`` alone (one forward kinematics per pose, no Jacobian)."""
        return (self.data.spots - self.instrument.spots(self.data.q, dk, check=False)).ravel()

    def evaluate(self, dk: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        spots, J = self.instrument.spots_and_jacobian(self.data.q, dk)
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
        """The observation of held-out spots (no nuisance: the calibrated kinematics alone predict them)."""
        return SpotsObservation(self.rig, data)


def observe(rig: Rig, data: MeasurementSet) -> SpotsObservation:
    return SpotsObservation(rig, data)


def view(models: tuple[Model, ...], data: MeasurementSet, options: SceneOptions, fitted=None,
         simulated_seed: int | None = None) -> View:
    """The screen, the display model's beams (and module box), the measured spots as rings, each model's
    predicted spots as balls with error lines towards the measured ones, and the legend; screen frame {0}
    (:func:`calib.measurements.kinds.spot_view.view`).

    Raises:
        InputError: measurements that do not belong to a model's rig.
    """
    from calib.measurements.kinds.spot_view import view as spot_view  # the marks: only when something is drawn

    return spot_view(models, data, options, fitted, simulated_seed)


def read(path: str | Path, rig: Rig) -> MeasurementSet:
    return read_measurements(path, rig)


def sample_poses(rig: Rig, n: int, rng: np.random.Generator, dk: np.ndarray | None = None) -> np.ndarray:
    """(n, n_joints) poses whose every beam is measurable, for the nominal robot and the actual one (``dk``)
    (:func:`calib.measurements.simulation.sample_poses`)."""
    return measurable_poses(rig, n, rng, dk_true=dk)


POOL_SIZE = 2000
"""Candidate poses ``calib poses`` draws by default: drawing them costs one forward kinematics each, and a large pool
lets the design reach the screen's corners and its steep incidences."""
POOL_OPTIONS = {"limit_margin": 0.0, "screen_margin": 0.0, "robust_sigmas": 2.0}
"""The options of the candidate pool (``calib poses --limit-margin``, ``--screen-margin``, ``--robust-sigmas``) and
their defaults: :class:`calib.measurements.kinds.spot_pool.PoolOptions` (an extra joint-limit margin [rad or m], every spot this
far inside the screen [m], every beam still measurable when the spots and incidences move by this many prior
standard deviations)."""


def candidate_poses(rig: Rig, n: int, rng: np.random.Generator, *, limit_margin: float, screen_margin: float,
                    robust_sigmas: float) -> np.ndarray:
    """(n, n_joints) candidates for ``calib poses``: measurable poses of the nominal robot that stay measurable
    when its spots and incidences move by ``robust_sigmas`` first-order standard deviations of the setup's prior
    (:func:`calib.measurements.kinds.spot_pool.candidate_pool`; an optimal design likes the screen's edges, which the actual
    robot, off by its errors, loses first).

    Raises:
        InputError: margins that leave no room; SetupError: too few draws measurable with them.
    """
    from calib.measurements.kinds.spot_pool import PoolOptions, candidate_pool  # `calib poses` alone draws a pool

    return candidate_pool(rig, rng, PoolOptions(size=n, limit_margin=limit_margin, screen_margin=screen_margin,
                                                robust_sigmas=robust_sigmas))


def read_planned(path: str | Path, rig: Rig) -> MeasurementSet:
    """The poses of a pose file (``calib poses --out``: the joint columns alone) or of a measurement file (its spots
    ignored, :func:`calib.measurements.dataset.read_poses`), with the nominal robot's spots."""
    q = read_poses(path, rig)
    return MeasurementSet(rig.joint_names, rig.frame_names, q, laser_screen(rig).spots(q, check=False), Path(path))


def planned_csv(data: MeasurementSet, comments=()) -> str:
    """A pose file: ``#`` comments, the header of the joint names, one row of joint values [rad or m] per pose (the
    spots are what is to be measured; :func:`calib.measurements.dataset.write_poses`' format)."""
    return csv_text(data.joint_names, data.q, comments)


def simulate_set(rig: Rig, q: np.ndarray, dk: np.ndarray, rng: np.random.Generator, noise: bool = True
                 ) -> tuple[MeasurementSet, dict]:
    """The actual robot's spots at ``q`` (n, n_joints), plus the setup's ``[noise]`` when ``noise``.

    Returns:
        The set, and its truth: no nuisance, only ``noise`` (the CLI spelling of what was added).
    """
    spots = laser_screen(rig).spots(q, dk)
    if noise:
        spots = spots + rig.setup.noise.sample(rng, spots.shape)
    data = MeasurementSet(rig.joint_names, rig.frame_names, np.asarray(q, dtype=float), spots)
    return data, {"noise": rig.setup.noise.describe() if noise else "none"}

