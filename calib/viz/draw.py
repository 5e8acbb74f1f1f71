"""Meshcat drawing of a :class:`~calib.viz.scene.Scene`.

The robot comes from its URDF's visual geometry through Pinocchio's
``MeshcatVisualizer``; the screen, beams, spots, error lines and legend are
unlit meshcat objects under ``/meshcat/calib``. Every moving node gets one
key frame per pose in a meshcat animation with discrete steps, one pose per
second: the animation time [s] is the pose index.

Everything is placed in the screen frame {0}: the robot's URDF root by
``screen_M_root = inverse(root_M_screen)``. The node ``/meshcat`` holding it
all is shifted so that the camera's orbit centre (meshcat's world origin) is
the middle of the scene.
"""

from __future__ import annotations

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin

from calib.model.transforms import inverse
from calib.viz.legend import LEGEND_ASPECT, legend_png
from calib.viz.robot import RobotView
from calib.viz.scene import Palette, Scene, rgb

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
    pal = scene.options.palette
    robot = RobotView(scene.display, search=(scene.nominal.rig.robot.path,), all_links=scene.options.all_links)
    robot.load(vis)
    _draw_screen(vis, scene, pal)
    tracks = robot.placements(scene.q)
    for path, geometry, material, placements in calib_nodes(scene):
        vis[path].set_object(geometry, material)
        tracks[path] = placements
    if scene.options.legend:
        _draw_legend(vis, scene)
    for path, placements in tracks.items():
        vis[path].set_transform(placements[0])
    if scene.n_poses > 1:
        vis.window.send(PoseAnimation({vis[p].path.lower(): T for p, T in tracks.items()}))
    _set_view(vis, scene)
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


def _node(name: str) -> str:
    return name.replace("/", "_")


Node = tuple[str, mg.Geometry, mg.Material, np.ndarray]
"""A calib object: its path under ``/meshcat``, geometry, material and (n, 4, 4) placement per pose."""


def calib_nodes(scene: Scene) -> list[Node]:
    """The beams, spots, error lines and (when the setup places it) the laser module."""
    nodes = _beam_nodes(scene) + _spot_nodes(scene) + _error_nodes(scene)
    modules = scene.display.modules
    if modules is not None:
        box = mg.Box([0.06, 0.06, 0.03])
        nodes.append((f"{ROOT}/module", box, mg.MeshPhongMaterial(color=scene.options.palette.module), modules))
    return nodes


def _beam_nodes(scene: Scene) -> list[Node]:
    """One cylinder per laser, from the display model's laser origin to its spot."""
    shown, cylinder = scene.display, mg.Cylinder(1.0, scene.size(scene.options.beam_width))
    return [(f"{ROOT}/beams/{_node(laser)}", cylinder, basic(scene.options.palette.beam),
             segments(shown.sources[:, l], shown.beam_ends[:, l])) for l, laser in enumerate(scene.laser_names)]


def _spot_nodes(scene: Scene) -> list[Node]:
    """Measured spots as rings in the screen plane, predictions as smaller balls: a ball in its ring is a hit."""
    pal, radius = scene.options.palette, scene.size(scene.options.spot_size)
    ring, ball = _Ring(0.6 * radius, radius), mg.Sphere(0.45 * radius)
    nodes = []
    for l, laser in enumerate(scene.laser_names):
        T = translations(_on_screen(scene.measured[:, l]))
        T[:, :3, :3] = _screen_rotation()
        nodes.append((f"{ROOT}/spots/measured/{_node(laser)}", ring, basic(pal.measured, side=_DOUBLE), T))
    for p in scene.predictions:
        nodes += [(f"{ROOT}/spots/{p.name}/{_node(laser)}", ball, basic(getattr(pal, p.name)),
                   translations(_on_screen(p.spots[:, l]))) for l, laser in enumerate(scene.laser_names)]
    return nodes


def _error_nodes(scene: Scene) -> list[Node]:
    """From each predicted spot towards its measured one, ``error_scales[model]`` times the error."""
    cylinder = mg.Cylinder(1.0, scene.size(scene.options.error_width))
    nodes = []
    for p in scene.predictions:
        tips = p.spots + scene.error_scales[p.name] * scene.errors(p)
        nodes += [(f"{ROOT}/errors/{p.name}/{_node(laser)}", cylinder, basic(scene.options.palette.error),
                   segments(_on_screen(p.spots[:, l]), _on_screen(tips[:, l])))
                  for l, laser in enumerate(scene.laser_names)]
    return nodes


def _on_screen(yz: np.ndarray) -> np.ndarray:
    """(..., 3) points (0, y, z) from (..., 2) spots [m]."""
    return np.concatenate([np.zeros(yz.shape[:-1] + (1,)), yz], axis=-1)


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


