"""What a kind's nuisance parameters place, as plain transforms and points in the robot's root frame.

The nuisance values of :mod:`~calib.measurements.kinds` mean something only with
their observation's references (the rotation ``R0`` of a tracker, the reference
normal of a plane); :func:`geometry` turns them into the frames and points they
stand for, which ``results.json`` holds (key ``geometry``) and the viewer draws.

* sockets: each socket centre ``{placement: {socket: (3,)}}`` [m];
* points: ``root_M_tracker`` (4, 4) and each marker's offset in its link [m];
* poses: ``root_M_base`` and ``link_M_tool`` (4, 4);
* plane: the touching point's offset in its link and each plane ``n · p = d`` (unit normal, d [m]);
* flush: the contact frame in its link (``link_M_tool``) and each plane ``n · p = d``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from calib.measurements.kinds.base import small_rotation


@dataclass(frozen=True)
class KindGeometry:
    """The estimated (or fitted) frames and points of one kind, root frame, SI units.

    Attributes:
        kind: The measurement kind.
        centres: sockets: ``{(placement, socket): (3,) centre}`` [m].
        offsets: points: ``{marker: (3,) offset in its link}``; plane: ``{"point": (3,)}`` [m].
        root_M_tracker: points: (4, 4) the tracker frame in the root frame.
        root_M_base: poses: (4, 4) the measuring frame in the root frame.
        link_M_tool: poses: (4, 4) the measured frame in the tool link.
        planes: plane: ``{label: ((3,) unit normal, d [m])}``, the plane ``n · p = d``.
        frame: The link everything is expressed in: the chain's base (``[chain] base``, default the URDF root).
    """

    kind: str
    centres: dict[tuple[str, str], np.ndarray] = field(default_factory=dict)
    offsets: dict[str, np.ndarray] = field(default_factory=dict)
    root_M_tracker: np.ndarray | None = None
    root_M_base: np.ndarray | None = None
    link_M_tool: np.ndarray | None = None
    planes: dict[str, tuple[np.ndarray, float]] = field(default_factory=dict)
    frame: str = "URDF root"

    def updated(self, other: "KindGeometry") -> "KindGeometry":
        """This geometry with every entry ``other`` holds taken from ``other`` (its sockets and planes added)."""
        return replace(self, centres={**self.centres, **other.centres}, offsets={**self.offsets, **other.offsets},
                       root_M_tracker=_either(other.root_M_tracker, self.root_M_tracker),
                       root_M_base=_either(other.root_M_base, self.root_M_base),
                       link_M_tool=_either(other.link_M_tool, self.link_M_tool),
                       planes={**self.planes, **other.planes})

    def as_dict(self) -> dict:
        """The JSON document of ``results.json``'s ``geometry`` (lists, SI units); only the kind's entries."""
        doc: dict = {"kind": self.kind, "frame": self.frame, "units": "m"}
        if self.centres:
            doc["socket_centres"] = {}
            for (place, sock), c in self.centres.items():
                doc["socket_centres"].setdefault(place, {})[sock] = np.asarray(c, dtype=float).tolist()
        if self.offsets:
            doc["offsets"] = {k: np.asarray(v, dtype=float).tolist() for k, v in self.offsets.items()}
        for name in ("root_M_tracker", "root_M_base", "link_M_tool"):
            value = getattr(self, name)
            if value is not None:
                doc[name] = np.asarray(value, dtype=float).tolist()
        if self.planes:
            doc["planes"] = {k: {"normal": np.asarray(n, dtype=float).tolist(), "d": float(d)}
                             for k, (n, d) in self.planes.items()}
        return doc

    @classmethod
    def from_dict(cls, doc: dict) -> "KindGeometry":
        """The inverse of :meth:`as_dict`.

        Raises:
            KeyError, TypeError, ValueError: a malformed document (the caller names the file).
        """
        centres = {(place, sock): _vector(c, 3) for place, row in doc.get("socket_centres", {}).items()
                   for sock, c in row.items()}
        offsets = {k: _vector(v, 3) for k, v in doc.get("offsets", {}).items()}
        frames = {name: _matrix(doc[name]) if name in doc else None
                  for name in ("root_M_tracker", "root_M_base", "link_M_tool")}
        planes = {k: (_vector(v["normal"], 3), float(v["d"])) for k, v in doc.get("planes", {}).items()}
        return cls(str(doc["kind"]), centres, offsets, planes=planes, frame=str(doc.get("frame", "URDF root")),
                   **frames)


def _either(a, b):
    return a if a is not None else b


def _vector(value, n: int) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ValueError(f"expected {n} finite numbers, not {value!r}")
    return v


def _matrix(value) -> np.ndarray:
    M = np.asarray(value, dtype=float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise ValueError(f"expected a 4 x 4 matrix of finite numbers, not {value!r}")
    return M


def _placement(values: np.ndarray, R0: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = small_rotation(R0, values[3:])[0], values[:3]
    return M


def geometry(observation, nu: np.ndarray) -> KindGeometry:
    """The frames and points that nuisance values ``nu`` of ``observation`` stand for.

    Args:
        observation: An observation of a kind with nuisance parameters (sockets, points, poses, plane).
        nu: (k,) its nuisance values [m, rad].

    Returns:
        The geometry; empty (its ``frame`` alone) for a kind without nuisance parameters (laser spots: the screen
        is known).

    Raises:
        TypeError: an observation of an unknown kind with nuisance parameters.
    """
    nu = np.asarray(nu, dtype=float)
    if hasattr(observation, "inner"):  # joint compliances after the kind's own nuisance (kinds/elastic.py)
        observation, nu = observation.inner, nu[: observation.n_inner]
    if len(getattr(observation, "nuisance", (0,))) == 0:
        return KindGeometry(observation.rig.kind, frame=observation.rig.base)
    return replace(_geometry(observation, nu), frame=observation.rig.base)


def _geometry(observation, nu: np.ndarray) -> KindGeometry:
    # the kinds with nuisance geometry, imported when a geometry is asked for (`calib analyze` asks for none)
    from calib.measurements.kinds import flush, plane, points, poses, sockets

    if isinstance(observation, sockets.SocketObservation):
        c = nu.reshape(-1, 3)
        return KindGeometry("sockets", centres={g: c[i].copy() for i, g in enumerate(observation.groups)})
    if isinstance(observation, points.PointObservation):
        offsets = nu[6:].reshape(-1, 3)
        return KindGeometry("points", offsets={m: offsets[k].copy() for k, m in enumerate(observation.data.markers)},
                            root_M_tracker=observation.root_M_tracker(nu))
    if isinstance(observation, poses.PoseObservation):
        R_base, R_tool = observation.references
        return KindGeometry("poses", root_M_base=_placement(nu[:6], R_base), link_M_tool=_placement(nu[6:], R_tool))
    if isinstance(observation, plane.PlaneObservation):
        normals = observation.normals(nu)[0]
        return KindGeometry("plane", offsets={"point": nu[:3].copy()},
                            planes={label: (normals[k], float(d)) for k, (label, d) in
                                    enumerate(zip(observation.labels, observation.distances(nu)))})
    if isinstance(observation, flush.FlushObservation):
        normals = observation.normals(nu)[0]
        return KindGeometry("flush", link_M_tool=flush.link_M_contact(observation.options.offset, nu[:2]),
                            planes={label: (normals[k], float(d)) for k, (label, d) in
                                    enumerate(zip(observation.labels, observation.distances(nu)))})
    raise TypeError(f"{type(observation).__name__} has no nuisance geometry")


__all__ = ["KindGeometry", "geometry"]
