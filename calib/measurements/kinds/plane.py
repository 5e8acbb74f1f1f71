"""A tool point pressed on unknown planes, like a gripper tip touching a table.

File: header ``<joint columns>,plane``: one row per pose, ``plane`` a label
(:mod:`calib.measurements.table_file`).

Setup::

    [measurement]
    kind = "plane"
    point_link = "tool0"          # the link the touching point is fixed to
    offset = [0.0, 0.0, 0.1]      # [m] nominal point in that link (optional; estimated)
    sigma = 0.0001                # [m] along the normal (optional)
    planes = { table = { normal = [0.0, 0.0, 1.0], d = 0.03 } }  # known planes (optional; see below)

Unknowns besides ``dk``: the point's offset in its link (``point.x, y, z`` [m]) and 3 per plane: the
unit normal ``n = normalise(n0 + a u + b v)`` about a reference ``n0`` (a fit to the nominal points; ``u, v``
span the plane) and the distance ``d`` [m] of the plane from the root origin (``plane.<label>.a, b, d``).

A plane named in ``planes`` is known (:func:`known_planes`): fixed at the given normal and ``d`` (no nuisance),
or, with ``sigma_d`` [m] and/or ``sigma_normal`` [rad], estimated about them with a Gaussian prior: one row
``(sigma / sigma_d) (d_given - d)`` and two rows ``(sigma / sigma_normal) (0 - a)``, ``(0 - b)`` (``n0`` is then
the given normal), after the measurement rows, weighed with the setup's ``sigma``. A known distance makes the
overall scale of the arm visible, which one table with its distance estimated leaves to the noise
(:func:`calib.analysis.gauge.unseen_directions`). Simulation places the same planes.

Residual per pose: ``d - n · p_i``, the signed distance of the plane from the point.
"""

from __future__ import annotations

import logging

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.measurements.records import PoseRecords
from calib.errors import MeasurementFileError, SetupError, closest
from calib.measurements.kinds import ik
from calib.measurements.kinds.base import FileLayout, Nuisance, check_table_keys, gauss_newton_nuisance
from calib.measurements.kinds.instrument import planes as setup_or_default_planes
from calib.measurements.table_file import read_table, table_csv
from calib.measurements.units import check_setup_lengths
from calib.model.chain import point_velocities
from calib.model.rig import Rig
from calib.measurements.kinds.marks import (PAIRED, Marker, Model, SceneOptions, Spheres, View, node_label,
                                            plane_patch, root_view)

NAME = "plane"
MEASURED = "the touches"
"""What the kind measures, in messages (``calib analyze``: "moves the touches like ...")."""
CHAIN_END = "point_link"
"""The ``[measurement]`` key that names the link the touching point is fixed to: the end of the chain."""
GAUGE = "base"
"""The planes absorb a rigid motion of the base (:func:`calib.analysis.gauge.gauge_names`), unless the setup
knows one (:func:`gauge`)."""
DEFAULT_SELECTION = "all"
_KEYS = ("point_link", "offset", "sigma", "planes")
STARTER = """offset = [0.0, 0.0, 0.0]                # the touching point in its link [m]
sigma = 0.0001                          # noise along the plane's normal [m]
# planes = { table = { normal = [0.0, 0.0, 1.0], d = 0.030 } }  # known planes [m]: their distances see the scale"""
"""``calib init --kind plane``: the kind's keys after its measured link, with comments."""

log = logging.getLogger(__name__)


def gauge(rig: Rig) -> str | None:
    """``"base"`` (unknown planes absorb a rigid motion of the base: their normals its tilt, their distances its
    height), or None when the setup knows a plane: its given normal and distance see the base's height and tilt,
    and what no plane sees (a slide along a plane, a turn about its normal) is left to the rank rule and the
    prior."""
    return None if known_planes(rig) else GAUGE


def _base_translations(rig: Rig) -> str:
    """``"j0.xyz", "j1.xyz"``: the translations of the origins up to the first movable joint's, as the setup writes
    them (``[parameters] keep_nominal``)."""
    f = next((i for i, o in enumerate(rig.origins) if o.motion != "fixed"), 0)
    return ", ".join(f'"{o.joint}.xyz"' for o in rig.origins[: f + 1])


