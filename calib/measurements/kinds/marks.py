"""What a kind draws in the 3-D view, as plain data: marks (points, lines, frames, patches, rings, boxes, a legend),
the terminal summary and the camera's framing.

Each kind's ``view(models, data, options, fitted, simulated_seed)`` returns a :class:`View`; the viewer
(:mod:`calib.viz`) draws the robot and turns every mark into meshcat objects, and knows no kind. Nothing here
talks to meshcat. Every point of a view is in its *scene frame* [m]: the screen frame {0} for laser spots, the
chain's base (the URDF root) for the other kinds; :attr:`View.scene_M_root` places the robot in it.

A mark is *static* (one placement: :class:`Spheres`, :class:`Lines`, :class:`Patch`, :class:`Outline`,
:class:`Legend`) or *animated* (one placement per pose: :class:`Marker`, :class:`Segments`, :class:`Rings`,
:class:`Triads`, :class:`Box`); the viewer steps the animated ones through the poses with the robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.errors import InputError


# ---------------------------------------------------------------- colours and sizes
@dataclass(frozen=True)
class Palette:
    """Colours of the scene, ``0xRRGGBB`` (listed in docs/visualization.md).

    The calib objects are unlit (meshcat ``MeshBasicMaterial``), so a pixel shows the colour exactly; the
    screen is blended with the background at ``screen_opacity``.
    """

    background: int = 0xFFFFFF  # flat white
    screen: int = 0x2E8B57  # sea green, translucent
    screen_opacity: float = 0.35
    border: int = 0x1B4D3E  # screen outline
    beam: int = 0xFF0000  # laser red
    measured: int = 0xE6007E  # magenta
    nominal: int = 0xFF8C00  # orange
    calibrated: int = 0x00BFFF  # deep sky blue
    error: int = 0x000000  # black error lines
    module: int = 0x262626  # laser module box (setups that attach the module)

    def screen_on_background(self) -> tuple[int, int, int]:
        """(r, g, b) 0-255 of the translucent screen seen over the background."""
        a = self.screen_opacity
        return tuple(int(round(a * s + (1 - a) * b)) for s, b in zip(rgb(self.screen), rgb(self.background)))


def rgb(color: int) -> tuple[int, int, int]:
    """``0xRRGGBB`` as (r, g, b) 0-255."""
    return (color >> 16) & 0xFF, (color >> 8) & 0xFF, color & 0xFF


PAIRED = (0xA6CEE3, 0x1F78B4, 0xB2DF8A, 0x33A02C, 0xFB9A99, 0xE31A1C, 0xFDBF6F, 0xFF7F00, 0xCAB2D6, 0x6A3D9A,
          0xFFFF99, 0xB15928)
"""ColorBrewer's *Paired*: group k gets pair k (light for its first member, dark for its second)."""
AXES = (0xFF0000, 0x00A000, 0x0000FF)
"""Colours of a measured triad's x, y and z axes."""


@dataclass(frozen=True)
class SceneOptions:
    """How a scene is built and drawn: the error lines' scale, the marks' sizes, the colours.

    Attributes:
        error_scale: Error lines are this many times the error; None picks the largest of 1, 2, 5, 10, 20, ...
            that keeps the longest line within 15 % of the screen's smaller side (spots) or within
            ``error_length`` (the other kinds).
        spot_size: Outer radius of a measured-spot ring, as a fraction of the screen's larger side [-];
            predicted spots are balls of 0.45 times it.
        beam_width: Radius of a beam, as a fraction of the screen's larger side [-].
        error_width: Radius of a spot's error line, as a fraction of the screen's larger side [-].
        legend: Draw the legend (colours and error scale) beside the screen.
        point_radius: Radius of a point sphere [m].
        centre_radius: Radius of a socket-centre sphere [m].
        frame_length: Length of a triad's axes [m].
        line_width: Radius of a point's error line or of a triad's axis [m].
        error_length: Longest error line of a point with the automatic scale [m].
        palette: The colours.
        all_links: Draw every link of the URDF; by default only those that move with the calibrated chain and
            the base they stand on (:func:`calib.viz.robot.drawn_links`).
    """

    error_scale: float | None = None
    spot_size: float = 0.012
    beam_width: float = 0.0018
    error_width: float = 0.0012
    legend: bool = True
    point_radius: float = 0.0008
    centre_radius: float = 0.003
    frame_length: float = 0.05
    line_width: float = 0.0004
    error_length: float = 0.03
    palette: Palette = field(default_factory=Palette)
    all_links: bool = False

    def __post_init__(self) -> None:
        if self.error_scale is not None and not (np.isfinite(self.error_scale) and self.error_scale > 0):
            raise InputError(f"the error scale must be a positive number, not {self.error_scale}.",
                             key="--error-scale")


