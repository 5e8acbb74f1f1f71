"""The marks each measurement kind draws (:mod:`calib.viz.marks`), from a model, a data set and its geometry.

* sockets: the forward-kinematics ``point_link`` position of every pose, coloured by
  placement and socket, and the socket centres (larger, translucent, same colour);
* points: the measured marker positions, mapped into the root frame by the tracker
  pose, against the predicted ones, with magnified error lines;
* poses: the measured and predicted tool frames of the current pose as triads, and
  the origins of every pose with magnified error lines;
* plane: the touch points of every pose, coloured by plane, and a patch of each plane;
* flush: the contact frame of every pose as a triad, its origin coloured by plane, and a patch of each plane.
"""

from __future__ import annotations

import numpy as np

from calib.measurements.kinds import flush, plane, points, poses, sockets
from calib.measurements.kinds.geometry import KindGeometry
from calib.viz.marks import KindModel, KindSceneOptions, Lines, Mark, Marker, Patch, Spheres, Triads
from calib.viz.scene import auto_error_scale

PAIRED = (0xA6CEE3, 0x1F78B4, 0xB2DF8A, 0x33A02C, 0xFB9A99, 0xE31A1C, 0xFDBF6F, 0xFF7F00, 0xCAB2D6, 0x6A3D9A,
          0xFFFF99, 0xB15928)
"""ColorBrewer's *Paired*: placement k gets pair k (light for its first socket, dark for its second)."""
AXES = (0xFF0000, 0x00A000, 0x0000FF)
"""Colours of a measured triad's x, y and z axes."""


def kind_marks(model: KindModel, data, geo: KindGeometry,
               options: KindSceneOptions) -> tuple[tuple[Mark, ...], float, float]:
    """The marks of ``data`` for the model and geometry, the RMS residual [m] and the error scale."""
    builders = {sockets.NAME: _socket_marks, points.NAME: _point_marks, poses.NAME: _pose_marks,
                plane.NAME: _plane_marks, flush.NAME: _flush_marks}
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


def _flush_marks(model, data, geo, options):
    obs = flush.FlushObservation(model.rig, data)
    oMl = model.rig.model.tool_placements(data.q, model.dk)[:, 0]
    frames = oMl @ geo.link_M_tool  # (n, 4, 4) the contact frames in the base frame
    p = frames[:, :3, 3]
    marks: list[Mark] = [Triads(f"flush/{model.name}", frames, options.frame_length, options.line_width, AXES)]
    heights = np.empty(len(p))
    for k, label in enumerate(obs.labels):
        color = PAIRED[(2 * k + 1) % len(PAIRED)]
        at = data.plane == label
        normal, d = geo.planes[label]
        heights[at] = p[at] @ normal - d
        marks.append(Spheres(f"flush/{_label(label)}/contacts", p[at], options.point_radius, color))
        marks.append(plane_patch(f"flush/{_label(label)}/patch", p[at], normal, d, color))
    marks.append(Marker("flush/current", p, 1.6 * options.point_radius, options.palette.error))
    return tuple(marks), float(np.sqrt(np.mean(heights**2))), 1.0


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


__all__ = ["PAIRED", "AXES", "kind_marks", "plane_patch"]
