"""Simulated data of any measurement kind, with its truth: the robot's errors, the instrument's nuisance and the
true robot as a URDF (what `calib simulate` writes).

The kind says which poses are valid for it (``sample_poses``: a spot on the screen, a ball in a socket, a point
on a plane) and what it measures there (``simulate_set``); this module draws the errors, calls them through
:func:`calib.measurements.kinds.kind_of` and writes the three files.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from calib.files import atomic_write
from calib.measurements.kinds import kind_of
from calib.measurements.simulation import make_errors
from calib.model.rig import Rig



@dataclass(frozen=True)
class KindSimulation:
    """A simulated data set of the rig's measurement kind, with its ground truth.

    Attributes:
        data: The data set of the kind (:data:`calib.measurements.kinds.KINDS`).
        dk_true: (p,) the actual robot's errors [m, rad].
        nuisance: The kind's truth besides the robot (a tracker's pose, socket centres, planes), JSON-able, and
            ``noise``: what was added, in the CLI's spelling.
    """

    data: object
    dk_true: np.ndarray
    nuisance: dict

    @property
    def measurements(self):
        """The data set (the name :func:`calib.images.simulation.render_simulation` reads)."""
        return self.data


def simulate_kind(rig: Rig, n_poses: int, rng: np.random.Generator, *, errors: str | np.ndarray = "paper",
                  noise: bool = True, q: np.ndarray | None = None) -> KindSimulation:
    """Simulate a data set of the rig's kind: errors, then poses valid for the kind (its ``sample_poses``, for the
    actual robot), then the kind's ``simulate_set`` (noise from the setup when ``noise``).

    For laser spots the draws are those of :func:`calib.measurements.simulation.simulate` (same seed, same file).

    Args:
        rig: The rig.
        n_poses: Number of poses (ignored when ``q`` is given).
        rng: The only source of randomness: errors, poses, then noise.
        errors: See :func:`calib.measurements.simulation.make_errors`.
        noise: Add the setup's noise (``[noise]`` for laser spots, ``measurement.sigma`` for the others).
        q: (n, n_joints) poses to use instead of sampling.
    """
    kind = kind_of(rig)
    dk_true = make_errors(rig, errors, rng)
    if q is None:
        q = kind.sample_poses(rig, n_poses, rng, dk_true)
    data, nuisance = kind.simulate_set(rig, q, dk_true, rng, noise)
    return KindSimulation(data, dk_true, nuisance)


def kind_truth_json(rig: Rig, sim: KindSimulation, **info) -> str:
    """The truth as JSON: the robot's errors (one entry per parameter, SI units) and the kind's nuisance truth."""
    entries = [{"name": p.name, "symbol": p.symbol, "unit": p.unit, "true": float(v),
                **({"paper_index": p.paper_index} if p.paper_index else {})}
               for p, v in zip(rig.parameters, sim.dk_true)]
    nuisance = {k: v for k, v in sim.nuisance.items() if k != "noise"}
    doc = {"robot": rig.robot.name, "kind": rig.kind, "frame": rig.base, "n_poses": len(sim.data),
           "noise": sim.nuisance.get("noise", "none"), **info, "parameters": entries, "nuisance": nuisance}
    return json.dumps(doc, indent=2) + "\n"


def write_kind_simulation(rig: Rig, sim: KindSimulation, csv_path: str | Path, truth_path: str | Path,
                          urdf_path: str | Path, *, force: bool = False, inputs: Iterable[str | Path] = (),
                          **info) -> None:
    """Write the measurement file, the truth JSON and the true robot's URDF (the rig's URDF with the true errors
    applied, :func:`calib.model.urdf_writer.calibrated_urdf`), each atomically."""
    from calib.model.urdf_writer import calibrated_urdf

    comments = (f"simulated by calib: robot {rig.robot.name}, measurement kind {rig.kind}, {len(sim.data)} poses, "
                f"noise {sim.nuisance.get('noise', 'none')}", f"truth in {Path(truth_path).name} and "
                f"{Path(urdf_path).name}")
    atomic_write(csv_path, sim.data.to_csv(comments), force=force, inputs=inputs)
    atomic_write(truth_path, kind_truth_json(rig, sim, truth_urdf=Path(urdf_path).name, **info), force=force,
                 inputs=inputs)
    atomic_write(urdf_path, calibrated_urdf(rig, sim.dk_true), force=force, inputs=inputs)