def _screen_rotation() -> np.ndarray:
    """(3, 3) rotation taking a flat three.js geometry (xy plane, normal z) into the screen (y, z, normal x)."""
    return np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def _draw_screen(vis: meshcat.Visualizer, scene: Scene, pal: Palette) -> None:
    """The measurable area: a translucent rectangle in the plane x = 0, with its outline."""
    (y0, y1), (z0, z1) = scene.screen.bounds
    T = np.eye(4)
    T[:3, :3] = _screen_rotation()
    T[:3, 3] = [0.0, (y0 + y1) / 2, (z0 + z1) / 2]
    material = basic(pal.screen, side=_DOUBLE, transparent=True, opacity=pal.screen_opacity, depthWrite=False)
    vis[f"{ROOT}/screen"].set_object(PlaneGeometry(y1 - y0, z1 - z0), material)
    vis[f"{ROOT}/screen"].set_transform(T)
    corners = np.array([[0, y0, z0], [0, y1, z0], [0, y1, z1], [0, y0, z1]], dtype=np.float32).T
    vis[f"{ROOT}/screen_outline"].set_object(mg.LineLoop(mg.PointsGeometry(corners),
                                                         mg.LineBasicMaterial(color=pal.border)))


# ---------------------------------------------------------------- legend and camera
def front_side(scene: Scene) -> float:
    """+1 or -1: the side of the screen (sign of x) the lasers shine from."""
    return -1.0 if np.mean(scene.display.sources[..., 0]) < 0 else 1.0


def _legend_placement(scene: Scene, width: float, height: float) -> np.ndarray:
    """screen_M_legend: above the screen, centred, in its plane, facing the lasers' side."""
    s = front_side(scene)
    (y0, y1), (z0, z1) = scene.screen.bounds
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0, s, 0], [0, 0, 1], [s, 0, 0]])  # text right, up, normal to the viewer
    T[:3, 3] = [0.0, (y0 + y1) / 2, z1 + 0.03 * (z1 - z0) + height / 2]
    return T


def _legend_size(scene: Scene) -> tuple[float, float]:
    height = 0.38 * float(np.ptp(scene.screen.bounds[1]))
    return height * LEGEND_ASPECT, height


def _draw_legend(vis: meshcat.Visualizer, scene: Scene) -> None:
    width, height = _legend_size(scene)
    texture = mg.ImageTexture(mg.PngImage(legend_png(scene)))
    material = mg.MeshBasicMaterial(color=0xFFFFFF, map=texture, side=_FRONT)
    vis[f"{ROOT}/legend"].set_object(PlaneGeometry(width, height), material)
    vis[f"{ROOT}/legend"].set_transform(_legend_placement(scene, width, height))


def scene_points(scene: Scene) -> np.ndarray:
    """(m, 3) points the camera must see: screen corners, legend, laser sources, robot base [m]."""
    (y0, y1), (z0, z1) = scene.screen.bounds
    points = [np.array([[0, y, z] for y in (y0, y1) for z in (z0, z1)], dtype=float)]
    if scene.options.legend:
        width, height = _legend_size(scene)
        T = _legend_placement(scene, width, height)
        points.append((T[:3, :3] @ np.array([[sx * width / 2, sz * height / 2, 0] for sx in (-1, 1)
                                             for sz in (-1, 1)]).T).T + T[:3, 3])
    points.append(scene.display.sources.reshape(-1, 3))
    points.append(inverse(scene.display.rig.screen.root_M_screen)[None, :3, 3])
    return np.concatenate(points)


def camera(scene: Scene, fov_deg: float = 75.0, aspect: float = 4 / 3,
           fill: float = 0.9) -> tuple[np.ndarray, np.ndarray]:
    """Target and eye [m], screen frame: from the lasers' side, to one side and above.

    The view direction is fixed; :func:`fit_camera` centres :func:`scene_points`.
    """
    s = front_side(scene)
    return fit_camera(scene_points(scene), np.array([s * 1.2, -s * 1.0, 0.7]), fov_deg, aspect, fill)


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


def _set_view(vis: meshcat.Visualizer, scene: Scene) -> None:
    """Flat background, no grid or axes (meshcat's floor is not the room's), the camera on the scene.

    Meshcat's camera always orbits the world origin, so ``/meshcat`` is shifted
    to put the camera target there: the scene's centre is the orbit centre.
    """
    set_view(vis, scene.options.palette.background, *camera(scene))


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


__all__ = ["draw", "calib_nodes", "segments", "translations", "camera", "fit_camera", "set_view", "basic",
           "PlaneGeometry", "PoseAnimation", "decompose", "Node", "ROOT"]