def _start_planes(observation) -> str:
    """``table = { normal = [0.000, 0.000, 1.000], d = 0.0301 }, ...``: the observation's unknown planes as the
    setup's ``planes`` key writes them, at the nominal robot's estimate (the start of the fit); ``""`` for None."""
    if observation is None:
        return ""
    nu = observation.nuisance.initial
    normals, d = observation.normals(nu)[0], observation.distances(nu)
    return ", ".join(f"{label} = {{ normal = [{', '.join(f'{c:.3f}' for c in normals[k])}], d = {d[k]:.4f} }}"
                     for k, (label, known) in enumerate(zip(observation.planes.labels, observation.planes.known))
                     if known is None)


def unseen_fix(rig: Rig, data=None, directions: tuple = ()) -> str:
    """What a plane set can add to see the directions it does not (the rank rule's hint).

    Args:
        rig: The set's rig.
        data: The set's data (its unknown planes are then written out at the nominal robot's estimate), or None.
        directions: The refused :class:`~calib.analysis.gauge.UnseenDirection` (the arm's scale among them when one
            is a ``symmetry``; none given: every fix).
    """
    return planes_fix(rig, None if data is None else PlaneObservation(rig, data), directions)


def planes_fix(rig: Rig, observation, directions: tuple = ()) -> str:
    """:func:`unseen_fix` of a kind of touches on planes, from its observation at the nominal robot (or None)."""
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    known = known_planes(rig)
    scale = not directions or any(d.symmetry for d in directions) or len(known) < 2
    tilt = not directions or any(not d.symmetry for d in directions)
    fixes = []
    if tilt:
        fixes.append(f"touches on {'another' if known else 'a second'} plane at another tilt"
                     + (f" than the known plane{'s' if len(known) > 1 else ''} {', '.join(known)}" if known else "")
                     + " (a plane of another height alone does not see a horizontal offset)")
    if scale:
        unknown = _start_planes(observation)
        planes = (f"{where}.planes = {{ {unknown} }} with your measured values (shown: the nominal robot's "
                  "estimates, which carry its errors)" if unknown else
                  f"{where}.planes = {{ <label> = {{ normal = [nx, ny, nz], d = <m> }} }}")
        fixes.append(
            "for the arm's overall scale, the distances from the base of two planes at different tilts"
            + (f" (the setup knows {', '.join(known)}; " if known else f" ({planes}; ")
            + "fixed, or with sigma_d [m] / sigma_normal [rad] as a prior), with the base's placement kept at "
            f"nominal ([parameters] keep_nominal = [{_base_translations(rig)}]): about one known plane's point on "
            "the first joint's axis the arm can still grow; or a set of a kind that measures a length (points, "
            "sockets with a known distance, laser spots)")
    return "; ".join(fixes)


def symmetries(rig: Rig, observation: "PlaneObservation") -> np.ndarray:
    """(k, p + nuisance) motions of ``[dk; nuisance]`` that multiply every residual by one factor (k = 0 or 1).

    The robot scaled about a centre ``c0`` that lies on every known plane (the first movable joint when no plane is
    known; else the point of the known planes nearest to it, the whole chain then moving through its first
    origin), the point's offset scaled with it and every unknown plane moved to ``s d + (1 - s) n·c0``: the touches
    cannot tell the arm's size (docs/real-data.md, "Planes and the arm's scale"). None when the selection cannot
    write it (:func:`calib.model.similarity.scale_direction`: the base's placement fixed while the known planes
    miss the pivot, a prismatic joint) or more than three known planes have no common point. The rank rule
    (:func:`calib.analysis.gauge.unseen_directions`) takes it as seen by no row of this set.
    """
    xi = scale_symmetry(rig, observation, 0.0)
    if len(xi):  # the point's offset grows with the arm
        xi[0, len(rig.parameters): len(rig.parameters) + 3] = getattr(observation, "inner", observation).nuisance.initial[:3]
    return xi


