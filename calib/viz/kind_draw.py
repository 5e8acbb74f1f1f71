"""Meshcat drawing of a :class:`~calib.viz.kind_scene.KindScene`.

The robot is drawn as in the spots scene (:class:`~calib.viz.robot.RobotView`,
animated one pose per second of animation time); each mark of the scene is an
unlit meshcat object under ``/meshcat/calib/<kind>/...``, placed like the robot
(``screen_M_root = inverse(root_M_screen)``). Static marks get one transform;
triads and current-pose markers get one discrete key frame per pose.
"""

from __future__ import annotations

import meshcat
import meshcat.geometry as mg
import numpy as np

from calib.viz.draw import ROOT, Node, PlaneGeometry, PoseAnimation, basic, fit_camera, segments, set_view, translations
from calib.viz.kind_scene import KindScene
from calib.viz.marks import Lines, Marker, Patch, Spheres, Triads
from calib.viz.robot import RobotView, scene_M_root

_DOUBLE = 2  # THREE.DoubleSide


def draw_kind(vis: meshcat.Visualizer, scene: KindScene) -> dict[str, np.ndarray]:
    """Draw the scene at its first pose and animate the robot, triads and markers through every pose.

    Returns:
        ``{node path: (n, 4, 4) placement per pose}`` of every moving node.
    """
    robot = RobotView(scene.display, search=(scene.nominal_rig.robot.path,), all_links=scene.options.all_links)
    robot.load(vis)
    tracks = robot.placements(scene.q)
    screen_M_root = root_placement(scene)
    for path, geometry, material, placements in kind_nodes(scene):
        vis[path].set_object(geometry, material)
        placed = screen_M_root @ placements
        if len(placements) == 1:
            vis[path].set_transform(placed[0])
        else:
            tracks[path] = placed
    for path, placements in tracks.items():
        vis[path].set_transform(placements[0])
    if scene.n_poses > 1:
        vis.window.send(PoseAnimation({vis[p].path.lower(): T for p, T in tracks.items()}))
    set_view(vis, scene.options.palette.background, *camera(scene))
    return tracks


def root_placement(scene: KindScene) -> np.ndarray:
    """(4, 4) where the robot's root frame sits in the scene, as the robot is drawn (the identity without a screen)."""
    return scene_M_root(scene.display.rig)


def kind_nodes(scene: KindScene) -> list[Node]:
    """Every mark as meshcat nodes: ``(path, geometry, material, (1 or n, 4, 4) placements in the root frame)``.

    A node with a single placement is static; one with ``n`` placements moves with the poses.
    """
    nodes: list[Node] = []
    for mark in scene.marks:
        path = f"{ROOT}/{mark.path}"
        if isinstance(mark, Spheres):
            ball = mg.Sphere(mark.radius)
            material = basic(mark.color, transparent=mark.opacity < 1, opacity=mark.opacity)
            T = translations(mark.points)
            nodes += [(f"{path}/{i}", ball, material, T[i:i + 1]) for i in range(len(T))]
        elif isinstance(mark, Lines):
            cylinder = mg.Cylinder(1.0, mark.width)
            T = segments(mark.a, mark.b)
            nodes += [(f"{path}/{i}", cylinder, basic(mark.color), T[i:i + 1]) for i in range(len(T))]
        elif isinstance(mark, Triads):
            cylinder = mg.Cylinder(1.0, mark.width)
            origin = mark.placements[:, :3, 3]
            for axis, name in enumerate("xyz"):
                tip = origin + mark.length * mark.placements[:, :3, axis]
                nodes.append((f"{path}/{name}", cylinder, basic(mark.colors[axis]), segments(origin, tip)))
        elif isinstance(mark, Patch):
            material = basic(mark.color, side=_DOUBLE, transparent=True, opacity=mark.opacity, depthWrite=False)
            nodes.append((path, PlaneGeometry(mark.width, mark.height), material, mark.placement[None]))
        elif isinstance(mark, Marker):
            nodes.append((path, mg.Sphere(mark.radius), basic(mark.color), translations(mark.points)))
    return nodes


def scene_points(scene: KindScene) -> np.ndarray:
    """(m, 3) points the camera must see, scene frame: every mark [m] (the measurements, not the whole arm:
    socket clouds are millimetres across)."""
    pts = []
    for mark in scene.marks:
        if isinstance(mark, (Spheres, Marker)):
            pts.append(mark.points)
        elif isinstance(mark, Lines):
            pts += [mark.a, mark.b]
        elif isinstance(mark, Triads):
            pts.append(mark.placements[:, :3, 3])
        elif isinstance(mark, Patch):
            pts.append(mark.placement[None, :3, 3])
    root = np.concatenate(pts)
    M = root_placement(scene)
    return root @ M[:3, :3].T + M[:3, 3]


MIN_DISTANCE = 0.15
"""Closest camera distance [m]: meshcat's camera clips what is nearer than 1 cm (its ``near`` plane)."""


def camera(scene: KindScene) -> tuple[np.ndarray, np.ndarray]:
    """Target and eye [m], scene frame: from the front right and above, framing :func:`scene_points`,
    at least :data:`MIN_DISTANCE` away."""
    target, eye = fit_camera(scene_points(scene), np.array([1.2, -1.0, 0.7]), start=3.0)
    back = eye - target
    distance = float(np.linalg.norm(back))
    return target, target + back * max(1.0, MIN_DISTANCE / max(distance, 1e-9))


__all__ = ["draw_kind", "kind_nodes", "scene_points", "camera", "root_placement"]
