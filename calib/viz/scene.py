"""What the viewer draws, for a data set of any kind: the robot and the kind's marks, as plain data.

Nothing here talks to meshcat; :mod:`calib.viz.draw` turns a :class:`Scene` into meshcat commands. The kind
says what it draws (:func:`calib.measurements.kinds.view`: points, lines, frames, patches, rings, a legend, in its
scene frame); this module only chooses the models.

The caller passes what it has: the measurements (measured or simulated: the viewer neither simulates nor writes
URDFs) and, for a calibration given as ``dk``, the calibrated URDF text, whose visual geometry is drawn.

Two models can be known: the *nominal* one (the URDF and setup as given) and, when a calibration is given, the
*calibrated* one. The robot is drawn with the last of them (the best knowledge of the real arm); laser spots show
both models' predictions, the other kinds the drawn model's.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from calib.errors import InputError
from calib.measurements import kinds
from calib.measurements.kinds.geometry import KindGeometry
from calib.measurements.kinds.marks import (Box, Camera, Mark, Marker, Model, Palette, Rings, SceneOptions, Segments,
                                            Triads, View, auto_error_scale, rgb)
from calib.measurements.stack import RigStack, SetsData
from calib.model.rig import Rig


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything the viewer draws.

    Attributes:
        kind: The measurement kind of the data.
        q: (n, n_joints) joint values of the poses [rad or m].
        models: The nominal model, then the calibrated one when known.
        nominal_rig: The rig as loaded (its URDF's folder holds the meshes).
        view: What the kind draws and says (:class:`~calib.measurements.kinds.marks.View`).
        source: Where the measurements came from, for captions (``"simulated"`` when simulated).
        options: The options the scene was built with.
        seed: The simulation's seed when the measurements were simulated, else None.
    """

    kind: str
    q: np.ndarray
    models: tuple[Model, ...]
    nominal_rig: Rig
    view: View
    source: str
    options: SceneOptions
    seed: int | None = None

    @property
    def n_poses(self) -> int:
        return len(self.q)

    @property
    def nominal(self) -> Model:
        return self.models[0]

    @property
    def calibrated(self) -> Model | None:
        return self.models[1] if len(self.models) > 1 else None

    @property
    def display(self) -> Model:
        """The model whose robot is drawn: calibrated if known, else nominal."""
        return self.models[-1]

    @property
    def model(self) -> Model:
        """The drawn model (as :attr:`display`)."""
        return self.display

    @property
    def simulated(self) -> bool:
        return self.seed is not None

    @property
    def marks(self) -> tuple[Mark, ...]:
        return self.view.marks

    def mark(self, path: str) -> Mark:
        """The mark at ``path``."""
        return self.view.mark(path)

    @property
    def rms(self) -> float:
        """RMS of the kind's residual for the drawn model [m]."""
        return self.view.rms[self.display.name]

    @property
    def error_scale(self) -> float:
        """The drawn model's error lines are this many times the error."""
        return self.view.error_scales[self.display.name]

    @property
    def geometry(self) -> KindGeometry | None:
        """The nuisance geometry drawn (estimated or fitted), or None for a kind without one."""
        return self.view.geometry


def build_scene(rig: Rig | RigStack, measurements, dk: np.ndarray | None = None, *, calibrated: Rig | None = None,
                calibrated_urdf: str | None = None, geometry_given: KindGeometry | dict | None = None,
                options: SceneOptions | None = None, simulated_seed: int | None = None) -> Scene:
    """The scene of a data set of any kind, or of several measurement sets: the robot and what each kind draws of
    its data.

    Args:
        rig: The nominal rig (with a results file's parameter selection when ``dk`` is given), or the rigs of
            several sets (a :class:`~calib.measurements.stack.RigStack`).
        measurements: The poses and their measurements (a data set of any kind: spots, sockets, ...), or one per
            set (:class:`~calib.measurements.stack.SetsData`, see :func:`stack_scene`; one set: its own scene).
        dk: (p,) calibrated errors in ``rig.parameters`` order [m, rad].
        calibrated: A rig of the calibrated robot (from a calibrated URDF), instead of ``dk``.
        calibrated_urdf: With ``dk``: the calibrated URDF text (:func:`calib.model.urdf_writer.calibrated_urdf`),
            whose visual geometry is drawn.
        geometry_given: Estimated nuisance geometry (``results.json``'s ``geometry``; several sets:
            ``{set name: geometry}``); what it lacks is fitted.
        options: Scene options.
        simulated_seed: The seed, when ``measurements`` were simulated (the paper's errors and the setup's
            noise); captions say so.

    Raises:
        InputError: both ``dk`` and ``calibrated`` are given, ``dk`` without ``calibrated_urdf``, measurements
            that do not belong to the rig, or results of another kind.
    """
    options = options or SceneOptions()
    if isinstance(measurements, SetsData) and len(measurements.sets) == 1:  # a stack of one: the set's own scene
        (name, data), = measurements.sets.items()
        return build_scene(rig.rigs[name], data, None if dk is None else rig.split(dk)[name], calibrated=calibrated,
                           calibrated_urdf=calibrated_urdf, geometry_given=(geometry_given or {}).get(name),
                           options=options, simulated_seed=simulated_seed)
    if isinstance(measurements, SetsData):
        if calibrated is not None:
            raise InputError("a calibrated robot (one rig) is drawn with one measurement set, not several.")
        return stack_scene(rig, measurements, dk, calibrated_urdf=calibrated_urdf, geometry_given=geometry_given,
                           options=options, simulated_seed=simulated_seed)
    if dk is not None and calibrated is not None:
        raise InputError("give the calibration either as dk (results) or as a calibrated robot, not both.")
    if dk is not None and calibrated_urdf is None:
        raise InputError("a calibration given as dk needs its URDF text, for the robot's visual geometry.",
                         hint="Pass calibrated_urdf=calib.calibrated_urdf(rig, dk), or calibrated=<the calibrated "
                              "URDF's rig> instead of dk.")
    models = [Model("nominal", rig, np.zeros(len(rig.parameters)), _urdf_text(rig))]
    if dk is not None:
        models.append(Model("calibrated", rig, np.asarray(dk, dtype=float), calibrated_urdf))
    elif calibrated is not None:
        models.append(Model("calibrated", calibrated, np.zeros(len(calibrated.parameters)), _urdf_text(calibrated)))
    view = kinds.view(tuple(models), measurements, options, geometry_given, simulated_seed)
    source = "simulated" if simulated_seed is not None else str(measurements.source or "measurements")
    return Scene(kinds.module_of(measurements).NAME, np.asarray(measurements.q, dtype=float), tuple(models), rig,
                 view, source, options, simulated_seed)