# ---------------------------------------------------------------- the models a view draws
@dataclass(frozen=True, eq=False)
class Model:
    """One model of the robot: ``"nominal"`` (the URDF and setup as given) or ``"calibrated"``.

    Attributes:
        name: ``"nominal"`` or ``"calibrated"`` (also the palette's colour of its predictions).
        rig: The model's rig (its parameter selection is the layout of ``dk``).
        dk: (p,) errors applied to the rig [m, rad]; zeros for the nominal model.
        urdf: URDF text of the model's robot, whose visual geometry is drawn.
    """

    name: str
    rig: object
    dk: np.ndarray
    urdf: str

    def urdf_text(self) -> str:
        """URDF text of this model's robot, for its visual geometry."""
        return self.urdf


# ---------------------------------------------------------------- marks
@dataclass(frozen=True)
class Spheres:
    """Static spheres, one node each: ``<path>/<i>`` at ``points[i]`` (m, 3) [m]."""

    path: str
    points: np.ndarray
    radius: float
    color: int
    opacity: float = 1.0


@dataclass(frozen=True)
class Lines:
    """Static thin cylinders, one node each: ``<path>/<i>`` from ``a[i]`` to ``b[i]`` (m, 3) [m]; radius ``width``."""

    path: str
    a: np.ndarray
    b: np.ndarray
    width: float
    color: int


@dataclass(frozen=True)
class Patch:
    """A static translucent rectangle: its placement (4, 4) (the rectangle in the local xy plane, centred) and
    size [m]."""

    path: str
    placement: np.ndarray
    width: float
    height: float
    color: int
    opacity: float = 0.35


@dataclass(frozen=True)
class Outline:
    """A static closed polyline through ``points`` (m, 3) [m]."""

    path: str
    points: np.ndarray
    color: int


@dataclass(frozen=True)
class Marker:
    """An animated sphere at ``points[pose]`` (n, 3) [m]: the current pose's point."""

    path: str
    points: np.ndarray
    radius: float
    color: int


@dataclass(frozen=True)
class Segments:
    """An animated thin cylinder from ``a[pose]`` to ``b[pose]`` (n, 3) [m]: a beam, a spot's error line."""

    path: str
    a: np.ndarray
    b: np.ndarray
    width: float
    color: int


@dataclass(frozen=True)
class Rings:
    """An animated flat ring (annulus in the local xy plane, seen from both sides) at ``placements[pose]``
    (n, 4, 4); radii [m]."""

    path: str
    placements: np.ndarray
    inner: float
    outer: float
    color: int


