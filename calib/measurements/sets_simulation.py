"""Simulated data of several measurement sets with one truth (what `calib simulate` writes for a setup of several
``[measurement.NAME]`` sets, docs/fusion.md).

One error vector over the union of the sets' parameters is drawn first; then, set by set in the setup's order,
poses valid for the set's kind and its measurements there (the kind's ``sample_poses`` and ``simulate_set``, as
:mod:`calib.measurements.kind_simulation` does for one set).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from calib.files import atomic_write_all
from calib.measurements.kinds import kind_of
from calib.measurements.simulation import make_errors
from calib.measurements.stack import RigStack, SetsData, stacked_urdf


@dataclass(frozen=True)
class SetsSimulation:
    """Simulated sets and their one truth.

    Attributes:
        data: One data set per measurement set.
        dk_true: (p,) the actual robot's errors over the union of the sets' parameters [m, rad].
        nuisance: ``{set name: its kind's truth}`` (a tracker's pose, socket centres, ...), JSON-able, each with
            ``noise``: what was added.
    """

    data: SetsData
    dk_true: np.ndarray
    nuisance: dict[str, dict]


def simulate_sets(stack: RigStack, n_poses: int, rng: np.random.Generator, *, errors: str | np.ndarray = "paper",
                  noise: bool = True) -> SetsSimulation:
    """Simulate every set of ``stack`` with one truth: errors, then each set's poses and measurements.

    Args:
        stack: The sets' rigs.
        n_poses: Poses per set.
        rng: The only source of randomness.
        errors: ``"none"``, ``"paper"``, ``"random"`` or a (p,) vector over the union
            (:func:`calib.measurements.simulation.make_errors`).
        noise: Add each set's noise from the setup.
    """
    dk = make_errors(stack, errors, rng)
    split = stack.split(dk)
    sets, truth = {}, {}
    for name, rig in stack.rigs.items():
        kind = kind_of(rig)
        q = kind.sample_poses(rig, n_poses, rng, split[name])
        sets[name], truth[name] = kind.simulate_set(rig, q, split[name], rng, noise)
    return SetsSimulation(SetsData(sets), dk, truth)


def set_file(out: str | Path, name: str) -> Path:
    """The file of set ``name`` beside ``out``: ``data.csv`` -> ``data.NAME.csv``."""
    out = Path(out)
    return out.with_name(f"{out.stem}.{name}{out.suffix}")


def truth_files(out: str | Path) -> tuple[Path, Path]:
    """The truth JSON and the true robot's URDF beside ``out``: ``data.truth.json``, ``data.truth.urdf``."""
    out = Path(out)
    return out.with_suffix(".truth.json"), out.with_suffix(".truth.urdf")


def sets_truth_json(stack: RigStack, sim: SetsSimulation, files: dict[str, str], **info) -> str:
    """The truth as JSON: the robot's errors over the union (SI units) and, per set, its kind, file and nuisance."""
    entries = [{"name": p.name, "unit": p.unit, "true": float(v)} for p, v in zip(stack.parameters, sim.dk_true)]
    rig = next(iter(stack.rigs.values()))
    sets = {name: {"kind": stack.rigs[name].kind, "file": files[name], "n_poses": len(sim.data.sets[name]),
                   "noise": truth.get("noise", "none"),
                   "nuisance": {k: v for k, v in truth.items() if k != "noise"}}
            for name, truth in sim.nuisance.items()}
    doc = {"robot": rig.robot.name, "frame": rig.base, **info, "parameters": entries, "sets": sets}
    return json.dumps(doc, indent=2) + "\n"


def write_sets_simulation(stack: RigStack, sim: SetsSimulation, out: str | Path, *, force: bool = False,
                          inputs: Iterable[str | Path] = (), **info) -> list[Path]:
    """Write ``data.NAME.csv`` per set, ``data.truth.json`` and ``data.truth.urdf`` (the true robot), all or none."""
    truth, urdf = truth_files(out)
    files = {name: set_file(out, name) for name in stack.names}
    contents = {}
    for name, path in files.items():
        comments = (f"simulated by calib: set {name} ({stack.rigs[name].kind}), {len(sim.data.sets[name])} poses, "
                    f"noise {sim.nuisance[name].get('noise', 'none')}", f"truth in {truth.name} and {urdf.name}")
        contents[path] = sim.data.sets[name].to_csv(comments)
    contents[truth] = sets_truth_json(stack, sim, {n: p.name for n, p in files.items()}, truth_urdf=urdf.name, **info)
    contents[urdf] = stacked_urdf(stack, sim.dk_true)
    return atomic_write_all(contents, force=force, inputs=inputs)


__all__ = ["SetsSimulation", "set_file", "sets_truth_json", "simulate_sets", "truth_files", "write_sets_simulation"]