def stack_scene(stack: RigStack, data: SetsData, dk: np.ndarray | None = None, *, calibrated_urdf: str | None = None,
                geometry_given: dict | None = None, options: SceneOptions | None = None,
                simulated_seed: int | None = None) -> Scene:
    """The scene of several measurement sets: each set's scene (:func:`build_scene` on its rig, its part of
    ``dk``), merged into the first set's scene frame.

    The animation steps through every set's poses, one set after the other; a set's moving marks show at its
    own poses only. Each set's marks go under ``<set name>/``. The robot is drawn with the first set's chain,
    each set's joint values taken by joint name (a joint the first set lacks is left out of the drawing).

    Args:
        stack: The sets' rigs.
        data: One data set per set.
        dk: (p,) calibrated errors in ``stack.parameters`` order [m, rad], or None.
        calibrated_urdf: With ``dk``: the calibrated URDF text of every set's chain.
        geometry_given: ``{set name: estimated geometry}``.
        options: Scene options.
        simulated_seed: The seed, when ``data`` were simulated.
    """
    geometry_given = geometry_given or {}
    split = None if dk is None else stack.split(dk)
    scenes = {name: build_scene(stack.rigs[name], data.sets[name], None if split is None else split[name],
                                calibrated_urdf=calibrated_urdf, geometry_given=geometry_given.get(name),
                                options=options, simulated_seed=simulated_seed) for name in stack.names}
    return merged_scene(scenes)


def merged_scene(scenes: dict[str, Scene]) -> Scene:
    """One scene of several sets' scenes (:func:`stack_scene`): marks under ``<set name>/``, in the first scene's
    frame; the poses one set after the other, each set's moving marks hidden at the others' poses (NaN, which
    :mod:`calib.viz.draw` hides); the first scene's robot and models."""
    first = next(iter(scenes.values()))
    frame = first.view.scene_M_root
    joints = list(first.display.rig.joint_names)
    n = sum(s.n_poses for s in scenes.values())
    q = np.zeros((n, len(joints)))
    marks, points, summary, start = [], [], [], 0
    for name, s in scenes.items():
        rows = slice(start, start + s.n_poses)
        own = list(s.display.rig.joint_names)
        for j, joint in enumerate(own):
            if joint in joints:
                q[rows, joints.index(joint)] = s.q[:, j]
        M = frame @ np.linalg.inv(s.view.scene_M_root)
        marks += [_moved(replace(m, path=f"{name}/{m.path}"), M, rows, n) for m in s.view.marks]
        points.append(_points(s.view.camera.points, M))
        summary += [f"{name}: {line}" for line in s.view.summary]
        start += s.n_poses
    camera = Camera(np.concatenate(points), first.view.camera.back, first.view.camera.start,
                    max(s.view.camera.min_distance for s in scenes.values()))
    view = View(tuple(marks), frame, camera, tuple(summary), first.view.rms, first.view.error_scales,
                {name: s.view.geometry for name, s in scenes.items()},
                {name: s.view.details for name, s in scenes.items()})
    kinds_ = " + ".join(dict.fromkeys(s.kind for s in scenes.values()))
    return Scene(kinds_, q, first.models, first.nominal_rig, view, ", ".join(s.source for s in scenes.values()),
                 first.options, first.seed)


ANIMATED = (Marker, Segments, Rings, Triads, Box)
"""Marks with one placement per pose."""


def _points(p: np.ndarray, M: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    return p @ M[:3, :3].T + M[:3, 3]


def _moved(mark: Mark, M: np.ndarray, rows: slice, n: int) -> Mark:
    """``mark`` in the frame ``M`` takes its points to; an animated mark spread over ``n`` poses, its own at
    ``rows`` and NaN (hidden) elsewhere."""
    changes = {}
    for f in fields(mark):
        value = getattr(mark, f.name)
        if f.name in ("points", "a", "b"):
            value = _points(value, M)
        elif f.name in ("placements", "placement"):
            value = M @ np.asarray(value, dtype=float)
        else:
            continue
        if isinstance(mark, ANIMATED):
            padded = np.full((n, *value.shape[1:]), np.nan)
            padded[rows] = value
            value = padded
        changes[f.name] = value
    return replace(mark, **changes)


def _urdf_text(rig: Rig) -> str:
    return Path(rig.robot.path).read_text(encoding="utf-8")


__all__ = ["Scene", "SceneOptions", "Palette", "Model", "build_scene", "stack_scene", "merged_scene",
           "auto_error_scale", "rgb"]
