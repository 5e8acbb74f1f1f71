"""What the viewer draws for the measurement kinds with nuisance parameters, as plain arrays.

Nothing here talks to meshcat; :mod:`calib.viz.kind_draw` turns a
:class:`KindScene` into meshcat commands. Every point is in the robot's URDF
root frame [m]; the drawing places it like the robot (``inverse(root_M_screen)``).

One model is drawn: the *calibrated* one when a calibration is given (a
``results.json`` of ``calib run``, or a calibrated URDF), else the *nominal*
one. Its nuisance geometry (socket centres, tracker pose, planes) comes from
the results where they hold it, and is otherwise fitted to the shown data with
the model's kinematics fixed (:meth:`~calib.measurements.kinds.base.Observation.fit_nuisance`),
as ``calib run --test`` re-estimates the socket centres of held-out placements.

What each kind shows (:func:`kind_marks`):

* sockets: the forward-kinematics ``point_link`` position of every pose, coloured by
  placement and socket, and the socket centres (larger, translucent, same colour);
* points: the measured marker positions, mapped into the root frame by the tracker
  pose, against the predicted ones, with magnified error lines;
* poses: the measured and predicted tool frames of the current pose as triads, and
  the origins of every pose with magnified error lines;
* plane: the touch points of every pose, coloured by plane, and a patch of each plane.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.errors import InputError
from calib.measurements.kinds import observe, plane, points, poses, sockets
from calib.measurements.kinds.geometry import KindGeometry, geometry
from calib.model.rig import Rig
from calib.viz.scene import Palette, auto_error_scale

PAIRED = (0xA6CEE3, 0x1F78B4, 0xB2DF8A, 0x33A02C, 0xFB9A99, 0xE31A1C, 0xFDBF6F, 0xFF7F00, 0xCAB2D6, 0x6A3D9A,
          0xFFFF99, 0xB15928)
"""ColorBrewer's *Paired*: placement k gets pair k (light for its first socket, dark for its second)."""
AXES = (0xFF0000, 0x00A000, 0x0000FF)
"""Colours of a measured triad's x, y and z axes."""


@dataclass(frozen=True)
class KindSceneOptions:
    """Sizes [m] and colours of a kind's scene.

    Attributes:
        point_radius: Radius of a point sphere.
        centre_radius: Radius of a socket-centre sphere.
        frame_length: Length of a triad's axes.
        line_width: Radius of an error line or triad axis.
        error_scale: Error lines are this many times the error; None picks the largest of 1, 2, 5, ...
            that keeps the longest within ``error_length``.
        error_length: Longest error line with the automatic scale.
        palette: The colours of the spots scene (measured, nominal, calibrated, error, background).
    """

    point_radius: float = 0.0008
    centre_radius: float = 0.003
    frame_length: float = 0.05
    line_width: float = 0.0004
    error_scale: float | None = None
    error_length: float = 0.03
    palette: Palette = field(default_factory=Palette)

    def __post_init__(self) -> None:
        if self.error_scale is not None and not (np.isfinite(self.error_scale) and self.error_scale > 0):
            raise InputError(f"the error scale must be a positive number, not {self.error_scale}.",
                             key="--error-scale")


@dataclass(frozen=True)
class Spheres:
    """Static spheres, one node each: ``<path>/<i>`` at ``points[i]``.

    Attributes:
        path: Node path under ``calib/``.
        points: (m, 3) centres, root frame [m].
        radius: [m].
        color: ``0xRRGGBB``.
        opacity: 1 is opaque.
    """

    path: str
    points: np.ndarray
    radius: float
    color: int
    opacity: float = 1.0


@dataclass(frozen=True)
class Lines:
    """Static thin cylinders, one node each: ``<path>/<i>`` from ``a[i]`` to ``b[i]`` (root frame [m])."""

    path: str
    a: np.ndarray
    b: np.ndarray
    width: float
    color: int


