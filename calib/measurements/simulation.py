"""Pose sampling and simulated measurements.

Poses are drawn uniformly within the joint ranges and kept only when every
beam is measurable, for the nominal robot and (in simulation) for the actual
one. Random joint values alone give beams that miss or graze the screen.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from calib.errors import SetupError
from calib.files import atomic_write
from calib.measurements.dataset import MeasurementSet, write_measurements
from calib.model.noise import NoiseModel
from calib.model.rig import Rig

ERROR_CHOICES = ("none", "paper", "random")


def sample_poses(rig: Rig, n: int, rng: np.random.Generator, *, dk_true: np.ndarray | None = None,
                 max_draws: int | None = None) -> np.ndarray:
    """Draw ``n`` measurable poses.

    Args:
        rig: The rig.
        n: Number of poses.
        rng: The only source of randomness.
        dk_true: Errors of the actual robot; poses must be measurable for it too.
        max_draws: Give up after this many candidates (default ``max(20000, 2000 n)``).

    Returns:
        (n, n_joints) joint values [rad or m], in the order drawn.

    Raises:
        SetupError: too few candidates are measurable: the screen, its bounds or
            the joint ranges do not fit together.
    """
    from calib.measurements.kinds.laser_screen import laser_screen  # here: the kinds' package imports this module

    instrument, ranges = laser_screen(rig), rig.sampling_ranges
    max_draws = max(20000, 2000 * n) if max_draws is None else max_draws
    kept: list[np.ndarray] = []
    count, drawn = 0, 0
    batch = max(64, 4 * n)
    while count < n and drawn < max_draws:
        q = rng.uniform(ranges[:, 0], ranges[:, 1], size=(batch, len(ranges)))
        drawn += batch
        ok = instrument.measurable(q)
        if dk_true is not None and np.any(ok):
            ok[ok] = instrument.measurable(q[ok], dk_true)
        kept.append(q[ok])
        count += int(ok.sum())
        batch = min(4096, max(64, int(2 * (n - count) * drawn / max(count, 1))))
    if count < n:
        raise SetupError(f"only {count} of {drawn} random poses put every beam on the screen; {n} were asked for.",
                         path=rig.setup.path, key="screen",
                         hint="Check the screen placement and size, the incidence limit and the joint ranges "
                              "(`calib show` displays the rig).")
    return np.concatenate(kept)[:n]


def make_errors(rig: Rig, errors: str | np.ndarray, rng: np.random.Generator | None = None,
                length: float = 0.010, angle: float = np.deg2rad(1.0)) -> np.ndarray:
    """The true error vector of a simulation.

    Args:
        rig: The rig (its parameter selection sets the layout).
        errors: ``"none"``, ``"paper"`` (every length +10 mm, every angle +1 deg,
            Section V), ``"random"`` (uniform in ``[-length, length]`` and
            ``[-angle, angle]``), or an explicit (p,) vector [m, rad].
        rng: Needed for ``"random"``.
    """
    p = len(rig.parameters)
    if isinstance(errors, str):
        if errors == "none":
            return np.zeros(p)
        if errors == "paper":
            return rig.parameters.paper_errors()
        if errors == "random":
            if rng is None:
                raise ValueError("random errors need a random generator")
            return rng.uniform(-1.0, 1.0, p) * rig.parameters.scale(length, angle)
        raise ValueError(f"errors must be one of {ERROR_CHOICES}, not {errors!r}")
    dk = np.asarray(errors, dtype=float)
    if dk.shape != (p,):
        raise ValueError(f"errors must have shape ({p},), not {dk.shape}")
    return dk


@dataclass(frozen=True)
class Simulation:
    """A simulated data set with its ground truth.

    Attributes:
        measurements: Joint values and noisy spots.
        dk_true: (p,) the actual robot's errors [m, rad].
        true_spots: (n, L, 2) noise-free spots of the actual robot [m].
        noise: The noise that was added.
    """

    measurements: MeasurementSet
    dk_true: np.ndarray
    true_spots: np.ndarray
    noise: NoiseModel


def simulate(rig: Rig, n_poses: int, rng: np.random.Generator, *, errors: str | np.ndarray = "paper",
             noise: NoiseModel | None = None, q: np.ndarray | None = None) -> Simulation:
    """Simulate measurements of the actual robot.

    Args:
        rig: The rig.
        n_poses: Number of poses (ignored when ``q`` is given).
        rng: The only source of randomness: errors, poses, then noise.
        errors: See :func:`make_errors`.
        noise: Camera noise; default: the setup's.
        q: (n, n_joints) poses to use instead of sampling.
    """
    from calib.measurements.kinds.laser_screen import laser_screen  # here: the kinds' package imports this module

    noise = rig.setup.noise if noise is None else noise
    dk_true = make_errors(rig, errors, rng)
    if q is None:
        q = sample_poses(rig, n_poses, rng, dk_true=dk_true)
    true_spots = laser_screen(rig).spots(q, dk_true)
    spots = true_spots + noise.sample(rng, true_spots.shape)
    data = MeasurementSet(rig.joint_names, rig.frame_names, np.asarray(q, dtype=float), spots)
    return Simulation(data, dk_true, true_spots, noise)


def truth_json(rig: Rig, sim: Simulation, **info) -> str:
    """The true errors as JSON: one entry per parameter, SI units (m, rad)."""
    entries = [{"name": p.name, "symbol": p.symbol, "unit": p.unit, "true": float(v),
                **({"paper_index": p.paper_index} if p.paper_index else {})}
               for p, v in zip(rig.parameters, sim.dk_true)]
    doc = {"robot": rig.robot.name, "n_poses": len(sim.measurements), "noise": sim.noise.describe(), **info,
           "parameters": entries}
    return json.dumps(doc, indent=2) + "\n"


def write_simulation(rig: Rig, sim: Simulation, csv_path: str | Path, truth_path: str | Path, *, force: bool = False,
                     inputs: Iterable[str | Path] = (), **info) -> None:
    """Write the measurement file and its truth JSON, both atomically."""
    comments = [f"simulated by calib: robot {rig.robot.name}, {len(sim.measurements)} poses, noise "
                f"{sim.noise.describe()}", "joint values [rad or m]; spots (y, z) [m] in the screen frame"]
    write_measurements(csv_path, sim.measurements, comments=comments, force=force, inputs=inputs)
    atomic_write(truth_path, truth_json(rig, sim, **info), force=force, inputs=inputs)

