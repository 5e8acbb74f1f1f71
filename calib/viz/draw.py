"""Meshcat drawing of a :class:`~calib.viz.scene.Scene`, for every measurement kind.

The robot comes from its URDF's visual geometry through Pinocchio's ``MeshcatVisualizer``; each mark of the
kind's view (:mod:`calib.measurements.kinds.marks`) becomes unlit meshcat objects under ``/meshcat/calib``.
Every moving node gets one key frame per pose in a meshcat animation with discrete steps, one pose per second:
the animation time [s] is the pose index.

Everything is placed in the view's scene frame (the screen frame {0} for laser spots, the robot's root for the
other kinds): the robot's URDF root by the view's ``scene_M_root``. The node ``/meshcat`` holding it all is
shifted so that the camera's orbit centre (meshcat's world origin) is the middle of the scene.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from calib.measurements.kinds.marks import (Box, Legend, Lines, Mark, Marker, Outline, Patch, Rings, Segments,
                                            Spheres, Triads, rgb)
from calib.viz.legend import legend_png
from calib.viz.meshcat_package import geometry as mg
from calib.viz.meshcat_package import meshcat
from calib.viz.robot import RobotView
from calib.viz.scene import Scene

ROOT = "calib"
FPS = 1
"""Poses per second of animation time: the time scrubber reads the pose index."""
_DISCRETE = 2300  # THREE.InterpolateDiscrete: step from pose to pose, no blending
_FRONT, _DOUBLE = 0, 2  # THREE.FrontSide, THREE.DoubleSide


def draw(vis: meshcat.Visualizer, scene: Scene) -> dict[str, np.ndarray]:
    """Draw the scene at its first pose and animate it through every pose.

    Args:
        vis: A meshcat visualizer (live, or on a :class:`~calib.viz.server.SceneRecorder`).
        scene: What to draw.

    Returns:
        ``{node path: (n, 4, 4) placement per pose}`` of every moving node.
    """
    robot = RobotView(scene.display, search=(scene.nominal_rig.robot.path,), all_links=scene.options.all_links,
                      scene_M_root=scene.view.scene_M_root)
    robot.load(vis)
    tracks = robot.placements(scene.q)
    for path, geometry, material, placements in mark_nodes(scene.marks):
        if material is None:
            vis[path].set_object(geometry)
        else:
            vis[path].set_object(geometry, material)
        if placements is None:
            continue  # drawn where its points are: no transform
        placements = hidden_where_unknown(placements)
        if len(placements) == 1:
            vis[path].set_transform(placements[0])
        else:
            tracks[path] = placements
    for path, placements in tracks.items():
        vis[path].set_transform(placements[0])
    if scene.n_poses > 1:
        vis.window.send(PoseAnimation({vis[p].path.lower(): T for p, T in tracks.items()}))
    set_view(vis, scene.options.palette.background, *camera(scene))
    return tracks


# ---------------------------------------------------------------- calib objects
def basic(color: int, **kw) -> mg.MeshBasicMaterial:
    """An unlit material: every pixel shows ``color`` (``0xRRGGBB``) exactly."""
    return mg.MeshBasicMaterial(color=color, reflectivity=0.0, **kw)


class PlaneGeometry(mg.Geometry):
    """three.js ``PlaneGeometry``: a ``width`` x ``height`` [m] rectangle in its xy plane, facing +z."""

    def __init__(self, width: float, height: float) -> None:
        super().__init__()
        self.width, self.height = float(width), float(height)

    def lower(self, object_data) -> dict:
        return {"uuid": self.uuid, "type": "PlaneGeometry", "width": self.width, "height": self.height,
                "widthSegments": 1, "heightSegments": 1}


class _Ring(mg.Geometry):
    """three.js ``RingGeometry``: a flat annulus [m] in its xy plane, facing +z."""

    def __init__(self, inner: float, outer: float) -> None:
        super().__init__()
        self.inner, self.outer = float(inner), float(outer)

    def lower(self, object_data) -> dict:
        return {"uuid": self.uuid, "type": "RingGeometry", "innerRadius": self.inner, "outerRadius": self.outer,
                "thetaSegments": 40, "phiSegments": 1}


Node = tuple[str, mg.Geometry | mg.Object, mg.Material | None, np.ndarray | None]
"""A calib object: its path under ``/meshcat``, geometry (or a whole object, with no material), material and
(1 or n, 4, 4) placements: one is static, n move with the poses, None leaves it where its points are."""


def mark_nodes(marks: tuple[Mark, ...]) -> list[Node]:
    """Every mark as meshcat nodes, in the scene frame."""
    nodes: list[Node] = []
    for mark in marks:
        nodes += _nodes(mark, f"{ROOT}/{mark.path}")
    return nodes


def _nodes(mark: Mark, path: str) -> list[Node]:
    if isinstance(mark, Spheres):
        ball = mg.Sphere(mark.radius)
        material = basic(mark.color, transparent=mark.opacity < 1, opacity=mark.opacity)
        T = translations(mark.points)
        return [(f"{path}/{i}", ball, material, T[i:i + 1]) for i in range(len(T))]
    if isinstance(mark, Lines):
        cylinder, T = mg.Cylinder(1.0, mark.width), segments(mark.a, mark.b)
        return [(f"{path}/{i}", cylinder, basic(mark.color), T[i:i + 1]) for i in range(len(T))]
    if isinstance(mark, Patch):
        material = basic(mark.color, side=_DOUBLE, transparent=True, opacity=mark.opacity, depthWrite=False)
        return [(path, PlaneGeometry(mark.width, mark.height), material, mark.placement[None])]
    if isinstance(mark, Outline):
        loop = mg.LineLoop(mg.PointsGeometry(np.asarray(mark.points, dtype=np.float32).T),
                           mg.LineBasicMaterial(color=mark.color))
        return [(path, loop, None, None)]
    if isinstance(mark, Marker):
        return [(path, mg.Sphere(mark.radius), basic(mark.color), translations(mark.points))]
    if isinstance(mark, Segments):
        return [(path, mg.Cylinder(1.0, mark.width), basic(mark.color), segments(mark.a, mark.b))]
    if isinstance(mark, Rings):
        return [(path, _Ring(mark.inner, mark.outer), basic(mark.color, side=_DOUBLE), mark.placements)]
    if isinstance(mark, Triads):
        cylinder, origin = mg.Cylinder(1.0, mark.width), mark.placements[:, :3, 3]
        return [(f"{path}/{name}", cylinder, basic(mark.colors[axis]),
                 segments(origin, origin + mark.length * mark.placements[:, :3, axis]))
                for axis, name in enumerate("xyz")]
    if isinstance(mark, Box):
        return [(path, mg.Box(list(mark.size)), mg.MeshPhongMaterial(color=mark.color), mark.placements)]
    if isinstance(mark, Legend):
        texture = mg.ImageTexture(mg.PngImage(legend_png(mark)))
        material = mg.MeshBasicMaterial(color=0xFFFFFF, map=texture, side=_FRONT)
        return [(path, PlaneGeometry(mark.width, mark.height), material, mark.placement[None])]
    raise TypeError(f"no drawing for a {type(mark).__name__}")


HIDDEN = np.diag([1e-9, 1e-9, 1e-9, 1.0])
"""The placement of a node at a pose where its mark is not shown: shrunk to nothing at the origin."""


def hidden_where_unknown(placements: np.ndarray) -> np.ndarray:
    """(n, 4, 4) placements, those with a NaN (a mark not shown at that pose: another set's pose of a scene of
    several measurement sets, :func:`calib.viz.scene.merged_scene`) replaced by :data:`HIDDEN`."""
    T = np.asarray(placements, dtype=float)
    bad = ~np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
    if not bad.any():
        return T
    T = T.copy()
    T[bad] = HIDDEN
    return T


def translations(points: np.ndarray) -> np.ndarray:
    """(n, 4, 4) pure translations to (n, 3) points."""
    T = np.tile(np.eye(4), (len(points), 1, 1))
    T[:, :3, 3] = points
    return T


def segments(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, 4, 4) placements of meshcat's unit cylinder (height 1 along its y axis) from a to b.

    Args:
        a, b: (n, 3) end points [m].

    Returns:
        Rotation taking y to ``b - a``, scaled by the length along y, at the midpoint.
    """
    with np.errstate(invalid="ignore"):  # NaN ends (a mark hidden at that pose) give NaN placements
        return _segments(np.asarray(a, dtype=float), np.asarray(b, dtype=float))