@dataclass(frozen=True)
class Triads:
    """Animated frames: three axes ``<path>/x``, ``y``, ``z`` at ``placements[pose]`` (root frame).

    Attributes:
        path: Node path under ``calib/``.
        placements: (n, 4, 4) one frame per pose.
        length: Axis length [m].
        width: Axis radius [m].
        colors: Colours of the x, y and z axes.
    """

    path: str
    placements: np.ndarray
    length: float
    width: float
    colors: tuple[int, int, int]


@dataclass(frozen=True)
class Patch:
    """A static translucent rectangle: its placement (the rectangle in the local xy plane, centred) and size [m]."""

    path: str
    placement: np.ndarray
    width: float
    height: float
    color: int
    opacity: float = 0.35


@dataclass(frozen=True)
class Marker:
    """An animated sphere at ``points[pose]`` (n, 3), root frame [m]: the current pose's point."""

    path: str
    points: np.ndarray
    radius: float
    color: int


Mark = Spheres | Lines | Triads | Patch | Marker
"""A drawable item of a kind's scene."""


@dataclass(frozen=True)
class KindModel:
    """The model drawn: its rig, errors and URDF text (whose visual geometry is drawn).

    Attributes:
        name: ``"nominal"`` or ``"calibrated"``.
        rig: The rig (its parameter selection is ``dk``'s layout).
        dk: (p,) errors applied to the rig [m, rad].
        urdf: URDF text of the model's robot.
    """

    name: str
    rig: Rig
    dk: np.ndarray
    urdf: str

    def urdf_text(self) -> str:
        """URDF text of this model's robot, for its visual geometry."""
        return self.urdf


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


def kind_marks(model: KindModel, data, geo: KindGeometry,
               options: KindSceneOptions) -> tuple[tuple[Mark, ...], float, float]:
    """The marks of ``data`` for the model and geometry, the RMS residual [m] and the error scale."""
    builders = {sockets.NAME: _socket_marks, points.NAME: _point_marks, poses.NAME: _pose_marks,
                plane.NAME: _plane_marks}
    return builders[model.rig.kind](model, data, geo, options)


def _scale(errors: np.ndarray, options: KindSceneOptions) -> float:
    if options.error_scale is not None:
        return options.error_scale
    side = options.error_length / 0.15  # auto_error_scale keeps the longest line within 15 % of a side
    return auto_error_scale(errors, np.array([side, side]))


def _rms(errors: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(np.asarray(errors).reshape(-1, 3) ** 2, axis=-1))))


def _label(text: str) -> str:
    return str(text).replace("/", "_")


def _socket_marks(model, data, geo, options):
    obs = sockets.SocketObservation(model.rig, data)
    p = obs.points(model.dk)
    marks: list[Mark] = []
    errors = []
    places = data.placements
    for g, (place, sock) in enumerate(obs.groups):
        pair = places.index(place) % 6
        socks = list(dict.fromkeys(data.socket[data.placement == place].tolist()))
        color = PAIRED[2 * pair + socks.index(sock) % 2]
        at = obs.group == g
        centre = geo.centres[(place, sock)]
        errors.append(p[at] - centre)
        path = f"sockets/{_label(place)}/{_label(sock)}"
        marks.append(Spheres(f"{path}/points", p[at], options.point_radius, color))
        marks.append(Spheres(f"{path}/centre", centre[None], options.centre_radius, color, opacity=0.4))
    marks.append(Marker("sockets/current", p, 1.6 * options.point_radius, options.palette.error))
    return tuple(marks), _rms(np.concatenate(errors)), 1.0


