"""What the viewer draws for the measurement kinds with nuisance parameters, as plain arrays.

Nothing here talks to meshcat; :mod:`calib.viz.kind_draw` turns a
:class:`KindScene` into meshcat commands. Every point is in the robot's URDF
root frame [m], which is the scene frame: these setups have no screen.

One model is drawn: the *calibrated* one when a calibration is given (a
``results.json`` of ``calib run``, or a calibrated URDF), else the *nominal*
one. Its nuisance geometry (socket centres, tracker pose, planes) comes from
the results where they hold it, and is otherwise fitted to the shown data with
the model's kinematics fixed (:meth:`~calib.measurements.kinds.base.Observation.fit_nuisance`),
as ``calib run --test`` re-estimates the socket centres of held-out placements.

What each kind shows is :mod:`calib.viz.kind_marks`'s.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.errors import InputError
from calib.measurements.kinds import flush, observe, plane, points, poses, sockets
from calib.measurements.kinds.geometry import KindGeometry, geometry
from calib.model.rig import Rig
from calib.viz.kind_marks import kind_marks
from calib.viz.marks import KindModel, KindSceneOptions, Mark


@dataclass(frozen=True, eq=False)
class KindScene:
    """Everything the viewer draws for a kind with nuisance parameters.

    Attributes:
        kind: The measurement kind.
        q: (n, n_joints) joint values of the poses.
        model: The model drawn (robot and predictions).
        nominal_rig: The rig as loaded (its URDF's folder holds the meshes).
        geometry: The nuisance geometry drawn (estimated or fitted).
        marks: What is drawn besides the robot.
        rms: RMS of the kind's residual per pose [m] (sockets: distance to the socket centre; points and poses:
            position error; plane: distance to the plane).
        error_scale: Error lines are this many times the error (1 when the kind draws none).
        source: Where the measurements came from, for captions.
        options: The options.
    """

    kind: str
    q: np.ndarray
    model: KindModel
    nominal_rig: Rig
    geometry: KindGeometry
    marks: tuple[Mark, ...]
    rms: float
    error_scale: float
    source: str
    options: KindSceneOptions

    @property
    def n_poses(self) -> int:
        return len(self.q)

    @property
    def display(self) -> KindModel:
        """The model whose robot is drawn."""
        return self.model

    def mark(self, path: str) -> Mark:
        """The mark at ``path``."""
        return next(m for m in self.marks if m.path == path)


def build_kind_scene(rig: Rig, data, dk: np.ndarray | None = None, *, calibrated: Rig | None = None,
                     calibrated_urdf: str | None = None, geometry_given: KindGeometry | None = None,
                     options: KindSceneOptions | None = None) -> KindScene:
    """The scene of a data set of a kind with nuisance parameters.

    Args:
        rig: The rig (with a results file's parameter selection when ``dk`` is given).
        data: The data set (:func:`calib.measurements.kinds.read_data`).
        dk: (p,) calibrated errors in ``rig.parameters`` order [m, rad].
        calibrated: A rig of the calibrated robot (from a calibrated URDF), instead of ``dk``.
        calibrated_urdf: With ``dk``: the calibrated URDF text, whose visual geometry is drawn.
        geometry_given: Estimated nuisance geometry (``results.json``'s ``geometry``); what it lacks is fitted.
        options: Sizes and colours.

    Raises:
        InputError: both ``dk`` and ``calibrated``, ``dk`` without ``calibrated_urdf``, laser spots (use
            :func:`calib.viz.scene.build_scene`), or results of another kind.
    """
    options = options or KindSceneOptions()
    if rig.kind == "spots":
        raise InputError("laser spots are drawn by calib.viz.scene.build_scene.")
    if dk is not None and calibrated is not None:
        raise InputError("give the calibration either as dk (results) or as a calibrated robot, not both.")
    if dk is not None and calibrated_urdf is None:
        raise InputError("a calibration given as dk needs its URDF text, for the robot's visual geometry.",
                         hint="Pass calibrated_urdf=calib.calibrated_urdf(rig, dk).")
    if geometry_given is not None and geometry_given.kind != rig.kind:
        raise InputError(f"the results are of kind '{geometry_given.kind}', the setup of kind '{rig.kind}'.",
                         key="geometry")
    if dk is not None:
        model = KindModel("calibrated", rig, np.asarray(dk, dtype=float), calibrated_urdf)
    elif calibrated is not None:
        model = KindModel("calibrated", calibrated, np.zeros(len(calibrated.parameters)),
                          Path(calibrated.robot.path).read_text(encoding="utf-8"))
    else:
        model = KindModel("nominal", rig, np.zeros(len(rig.parameters)),
                          Path(rig.robot.path).read_text(encoding="utf-8"))
    observation = observe(model.rig, data)
    geo = geometry(observation, observation.fit_nuisance(model.dk))
    if geometry_given is not None:
        geo = geo.updated(geometry_given)
    marks, rms, scale = kind_marks(model, data, geo, options)
    source = str(data.source or "measurements")
    return KindScene(rig.kind, np.asarray(data.q, dtype=float), model, rig, geo, marks, rms, scale, source, options)


def summary(scene: KindScene) -> list[str]:
    """What the scene shows, as lines for a terminal."""
    what = {sockets.NAME: "RMS distance of the FK points to their socket centre",
            points.NAME: "RMS marker position error", poses.NAME: "RMS tool-frame position error",
            plane.NAME: "RMS distance of the touch points to their plane",
            flush.NAME: "RMS height of the contact frames above their plane"}[scene.kind]
    lines = [f"{scene.nominal_rig.robot.name}: {scene.n_poses} poses of {scene.source} ({scene.kind})",
             f"{scene.model.name} model: {what} {1e3 * scene.rms:.3f} mm"]
    if scene.kind in (points.NAME, poses.NAME):
        lines.append(f"error lines are drawn {scene.error_scale:g} times the error")
    pal = scene.options.palette
    colours = {sockets.NAME: "FK points and socket centres by placement and socket (ColorBrewer Paired); "
                             f"current pose #{pal.error:06x}",
               points.NAME: f"measured #{pal.measured:06x}, {scene.model.name} "
                            f"#{getattr(pal, scene.model.name):06x}, error lines #{pal.error:06x}",
               poses.NAME: f"measured triads x/y/z #ff0000/#00a000/#0000ff, {scene.model.name} triads "
                           f"#{getattr(pal, scene.model.name):06x}, error lines #{pal.error:06x}",
               plane.NAME: f"touch points and plane patches by plane; current pose #{pal.error:06x}",
               flush.NAME: f"contact frames x/y/z #ff0000/#00a000/#0000ff, their origins and plane patches by "
                           f"plane; current pose #{pal.error:06x}"}[scene.kind]
    lines.append("colours: " + colours)
    return lines


__all__ = ["KindScene", "KindSceneOptions", "KindModel", "build_kind_scene", "summary"]