def scale_symmetry(rig: Rig, observation, shift: float) -> np.ndarray:
    """(k, p + nuisance) the arm's scale as a motion of ``[dk; nuisance]`` (k = 0 or 1), every plane kind's rule.

    The robot scaled about ``c0`` (:func:`calib.model.similarity.scale_direction`) moves a point ``p`` of the chain
    to ``c0 + s (p - c0)``; each unknown plane moves to ``s d + (1 - s) (n·c0 + shift)``, and ``c0`` is chosen with
    ``n·c0 = d - shift`` on every known plane. ``shift`` [m] is the part of the measured point's height that does
    not grow with the arm (the flush kind's fixed offset along the face's normal; 0 when the offset is nuisance and
    grows too, which the caller writes). The nuisance's other entries are left at zero, the compliances of an
    elastic observation (:class:`calib.measurements.kinds.elastic.ElasticObservation`, whose kind's observation is
    ``inner``) among them: at zero compliance the scale moves no deflection to first order.
    """
    from calib.model.similarity import scale_direction, scale_pivot

    p = len(rig.parameters)
    none = np.zeros((0, p + len(observation.nuisance.initial)))
    observation = getattr(observation, "inner", observation)
    nu = observation.nuisance.initial
    c = scale_pivot(rig)
    if c is None:
        return none
    normals, d = observation.normals(nu)[0], observation.distances(nu)
    known = [k for k, plane in enumerate(observation.planes.known) if plane is not None]
    centre = c
    if known:
        N, dk = normals[known], d[known] - shift
        centre = c + np.linalg.pinv(N) @ (dk - N @ c)
        if np.abs(N @ centre - dk).max() > 1e-9:
            return none
    v = scale_direction(rig, centre)
    if v is None:
        return none
    xi = np.zeros((1, none.shape[1]))
    xi[0, :p] = v
    for k, col in enumerate(observation.planes.cols):
        if col >= 0:
            xi[0, p + col + 2] = d[k] - normals[k] @ centre - shift
    return xi


@dataclass(frozen=True)
class PlaneOptions:
    """The kind's setup keys: ``offset`` (3,) [m] and ``sigma`` [m]."""

    offset: np.ndarray
    sigma: float = 0.0001


def options(rig: Rig) -> PlaneOptions:
    """Parse the ``[measurement]`` keys of a plane setup.

    Raises:
        SetupError: an unknown key, an ``offset`` that is not 3 numbers, or a bad ``sigma``.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    table, path = rig.setup.measurement.options, rig.setup.path
    check_table_keys(rig.setup.measurement, _KEYS, path)
    offset = setup_offset(table, path, rig.setup.measurement.table)
    check_setup_lengths(offset, path, f"{where}.offset")
    sigma = table.get("sigma", 0.0001)
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not (0 < sigma < 0.1) or not math.isfinite(sigma):
        raise SetupError(f"'{where}.sigma' must be a positive number of metres below 0.1, not {sigma!r}.",
                         path=path, key=f"{where}.sigma")
    return PlaneOptions(np.array(offset, dtype=float), float(sigma))


def setup_offset(table: dict, path, name: str = "measurement") -> list[float]:
    """``measurement.offset``: the touching point (or contact frame) in its link, [x, y, z] [m] (default 0);
    ``name`` is the set's table (``measurement`` or ``measurement.NAME``), for the error.

    Raises:
        SetupError: anything but three numbers.
    """
    offset = table.get("offset", [0.0, 0.0, 0.0])
    if not (isinstance(offset, list) and len(offset) == 3 and all(isinstance(v, (int, float)) and
                                                                   not isinstance(v, bool) for v in offset)):
        raise SetupError(f"'{name}.offset' must be [x, y, z] in metres, not {offset!r}.", path=path,
                         key=f"{name}.offset")
    return offset


@dataclass(frozen=True)
class PlaneSet(PoseRecords):
    """Joint values of poses with the tool point on a plane.

    Attributes:
        joint_names: Column names of ``q``.
        q: (n, n_joints) joint values [rad or m].
        plane: (n,) plane label of each pose.
        source: The file, if any.
        lines: (n,) line of each pose in ``source`` (0 when not from a file).
    """

    joint_names: tuple[str, ...]
    q: np.ndarray
    plane: np.ndarray
    source: Path | None = None
    lines: np.ndarray | None = None

    PER_POSE = ("q", "plane", "lines")

    @property
    def planes(self) -> tuple[str, ...]:
        """Plane labels in order of first appearance."""
        return tuple(dict.fromkeys(self.plane.tolist()))

    def to_csv(self, comments: tuple[str, ...] = ()) -> str:
        return table_csv(self.joint_names, self.q, {}, {"plane": self.plane}, comments)


DATA = PlaneSet
LAYOUT = FileLayout(("plane",))
"""The file's columns besides the joints: the plane's label."""
MIN_POSES = 4
"""Fewer poses on one plane than this cannot tell its tilt from the robot's errors."""