def _point_marks(model, data, geo, options):
    obs = points.PointObservation(model.rig, data)
    offsets = np.array([geo.offsets[m] for m in data.markers])
    predicted = obs.marker_points(model.dk, offsets)  # (n, K, 3)
    M = geo.root_M_tracker
    measured = data.points @ M[:3, :3].T + M[:3, 3]
    scale = _scale(measured - predicted, options)
    pal, marks = options.palette, []
    for k, marker in enumerate(data.markers):
        m = _label(marker)
        marks.append(Spheres(f"points/measured/{m}", measured[:, k], options.point_radius, pal.measured))
        marks.append(Spheres(f"points/{model.name}/{m}", predicted[:, k], 0.7 * options.point_radius,
                             getattr(pal, model.name)))
        tips = predicted[:, k] + scale * (measured[:, k] - predicted[:, k])
        marks.append(Lines(f"points/errors/{m}", predicted[:, k], tips, options.line_width, pal.error))
    return tuple(marks), _rms(measured - predicted), scale


def _pose_marks(model, data, geo, options):
    oMl = model.rig.model.tool_placements(data.q, model.dk)[:, 0]
    predicted = oMl @ geo.link_M_tool
    measured = geo.root_M_base @ data.poses
    a, b = predicted[:, :3, 3], measured[:, :3, 3]
    scale = _scale(b - a, options)
    pal, color = options.palette, getattr(options.palette, model.name)
    marks = (Triads("poses/measured", measured, options.frame_length, options.line_width, AXES),
             Triads(f"poses/{model.name}", predicted, 0.8 * options.frame_length, 1.5 * options.line_width,
                    (color,) * 3),
             Spheres("poses/origins/measured", b, options.point_radius, pal.measured),
             Spheres(f"poses/origins/{model.name}", a, 0.7 * options.point_radius, color),
             Lines("poses/errors", a, a + scale * (b - a), options.line_width, pal.error))
    return marks, _rms(b - a), scale


def _plane_marks(model, data, geo, options):
    obs = plane.PlaneObservation(model.rig, data)
    p = obs.points(model.dk, geo.offsets["point"])
    marks: list[Mark] = []
    distances = np.empty(len(p))
    for k, label in enumerate(data.planes):
        color = PAIRED[(2 * k + 1) % len(PAIRED)]
        at = data.plane == label
        normal, d = geo.planes[label]
        distances[at] = d - p[at] @ normal
        marks.append(Spheres(f"plane/{_label(label)}/points", p[at], options.point_radius, color))
        marks.append(plane_patch(f"plane/{_label(label)}/patch", p[at], normal, d, color))
    marks.append(Marker("plane/current", p, 1.6 * options.point_radius, options.palette.error))
    return tuple(marks), float(np.sqrt(np.mean(distances**2))), 1.0


def plane_patch(path: str, pts: np.ndarray, normal: np.ndarray, d: float, color: int, margin: float = 0.2) -> Patch:
    """The rectangle of the plane ``n · p = d`` that covers the points' projections, ``margin`` wider each way."""
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    on = pts - np.outer(pts @ n - d, n)  # projections onto the plane
    cu, cv = on @ u, on @ v
    width = max(float(np.ptp(cu)), 0.02) * (1 + 2 * margin)
    height = max(float(np.ptp(cv)), 0.02) * (1 + 2 * margin)
    M = np.eye(4)
    M[:3, :3] = np.column_stack([u, v, n])
    M[:3, 3] = d * n + u * (cu.min() + cu.max()) / 2 + v * (cv.min() + cv.max()) / 2
    return Patch(path, M, width, height, color)


def summary(scene: KindScene) -> list[str]:
    """What the scene shows, as lines for a terminal."""
    what = {sockets.NAME: "RMS distance of the FK points to their socket centre",
            points.NAME: "RMS marker position error", poses.NAME: "RMS tool-frame position error",
            plane.NAME: "RMS distance of the touch points to their plane"}[scene.kind]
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
               plane.NAME: f"touch points and plane patches by plane; current pose #{pal.error:06x}"}[scene.kind]
    lines.append("colours: " + colours)
    return lines


__all__ = ["KindScene", "KindSceneOptions", "KindModel", "build_kind_scene", "kind_marks", "plane_patch", "summary",
           "Spheres", "Lines", "Triads", "Patch", "Marker"]
