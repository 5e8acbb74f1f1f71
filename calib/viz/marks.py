"""What a kind's scene is made of: the drawn model, the sizes, and the marks (plain arrays, root frame [m]).

:mod:`calib.viz.kind_marks` builds the marks of each kind; :mod:`calib.viz.kind_draw` turns them into meshcat nodes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.errors import InputError
from calib.model.rig import Rig
from calib.viz.scene import Palette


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
        all_links: Draw every link of the URDF; by default only those that move with the calibrated
            chain and the base they stand on (:func:`calib.viz.robot.drawn_links`).
    """

    point_radius: float = 0.0008
    centre_radius: float = 0.003
    frame_length: float = 0.05
    line_width: float = 0.0004
    error_scale: float | None = None
    error_length: float = 0.03
    palette: Palette = field(default_factory=Palette)
    all_links: bool = False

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


__all__ = ["KindSceneOptions", "KindModel", "Spheres", "Lines", "Triads", "Patch", "Marker", "Mark"]