def read(path: str | Path, rig: Rig) -> PlaneSet:
    """Read a plane file for ``rig``.

    Raises:
        MeasurementFileError: see :func:`read_plane_poses`.
    """
    options(rig)
    return read_plane_poses(path, rig, PlaneSet)


def read_plane_poses(path: str | Path, rig: Rig, cls: type[PlaneSet]) -> PlaneSet:
    """Read a file of joint values and plane labels as ``cls`` (a :class:`PlaneSet` or a kind's subclass of it).

    Raises:
        MeasurementFileError: see :func:`calib.measurements.table_file.read_table`; also a plane with fewer
            than :data:`MIN_POSES` poses (naming its first line).
    """
    table = read_table(path, rig, (), ("plane",))
    data = cls(rig.joint_names, table.q, table.labels["plane"], table.path, table.lines)
    for label in data.planes:
        rows = np.flatnonzero(data.plane == label)
        if len(rows) < MIN_POSES:
            raise MeasurementFileError(f"plane '{label}' has {len(rows)} pose(s); at least {MIN_POSES} are needed.",
                                       path=data.source, line=int(data.lines[rows[0]]), column="plane")
    _warn_unused_known_planes(data, rig)
    return data


def _warn_unused_known_planes(data: PlaneSet, rig: Rig) -> None:
    """One warning per known plane of the setup that no pose of the file touches, naming the file's label it is
    likely a misspelling of (that label's poses are then on a plane of unknown place)."""
    labels, known = list(data.planes), known_planes(rig)
    for name in known:
        if name in labels:
            continue
        near = closest(name, [label for label in labels if label not in known])
        guess = (f"; its label '{near[0]}' ({int(np.sum(data.plane == near[0]))} poses) is taken as a plane of unknown "
                 f"place: did you mean '{name}'?") if near else ""
        log.warning("%s: no pose touches the setup's known plane '%s' (the file's planes: %s)%s", data.source, name,
                    ", ".join(labels), guess)


def check_held_out(train: PlaneSet, test: PlaneSet) -> None:
    """Refuse held-out poses on a plane that the calibration does not estimate (checked before the fit).

    Raises:
        MeasurementFileError: naming the held-out file, the first line on an unseen plane, and the known planes.
    """
    unseen = [label for label in test.planes if label not in train.planes]
    if unseen:
        row = int(np.flatnonzero(test.plane == unseen[0])[0])
        raise MeasurementFileError(f"plane '{unseen[0]}' is not a plane of the calibration file (its planes: "
                                   f"{', '.join(train.planes)}): a held-out pose must touch a plane the calibration "
                                   "estimates.", path=test.source,
                                   line=int(test.lines[row]) if test.lines is not None else None, column="plane",
                                   hint="Hold out poses on the calibration's planes, or move this plane's poses into "
                                        "the calibration file.")


@dataclass(frozen=True)
class KnownPlane:
    """A plane of the setup's ``planes`` key, ``n · p = d`` in the chain's base frame.

    Attributes:
        normal: (3,) unit normal.
        d: Distance from the base frame's origin [m].
        sigma_d: Prior σ of ``d`` [m]; None with ``sigma_normal`` None: the plane is fixed.
        sigma_normal: Prior σ of the normal's tilt [rad], per axis.
    """

    normal: np.ndarray
    d: float
    sigma_d: float | None = None
    sigma_normal: float | None = None

    @property
    def fixed(self) -> bool:
        return self.sigma_d is None and self.sigma_normal is None