def _segments(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    length = np.maximum(np.linalg.norm(d, axis=-1), 1e-9)
    u = np.where(length[:, None] > 1e-9, d / length[:, None], [[0.0, 1.0, 0.0]])  # a zero-length segment: any axis
    helper = np.where(np.abs(u[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    w = np.cross(u, helper)
    w /= np.linalg.norm(w, axis=-1, keepdims=True)
    T = np.tile(np.eye(4), (len(a), 1, 1))
    T[:, :3, 0] = w
    T[:, :3, 1] = u * length[:, None]
    T[:, :3, 2] = np.cross(w, u)
    T[:, :3, 3] = (a + b) / 2
    return T


# ---------------------------------------------------------------- camera
def camera(scene: Scene, fov_deg: float = 75.0, aspect: float = 4 / 3,
           fill: float = 0.9) -> tuple[np.ndarray, np.ndarray]:
    """Target and eye [m], scene frame: the view's framing (:class:`~calib.measurements.kinds.marks.Camera`),
    at least its ``min_distance`` away."""
    c = scene.view.camera
    target, eye = fit_camera(c.points, c.back, fov_deg, aspect, fill, start=c.start)
    back = eye - target
    distance = float(np.linalg.norm(back))
    if distance < c.min_distance:
        eye = target + back * (c.min_distance / max(distance, 1e-9))
    return target, eye


def fit_camera(pts: np.ndarray, back: np.ndarray, fov_deg: float = 75.0, aspect: float = 4 / 3,
               fill: float = 0.9, start: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Target and eye [m] looking along ``-back`` so that the (m, 3) points ``pts`` fill the picture.

    The target and the distance are iterated so that the points are centred and
    span ``fill`` of the picture of a pinhole camera like meshcat's (vertical
    field of view 75 deg), from a distance of ``start`` times the points'
    diagonal over ``tan(fov / 2)``: far enough that every point is in front of the camera.
    """
    back = np.asarray(back, dtype=float) / np.linalg.norm(back)  # from the target towards the eye
    right = np.cross(-back, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -back)
    tan_v = np.tan(np.deg2rad(fov_deg) / 2)
    tans = np.array([tan_v * aspect, tan_v])
    target = (pts.min(axis=0) + pts.max(axis=0)) / 2
    distance = start * max(float(np.linalg.norm(np.ptp(pts, axis=0))), 1e-3) / tan_v
    for _ in range(20):
        v = pts - (target + distance * back)
        depth = np.maximum(v @ -back, 1e-6)
        ndc = np.stack([v @ right, v @ up], axis=1) / depth[:, None] / tans  # -1..1 across the picture
        lo, hi = ndc.min(axis=0), ndc.max(axis=0)
        center = (lo + hi) / 2
        target = target + distance * (center[0] * tans[0] * right + center[1] * tans[1] * up)
        distance *= max(float(np.max((hi - lo) / 2)) / fill, 0.05)
    return target, target + distance * back


def set_view(vis: meshcat.Visualizer, background_color: int, target: np.ndarray, eye: np.ndarray) -> None:
    """A flat background, no grid or axes, and the camera at ``eye`` orbiting ``target`` (scene frame [m])."""
    background = [c / 255 for c in rgb(background_color)]
    vis["/Background"].set_property("top_color", background)
    vis["/Background"].set_property("bottom_color", background)
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    vis.set_transform(_translation(-target))
    x, y, z = eye - target
    vis["/Cameras/default/rotated/<object>"].set_property("position", [float(x), float(z), float(-y)])  # y-up


def _translation(p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


# ---------------------------------------------------------------- animation
class PoseAnimation:
    """A meshcat ``set_animation`` command: one discrete key frame per pose.

    It plays once when the page opens (three.js only applies a scrubbed time
    to actions that have been played), then rests and can be scrubbed.

    Args:
        tracks: ``{absolute node path: (n, 4, 4) placements}``.
    """

    def __init__(self, tracks: dict[str, np.ndarray]) -> None:
        self.tracks = tracks

    def lower(self) -> dict:
        clips = [{"path": path, "clip": {"fps": FPS, "name": "default", "tracks": _tracks(T)}}
                 for path, T in self.tracks.items()]
        return {"type": "set_animation", "path": "", "animations": clips,
                "options": {"play": True, "repetitions": 1}}


def decompose(T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position (n, 3), quaternion (n, 4) as (x, y, z, w), and scale (n, 3) of (n, 4, 4) placements."""
    scale = np.linalg.norm(T[:, :3, :3], axis=1)
    R = T[:, :3, :3] / np.maximum(scale, 1e-12)[:, None, :]
    quats = np.array([pin.Quaternion(r).coeffs() for r in R])  # Eigen order: x, y, z, w
    return T[:, :3, 3], quats, scale


def _tracks(T: np.ndarray) -> list[dict]:
    position, quaternion, scale = decompose(T)
    return [_track(".position", "vector3", position), _track(".quaternion", "quaternion", quaternion),
            _track(".scale", "vector3", scale)]


def _track(name: str, kind: str, values: np.ndarray) -> dict:
    keys = [{"time": i, "value": [float(v) for v in row]} for i, row in enumerate(values)]
    return {"name": name, "type": kind, "keys": keys, "interpolation": _DISCRETE}


__all__ = ["draw", "mark_nodes", "segments", "translations", "camera", "fit_camera", "set_view", "basic",
           "PlaneGeometry", "PoseAnimation", "decompose", "Node", "ROOT"]