@dataclass(frozen=True)
class Triads:
    """Animated frames: three axes ``<path>/x``, ``y``, ``z`` at ``placements[pose]`` (n, 4, 4).

    Attributes:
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
class Box:
    """An animated, lit box of ``size`` (3,) [m] at ``placements[pose]`` (n, 4, 4): a laser module."""

    path: str
    placements: np.ndarray
    size: tuple[float, float, float]
    color: int


@dataclass(frozen=True)
class Legend:
    """A static picture of text beside the marks: a title, a line below it, one row per colour.

    Attributes:
        placement: (4, 4) the picture's rectangle (local xy plane, text along +x, up along +y).
        width, height: Its size [m].
        title: The first line (bold).
        subtitle: The second line.
        rows: ``(swatch, colour, text)`` per row; swatch is ``"patch"``, ``"line"``, ``"ring"`` or ``"dot"``.
        patch_opacity: Opacity of a patch swatch.
    """

    path: str
    placement: np.ndarray
    width: float
    height: float
    title: str
    subtitle: str
    rows: tuple[tuple[str, int, str], ...]
    patch_opacity: float = 0.35


Mark = Spheres | Lines | Patch | Outline | Marker | Segments | Rings | Triads | Box | Legend
"""A drawable item of a view."""


def mark_points(mark: Mark) -> np.ndarray:
    """(m, 3) the points of a mark [m], scene frame: what a camera framing the mark must see."""
    if isinstance(mark, (Spheres, Marker, Outline)):
        return np.asarray(mark.points).reshape(-1, 3)
    if isinstance(mark, (Lines, Segments)):
        return np.concatenate([np.asarray(mark.a).reshape(-1, 3), np.asarray(mark.b).reshape(-1, 3)])
    if isinstance(mark, (Triads, Rings, Box)):
        return mark.placements[:, :3, 3]
    T = mark.placement  # Patch and Legend: the rectangle's corners
    corners = np.array([[sx * mark.width / 2, sy * mark.height / 2, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    return corners @ T[:3, :3].T + T[:3, 3]


# ---------------------------------------------------------------- the view
@dataclass(frozen=True)
class Camera:
    """Where the camera looks from: along ``-back`` (3,), framing ``points`` (m, 3) [m] (scene frame), from
    ``start`` times their diagonal, at least ``min_distance`` [m] away."""

    points: np.ndarray
    back: np.ndarray
    start: float = 0.5
    min_distance: float = 0.0


@dataclass(frozen=True, eq=False)
class View:
    """What a kind draws of a data set, and what it says about it.

    Attributes:
        marks: Everything drawn besides the robot, scene frame.
        scene_M_root: (4, 4) the robot's root frame in the scene frame.
        camera: The framing.
        summary: Lines for a terminal: the data, the errors, the scale, the colours.
        rms: ``{model name: RMS of the kind's residual [m]}`` of each model the view evaluates (spots: distance
            between predicted and measured spots; sockets: distance to the socket centre; points and poses:
            position error; plane and flush: distance to the plane).
        error_scales: ``{model name: factor}``: its error lines are this many times the error.
        geometry: The kind's nuisance geometry drawn (estimated or fitted), or None.
        details: The kind's own arrays behind the marks (spots: the predicted beams and spots), or None.
    """

    marks: tuple[Mark, ...]
    scene_M_root: np.ndarray
    camera: Camera
    summary: tuple[str, ...]
    rms: dict[str, float]
    error_scales: dict[str, float]
    geometry: object = None
    details: object = None

    def mark(self, path: str) -> Mark:
        """The mark at ``path``."""
        return next(m for m in self.marks if m.path == path)


# ---------------------------------------------------------------- helpers the kinds share
def auto_error_scale(errors: np.ndarray, screen_size: np.ndarray, fraction: float = 0.15) -> float:
    """The largest of 1, 2, 5, 10, 20, ... that keeps every error line within ``fraction`` of the screen.

    Args:
        errors: (..., d) errors [m], the last axis a vector.
        screen_size: (2,) width and height of the screen (or of the area the lines must fit in) [m].
        fraction: Longest line, as a fraction of the smaller side.
    """
    longest = float(np.max(np.linalg.norm(errors, axis=-1), initial=0.0))
    if longest <= 0:
        return 1.0
    limit = fraction * float(np.min(screen_size)) / longest
    scale = 1.0
    for decade in 10.0 ** np.arange(0, 7):
        for step in (1.0, 2.0, 5.0):
            if step * decade <= limit:
                scale = step * decade
    return scale


def point_error_scale(errors: np.ndarray, options: SceneOptions) -> float:
    """The scale of 3-D error lines (..., 3) [m]: the options' own, else the largest 1-2-5 step whose longest
    line stays within ``options.error_length``."""
    if options.error_scale is not None:
        return options.error_scale
    side = options.error_length / 0.15  # auto_error_scale keeps the longest line within 15 % of a side
    return auto_error_scale(errors, np.array([side, side]))


def rms_3d(errors: np.ndarray) -> float:
    """RMS length of (..., 3) error vectors [m]."""
    return float(np.sqrt(np.mean(np.sum(np.asarray(errors).reshape(-1, 3) ** 2, axis=-1))))


def node_label(text: str) -> str:
    """A label usable as one node name (no ``/``)."""
    return str(text).replace("/", "_")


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


ROOT_CAMERA = np.array([1.2, -1.0, 0.7])
"""The view direction (towards the eye) of the kinds drawn in the robot's root frame: front right, above."""
MIN_DISTANCE = 0.15
"""Closest camera distance [m] for those kinds: meshcat's camera clips what is nearer than 1 cm."""


def root_view(kind: str, models: tuple[Model, ...], data, marks: list[Mark], rms: float, geometry, what: str,
              colours: str, scale: float | None = None, simulated_seed: int | None = None) -> View:
    """The :class:`View` of a kind drawn in the robot's root frame (no screen), framed on its marks: socket clouds
    are millimetres across, so the camera frames the measurements, not the whole arm.

    Args:
        kind: The kind's name, for the summary.
        models: The models; the last is the one drawn.
        data: The data set (``q``, ``source``).
        marks: The marks, root frame.
        rms: RMS of the kind's residual for the drawn model [m].
        geometry: The nuisance geometry drawn.
        what: What ``rms`` measures, for the summary ("RMS marker position error").
        colours: The colours, for the summary.
        scale: The error lines' scale, when the kind draws error lines.
        simulated_seed: The seed when ``data`` were simulated.
    """
    display = models[-1]
    if simulated_seed is not None:
        shown = (f"{len(data.q)} simulated poses (no measurement file): seed {simulated_seed}, the paper's errors "
                 "(10 mm / 1 deg on every parameter)")
    else:
        shown = f"{len(data.q)} poses of {data.source or 'measurements'}"
    summary = [f"{models[0].rig.robot.name}: {shown} ({kind})",
               f"{display.name} model: {what} {1e3 * rms:.3f} mm"]
    if scale is not None:
        summary.append(f"error lines are drawn {scale:g} times the error")
    summary.append("colours: " + colours)
    pts = np.concatenate([mark_points(m) for m in marks])
    return View(tuple(marks), np.eye(4), Camera(pts, ROOT_CAMERA, start=3.0, min_distance=MIN_DISTANCE),
                tuple(summary), {display.name: rms}, {display.name: 1.0 if scale is None else scale}, geometry)


__all__ = ["Palette", "rgb", "PAIRED", "AXES", "SceneOptions", "Model", "Spheres", "Lines", "Patch", "Outline",
           "Marker", "Segments", "Rings", "Triads", "Box", "Legend", "Mark", "mark_points", "Camera", "View",
           "auto_error_scale", "point_error_scale", "rms_3d", "node_label", "plane_patch", "root_view"]