def known_planes(rig: Rig) -> dict[str, KnownPlane]:
    """The setup's ``[measurement] planes = { <label> = { normal = [..], d = .., sigma_d = .., sigma_normal = .. } }``
    (``{}`` without the key).

    Raises:
        SetupError: a malformed plane (:func:`calib.measurements.kinds.instrument.setup_planes`) or a ``sigma_d`` /
            ``sigma_normal`` that is not a positive number.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    from calib.measurements.kinds.instrument import setup_planes

    given = setup_planes(rig)
    if not given:
        return {}
    table, out = rig.setup.measurement.options["planes"], {}
    for label, (normal, d) in given.items():
        sigmas = {}
        for key in ("sigma_d", "sigma_normal"):
            value = table[label].get(key)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float)) or
                                      not (0 < value < math.inf)):
                raise SetupError(f"'{where}.planes.{label}.{key}' must be a positive number "
                                 f"({'metres' if key == 'sigma_d' else 'radians'}), not {value!r}.",
                                 path=rig.setup.path, key=f"{where}.planes.{label}.{key}")
            sigmas[key] = None if value is None else float(value)
        out[label] = KnownPlane(normal, d, **sigmas)
    return out


class Planes:
    """The planes of an observation and where their unknowns sit in the nuisance vector.

    An estimated plane has 3 nuisance parameters ``a, b, d`` from ``start`` on (in label order); a fixed known
    plane has none; a known plane with a σ is estimated, with prior rows (:meth:`prior_rows`).

    Args:
        labels: The planes, in order.
        frames: ``(n0, u, v)`` per plane: the reference normal and two unit vectors spanning the plane.
        known: The setup's known planes (:func:`known_planes`), by label.
        start: Index of the first plane parameter in the nuisance vector.
    """

    def __init__(self, labels: tuple[str, ...], frames: list, known: dict[str, KnownPlane], start: int) -> None:
        self.labels, self.frames = labels, frames
        self.known = tuple(known.get(label) for label in labels)
        cols, at = [], start
        for plane in self.known:
            cols.append(-1 if plane is not None and plane.fixed else at)
            at += 0 if plane is not None and plane.fixed else 3
        self.cols = np.array(cols, dtype=int)
        self.size = at - start
        self.n_prior = sum((k.sigma_d is not None) + 2 * (k.sigma_normal is not None)
                           for k in self.known if k is not None)

    def normals(self, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(planes, 3) unit normals and (planes, 3, 2) their derivatives with respect to ``a, b`` (0 if fixed)."""
        out, d_out = [], []
        for (n0, u, v), col in zip(self.frames, self.cols):
            a, b = nu[col: col + 2] if col >= 0 else (0.0, 0.0)
            m = n0 + a * u + b * v
            norm = np.linalg.norm(m)
            n = m / norm
            P = (np.eye(3) - np.outer(n, n)) / norm
            out.append(n)
            d_out.append(np.stack([P @ u, P @ v], axis=1) if col >= 0 else np.zeros((3, 2)))
        return np.array(out), np.array(d_out)

    def distances(self, nu: np.ndarray) -> np.ndarray:
        """(planes,) the distances ``d`` [m]."""
        return np.array([nu[col + 2] if col >= 0 else known.d for col, known in zip(self.cols, self.known)])

    def initial(self, k: int, d: float) -> list[float]:
        """The starting ``a, b, d`` of plane ``k`` (``d`` fitted to the nominal data, or the known one)."""
        known = self.known[k]
        return [0.0, 0.0, d if known is None else known.d]

    def nuisance(self, names: list[str], units: list[str], initial: list, groups: dict,
                 fitted: list[float]) -> Nuisance:
        """The observation's nuisance: its own leading ``names``, ``units``, ``initial`` values and ``groups``, then
        ``plane.<label>.a, b, d`` of each estimated plane from ``fitted`` distances [m] (:meth:`initial`)."""
        for k, label in enumerate(self.labels):
            col = self.cols[k]
            if col < 0:
                continue
            initial.append(self.initial(k, fitted[k]))
            groups[f"plane.{label}"] = (col, col + 3)
            names += [f"plane.{label}.{c}" for c in ("a", "b", "d")]
            units += ["rad", "rad", "m"]
        return Nuisance(tuple(names), tuple(units), np.concatenate(initial), groups)

    def prior_rows(self, nu: np.ndarray, sigma: float, n_columns: int, offset: int) -> tuple[np.ndarray, np.ndarray]:
        """``e`` (r,) and ``J`` (r, n_columns) of the known planes' prior rows, weighed ``sigma / sigma_d`` and
        ``sigma / sigma_normal``; ``offset`` is the column of ``nu[0]`` in ``J`` (after the robot's)."""
        e, J = np.zeros(self.n_prior), np.zeros((self.n_prior, n_columns))
        row = 0
        for col, known in zip(self.cols, self.known):
            if known is None or known.fixed:
                continue
            if known.sigma_d is not None:
                w = sigma / known.sigma_d
                e[row], J[row, offset + col + 2] = w * (known.d - nu[col + 2]), w
                row += 1
            if known.sigma_normal is not None:
                w = sigma / known.sigma_normal
                for c in range(2):
                    e[row], J[row, offset + col + c] = -w * nu[col + c], w
                    row += 1
        return e, J


