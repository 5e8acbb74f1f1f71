"""Simulated data of every measurement set of a setup with one truth: the robot's errors, each set's nuisance and the
true robot as a URDF (what `calib simulate` writes).

One error vector over the union of the sets' parameters is drawn first (:func:`make_errors`); then, set by set in
the setup's order, poses valid for the set's kind and its measurements there: the kind says which poses are valid
for it (``sample_poses``: a spot on the screen, a ball in a socket, a point on a plane) and what it measures there
(``simulate_set``). A single ``[measurement]`` is a stack of one set (:meth:`RigStack.of`): the same draws, in the
same order, as always for one set.

Files (:func:`simulation_files`): one set writes ``data.csv``; several write ``data.NAME.csv`` per set. Both write
one ``data.truth.json`` and one ``data.truth.urdf``; a setup that places the laser module (not the URDF) also gets
``data.truth.toml``, the setup with the module's true placement (:func:`truth_setup`).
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
from calib.model.rig import Rig


@dataclass(frozen=True)
class SetSimulation:
    """One set's part of a :class:`SimulatedData` (what :func:`calib.images.simulation.render_simulation` reads).

    Attributes:
        measurements: The set's data set, of its kind.
        dk_true: (p_set,) the actual robot's errors on the set's chain [m, rad].
        nuisance: The set's kind truth besides the robot, and ``noise``: what was added.
    """

    measurements: object
    dk_true: np.ndarray
    nuisance: dict

    @property
    def data(self):
        """The data set (the name a kind's data is known by elsewhere)."""
        return self.measurements


@dataclass(frozen=True)
class SimulatedData:
    """Simulated sets and their one truth.

    Attributes:
        stack: The sets' rigs.
        data: One data set per measurement set.
        dk_true: (p,) the actual robot's errors over the union of the sets' parameters [m, rad].
        nuisance: ``{set name: its kind's truth}`` (a tracker's pose, socket centres, ...), JSON-able, each with
            ``noise``: what was added, in the CLI's spelling.
    """

    stack: RigStack
    data: SetsData
    dk_true: np.ndarray
    nuisance: dict[str, dict]

    def of_set(self, name: str) -> SetSimulation:
        """The part of set ``name``: its data, its chain's true errors and its nuisance truth."""
        return SetSimulation(self.data.sets[name], self.stack.split(self.dk_true)[name], self.nuisance[name])

    @property
    def one(self) -> SetSimulation:
        """The part of the only set (a stack of one).

        Raises:
            ValueError: the stack has several sets (use :meth:`of_set`).
        """
        if len(self.stack.names) != 1:
            raise ValueError(f"{len(self.stack.names)} sets were simulated; use of_set(name)")
        return self.of_set(self.stack.names[0])


def simulate_data(stack: RigStack | Rig, n_poses: int | dict[str, int], rng: np.random.Generator, *,
                  errors: str | np.ndarray = "paper", noise: bool = True,
                  q: dict[str, np.ndarray] | None = None) -> SimulatedData:
    """Simulate every set of ``stack`` with one truth: errors, then each set's poses and measurements.

    Args:
        stack: The sets' rigs, or one rig (a stack of one, :meth:`RigStack.of`).
        n_poses: Poses per set, or ``{set name: poses}`` (ignored for a set whose poses ``q`` gives).
        rng: The only source of randomness: errors, then set by set its poses and its noise.
        errors: ``"none"``, ``"paper"``, ``"random"`` or a (p,) vector over the union
            (:func:`calib.measurements.simulation.make_errors`).
        noise: Add each set's noise from the setup (``[noise]`` for laser spots, ``measurement.sigma`` for the
            others).
        q: ``{set name: (n, n_joints) poses}`` to use instead of sampling.
    """
    if isinstance(stack, Rig):
        stack = RigStack.of(stack)
    dk = make_errors(stack, errors, rng)
    split = stack.split(dk)
    sets, truth = {}, {}
    for name, rig in stack.rigs.items():
        kind = kind_of(rig)
        count = n_poses[name] if isinstance(n_poses, dict) else n_poses
        poses = q[name] if q is not None and name in q else kind.sample_poses(rig, count, rng, split[name])
        sets[name], truth[name] = kind.simulate_set(rig, poses, split[name], rng, noise)
    return SimulatedData(stack, SetsData(sets), dk, truth)


def set_file(out: str | Path, name: str) -> Path:
    """The file of set ``name`` beside ``out``: ``data.csv`` -> ``data.NAME.csv``."""
    out = Path(out)
    return out.with_name(f"{out.stem}.{name}{out.suffix}")


def truth_files(out: str | Path) -> tuple[Path, Path]:
    """The truth JSON and the true robot's URDF beside ``out``: ``data.truth.json``, ``data.truth.urdf``."""
    out = Path(out)
    return out.with_suffix(".truth.json"), out.with_suffix(".truth.urdf")


def truth_setup_file(out: str | Path) -> Path:
    """The setup with the laser module's true placement beside ``out``: ``data.truth.toml``."""
    return Path(out).with_suffix(".truth.toml")


def truth_setup(stack: RigStack, dk: np.ndarray) -> str | None:
    """The setup's text with the true laser-module placement of the union errors ``dk`` (p,) [m, rad]
    (:func:`calib.model.urdf_writer.calibrated_setup`) when a set's setup places the module (the first such
    set's), else None: the module is no part of the URDF, so the truth URDF cannot hold its errors."""
    from calib.model.urdf_writer import calibrated_setup, module_is_in_setup

    for name, rig in stack.rigs.items():
        if rig.setup.path is not None and module_is_in_setup(rig):
            return calibrated_setup(rig, stack.split(dk)[name], simulated=True)
    return None


def simulation_files(names: tuple[str, ...], out: str | Path) -> dict[str, Path]:
    """``{set name: its measurement file}``: ``out`` itself for one set, ``data.NAME.csv`` per set for several."""
    if len(names) == 1:
        return {names[0]: Path(out)}
    return {name: set_file(out, name) for name in names}


def truth_json(sim: SimulatedData, files: dict[str, str], **info) -> str:
    """The truth as JSON: the robot's errors (one entry per parameter, SI units) and each set's kind truth.

    One set's file has its kind, poses, noise and nuisance at the top level and its parameters' symbols (the layout
    of a single ``[measurement]``); several sets' have the same per set under ``sets.NAME``, with its file.
    """
    stack = sim.stack
    rig = next(iter(stack.rigs.values()))
    if len(stack.names) == 1:
        name = stack.names[0]
        entries = [{"name": p.name, "symbol": p.symbol, "unit": p.unit, "true": float(v),
                    **({"paper_index": p.paper_index} if p.paper_index else {})}
                   for p, v in zip(rig.parameters, sim.dk_true)]
        truth = sim.nuisance[name]
        doc = {"robot": rig.robot.name, "kind": rig.kind, "frame": rig.base, "n_poses": len(sim.data.sets[name]),
               "noise": truth.get("noise", "none"), **info, "parameters": entries,
               "nuisance": {k: v for k, v in truth.items() if k != "noise"}}
        return json.dumps(doc, indent=2) + "\n"
    entries = [{"name": p.name, "unit": p.unit, "true": float(v)} for p, v in zip(stack.parameters, sim.dk_true)]
    sets = {name: {"kind": stack.rigs[name].kind, "file": files[name], "n_poses": len(sim.data.sets[name]),
                   "noise": truth.get("noise", "none"),
                   "nuisance": {k: v for k, v in truth.items() if k != "noise"}}
            for name, truth in sim.nuisance.items()}
    doc = {"robot": rig.robot.name, "frame": rig.base, **info, "parameters": entries, "sets": sets}
    return json.dumps(doc, indent=2) + "\n"


def _comments(sim: SimulatedData, name: str, truth: Path, urdf: Path) -> tuple[str, str]:
    rig, n, noise = sim.stack.rigs[name], len(sim.data.sets[name]), sim.nuisance[name].get("noise", "none")
    what = (f"robot {rig.robot.name}, measurement kind {rig.kind}" if len(sim.stack.names) == 1 else
            f"set {name} ({rig.kind})")
    return f"simulated by calib: {what}, {n} poses, noise {noise}", f"truth in {truth.name} and {urdf.name}"


def write_simulated_data(sim: SimulatedData, out: str | Path, *, force: bool = False,
                         inputs: Iterable[str | Path] = (), **info) -> list[Path]:
    """Write each set's measurement file (:func:`simulation_files`), ``data.truth.json`` and ``data.truth.urdf`` (the
    rig's URDF with the true errors edited in, and the ``tool`` frame of a chain that appends one,
    :func:`calib.measurements.stack.stacked_urdf`), and ``data.truth.toml`` when the setup places the laser module
    (:func:`truth_setup`), all or none.

    Returns:
        The files written: the sets' in the setup's order, then the truth JSON and URDF (and setup).
    """
    truth, urdf = truth_files(out)
    files = simulation_files(sim.stack.names, out)
    contents = {path: sim.data.sets[name].to_csv(_comments(sim, name, truth, urdf)) for name, path in files.items()}
    setup = truth_setup(sim.stack, sim.dk_true)
    extra = {"truth_setup": truth_setup_file(out).name} if setup is not None else {}
    contents[truth] = truth_json(sim, {n: p.name for n, p in files.items()}, truth_urdf=urdf.name, **extra, **info)
    contents[urdf] = stacked_urdf(sim.stack, sim.dk_true)
    if setup is not None:
        contents[truth_setup_file(out)] = setup
    return atomic_write_all(contents, force=force, inputs=inputs)


__all__ = ["SetSimulation", "SimulatedData", "set_file", "simulate_data", "simulation_files", "truth_files",
           "truth_json", "truth_setup", "truth_setup_file", "write_simulated_data"]