def plane_basis(n0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) that complete the unit normal ``n0`` (3,) to an orthonormal basis."""
    helper = np.eye(3)[np.argmin(np.abs(n0))]
    u = np.cross(n0, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(n0, u)


class PlaneObservation:
    """Signed distances of the touching point to its plane."""

    def __init__(self, rig: Rig, data: PlaneSet, like: "PlaneObservation | None" = None,
                 known: dict[str, KnownPlane] | None = None) -> None:
        self.rig, self.data = rig, data
        self.options = options(rig)
        known = known_planes(rig) if known is None else known
        self.sigma = self.options.sigma
        self.reference_offset = self.options.offset
        """(3,) the nominal point in its link [m]: where :func:`calib.analysis.gauge.unseen_directions` looks."""
        self.n_data = len(data)
        labels = data.planes if like is None else like.labels
        unknown = sorted(set(data.plane.tolist()) - set(labels))
        if unknown:
            raise ValueError(f"planes {unknown} are not among the calibration's {list(labels)}")
        self.labels = labels
        self.index = np.array([labels.index(label) for label in data.plane], dtype=int)
        if like is not None:
            self.planes = like.planes
            self.nuisance = like.nuisance
            self.n_data = len(data) + self.planes.n_prior
            return
        p = self.points(np.zeros(len(rig.parameters)), self.options.offset)
        frames, fitted = [], []
        for k, label in enumerate(labels):
            pts = p[self.index == k]
            centre = pts.mean(axis=0)
            n0 = known[label].normal if label in known else np.linalg.svd(pts - centre)[2][-1]
            frames.append((n0, *plane_basis(n0)))
            fitted.append(float(n0 @ centre))
        self.planes = Planes(labels, frames, known, 3)
        self.nuisance = self.planes.nuisance(["point.x", "point.y", "point.z"], ["m"] * 3, [self.options.offset], {},
                                             fitted)
        self.n_data = len(data) + self.planes.n_prior
        """Rows of :meth:`evaluate`: one per pose, then the known planes' prior rows."""

    @property
    def frames(self) -> list:
        """``(n0, u, v)`` of each plane (:class:`Planes`)."""
        return self.planes.frames

    def points(self, dk: np.ndarray, offset: np.ndarray) -> np.ndarray:
        """(n, 3) touching-point positions in the root frame [m]."""
        oMl = self.rig.model.tool_placements(self.data.q, dk)[:, 0]
        return oMl[:, :3, :3] @ np.asarray(offset, dtype=float) + oMl[:, :3, 3]

    def normals(self, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(planes, 3) unit normals and (planes, 3, 2) their derivatives with respect to ``a, b``."""
        return self.planes.normals(nu)

    def distances(self, nu: np.ndarray) -> np.ndarray:
        """(planes,) the planes' distances ``d`` [m]."""
        return self.planes.distances(nu)

    def evaluate(self, dk: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``e`` (n + prior rows,) and ``J`` (n + prior rows, p + 3 + 3 estimated planes)."""
        n_dk = len(dk)
        oMl, J_joint = self.rig.model.tool_placements_and_joint_jacobian(self.data.q, dk)
        oMl = oMl[:, 0]
        p = oMl[:, :3, :3] @ nu[:3] + oMl[:, :3, 3]
        normals, d_normals = self.normals(nu)
        n_i = normals[self.index]
        d = self.distances(nu)[self.index]
        e = d - np.einsum("ni,ni->n", n_i, p)
        J = np.zeros((len(p), n_dk + len(nu)))
        J[:, :n_dk] = np.einsum("ni,nip->np", n_i, point_velocities(p[:, None], J_joint)[:, 0])
        J[:, n_dk: n_dk + 3] = np.einsum("ni,nij->nj", n_i, oMl[:, :3, :3])
        rows = np.flatnonzero(self.planes.cols[self.index] >= 0)
        cols = n_dk + self.planes.cols[self.index[rows]]
        J[rows, cols] = np.einsum("ni,nij->nj", p[rows], d_normals[self.index[rows]])[:, 0]
        J[rows, cols + 1] = np.einsum("ni,nij->nj", p[rows], d_normals[self.index[rows]])[:, 1]
        J[rows, cols + 2] = -1.0
        if self.planes.n_prior:
            e_p, J_p = self.planes.prior_rows(nu, self.sigma, J.shape[1], n_dk)
            e, J = np.concatenate([e, e_p]), np.vstack([J, J_p])
        return e, J

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        """(n,) plane minus point distance along the normal [m] (the poses' rows, not the prior rows)."""
        return e[: len(self.data)]

    def held_out(self, data: PlaneSet) -> "PlaneObservation":
        """The observation of held-out ``data`` on this one's planes, whose nuisance values mean what these do."""
        return PlaneObservation(self.rig, data, like=self)

    def fixed_links(self, nu: np.ndarray) -> list[tuple[str, str, np.ndarray]]:
        """The touching point as a fixed link, at its estimated offset in ``point_link``."""
        return fixed_links(self.rig, nu)

    def fit_nuisance(self, dk: np.ndarray) -> np.ndarray:
        """(3 + 3 planes,) point offset and planes that best fit the data for fixed ``dk``."""
        return gauss_newton_nuisance(self, dk, self.nuisance.initial)


POINT_FRAME = "plane_point"
"""Name of the fixed link the calibrated URDF gets for the touching point."""


def fixed_links(rig: Rig, nu: np.ndarray) -> list[tuple[str, str, np.ndarray]]:
    """The touching point as a fixed link, at its estimated offset in ``point_link``."""
    M = np.eye(4)
    M[:3, 3] = nu[:3]
    return [(POINT_FRAME, rig.setup.measurement.link, M)]


def observe(rig: Rig, data: PlaneSet) -> PlaneObservation:
    return PlaneObservation(rig, data)



def view(models: tuple[Model, ...], data: PlaneSet, options: SceneOptions, fitted, simulated_seed=None) -> View:
    """The touch points of every pose, coloured by plane, and a patch of each plane; the current pose's point
    moves.

    Args:
        models: The models; the last is drawn.
        data: The plane data set.
        options: Sizes and colours.
        fitted: ``fitted()`` is the drawn model's touch offset and planes.
        simulated_seed: The seed when ``data`` were simulated, for the summary.
    """
    model, geo = models[-1], fitted()
    p = PlaneObservation(model.rig, data).points(model.dk, geo.offsets["point"])
    marks, distances = [], np.empty(len(p))
    for k, label in enumerate(data.planes):
        color = PAIRED[(2 * k + 1) % len(PAIRED)]
        at = data.plane == label
        normal, d = geo.planes[label]
        distances[at] = d - p[at] @ normal
        marks.append(Spheres(f"plane/{node_label(label)}/points", p[at], options.point_radius, color))
        marks.append(plane_patch(f"plane/{node_label(label)}/patch", p[at], normal, d, color))
    marks.append(Marker("plane/current", p, 1.6 * options.point_radius, options.palette.error))
    return root_view(NAME, models, data, marks, float(np.sqrt(np.mean(distances**2))), geo,
                     "RMS distance of the touch points to their plane",
                     f"touch points and plane patches by plane; current pose #{options.palette.error:06x}",
                     simulated_seed=simulated_seed)


def simulate(rig: Rig, q: np.ndarray, dk: np.ndarray, offset: np.ndarray, planes: dict[str, tuple[np.ndarray, float]],
             labels: np.ndarray, rng: np.random.Generator, sigma: float = 0.0, joint: int = 1) -> PlaneSet:
    """Poses of the actual robot with its point on the given planes, by moving one joint of each pose.

    Args:
        rig: The rig.
        q: (n, n_joints) starting poses; joint ``joint`` of each is moved until the point touches its plane.
        dk: (p,) the actual robot's errors [m, rad].
        offset: (3,) the actual point in its link [m].
        planes: ``{label: (unit normal (3,), distance d [m])}``: the plane ``n · p = d`` in the root frame.
        labels: (n,) the plane of each pose.
        rng: The only source of randomness.
        sigma: Noise along the normal [m] (the point is placed ``N(0, sigma)`` off the plane).
        joint: Column of ``q`` that is moved (Newton's method on the signed distance).

    Returns:
        The poses whose point reaches its plane (within 1e-12 m of the target) by moving that
        joint; the others, where Newton's method finds no contact, are left out.
    """
    q = np.array(q, dtype=float)
    target = rng.normal(0, sigma, len(q)) if sigma else np.zeros(len(q))
    normal = np.array([planes[label][0] for label in labels])
    dist = np.array([planes[label][1] for label in labels]) + target

    def gap(qq: np.ndarray) -> np.ndarray:
        oMl = rig.model.tool_placements(qq, dk)[:, 0]
        return np.einsum("ni,ni->n", normal, oMl[:, :3, :3] @ offset + oMl[:, :3, 3]) - dist

    for _ in range(50):
        g = gap(q)
        if np.abs(g).max() < 1e-14:
            break
        h = np.zeros_like(q)
        h[:, joint] = 1e-7
        slope = (gap(q + h) - gap(q - h)) / 2e-7
        q[:, joint] -= g / np.where(np.abs(slope) < 1e-9, 1e-9, slope)
    if rig.joints[joint].type == "revolute":
        q[:, joint] = (q[:, joint] + np.pi) % (2 * np.pi) - np.pi  # the same pose, within one turn
    touching = np.abs(gap(q)) < 1e-12
    return PlaneSet(rig.joint_names, q[touching], np.asarray(labels).astype(str)[touching])


def _heights(rig: Rig, dk: np.ndarray, offset: np.ndarray, normals: np.ndarray, d: np.ndarray):
    """The residual of :mod:`calib.measurements.kinds.ik`: ``n · p - d`` (one row) of each row's plane."""
    def gap(q: np.ndarray, rows: np.ndarray) -> np.ndarray:
        oMl = rig.model.tool_placements(q, dk)[:, 0]
        p = oMl[:, :3, :3] @ offset + oMl[:, :3, 3]
        return (np.einsum("ni,ni->n", normals[rows], p) - d[rows])[:, None]
    return gap


def sample_poses(rig: Rig, n: int, rng: np.random.Generator, dk: np.ndarray | None = None) -> np.ndarray:
    """(n, n_joints) poses with the point (of the actual robot ``dk``, else the nominal one) on the setup's
    ``planes`` (default :func:`calib.measurements.kinds.instrument.default_planes`), round robin, by inverse
    kinematics from random starts.

    Raises:
        SetupError: fewer than :data:`MIN_POSES` poses per plane, or a plane out of reach.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    offset = options(rig).offset
    planes = setup_or_default_planes(rig, offset)
    if n < MIN_POSES * len(planes):
        raise SetupError(f"{n} poses give a plane fewer than {MIN_POSES}: the {len(planes)} planes need at least "
                         f"{MIN_POSES * len(planes)}.", path=rig.setup.path, key=f"{where}.planes")
    dk = np.zeros(len(rig.parameters)) if dk is None else np.asarray(dk, dtype=float)
    labels = list(planes)
    normals = np.array([planes[k][0] for k in labels])
    d = np.array([planes[k][1] for k in labels])

    def residual(q: np.ndarray, targets: np.ndarray) -> np.ndarray:
        return _heights(rig, dk, offset, normals, d)(q, targets)

    q, _ = ik.reach_targets(rig, residual, len(labels), n, rng, lambda k: f"plane '{labels[k]}'",
                            f"{where}.planes")
    return q


def simulate_set(rig: Rig, q: np.ndarray, dk: np.ndarray, rng: np.random.Generator, noise: bool = True
                 ) -> tuple[PlaneSet, dict]:
    """Each pose on its nearest plane (the actual robot's point at the setup's ``offset``), moved ``N(0, sigma)``
    off it along the normal when ``noise``.

    Returns:
        The set, and its truth: ``offset`` [m], ``planes`` {label: {"normal": [..], "d": ..}} in the chain's base
        frame, ``noise``.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    opts = options(rig)
    planes = setup_or_default_planes(rig, opts.offset)
    labels = list(planes)
    normals = np.array([planes[k][0] for k in labels])
    d = np.array([planes[k][1] for k in labels])
    oMl = rig.model.tool_placements(q, dk)[:, 0]
    p = oMl[:, :3, :3] @ opts.offset + oMl[:, :3, 3]
    nearest = np.argmin(np.abs(p @ normals.T - d), axis=1)
    q = np.array(q, dtype=float)
    if noise:
        target = d[nearest] + rng.normal(0, opts.sigma, len(q))
        q = ik.resolve(rig, _heights(rig, dk, opts.offset, normals[nearest], target), q, "the noisy plane poses",
                       f"{where}.sigma")
    data = PlaneSet(rig.joint_names, q, np.array(labels)[nearest])
    truth = {"offset": opts.offset.tolist(), "planes": {k: {"normal": n.tolist(), "d": v} for k, (n, v) in planes.items()},
             "noise": f"gauss:{opts.sigma:g}" if noise else "none"}
    return data, truth
