"""3-D positions of markers fixed to one link, measured by a tracker or a motion-capture system.

File: header ``<joint columns>,<marker>_x,<marker>_y,<marker>_z`` per marker [m],
in the tracker's frame (:mod:`calib.measurements.table_file`).

Setup::

    [measurement]
    kind = "points"
    markers = { m1 = "tool0" }          # marker name -> the link it is fixed to (one link for all)
    offsets = { m1 = [0.0, 0.0, 0.1] }  # [m] nominal offsets in that link (optional, default 0)
    sigma = 0.0001                      # [m] per coordinate (optional)
    tracker = { xyz = [2.0, 0.0, 0.5], rpy = [0.0, 0.0, 3.141593] }  # simulation only: root_M_tracker

Unknowns besides ``dk``: the tracker frame's pose in the robot's root frame (6:
``tracker.x, y, z`` [m], ``tracker.alpha, beta, theta`` [rad]) and each marker's
offset in its link (3: ``marker.<name>.x, y, z`` [m]). The tracker pose is
``root_M_tracker = Trans(x, y, z) · R0 · Rx(alpha) · Ry(beta) · Rz(theta)``, with
``R0`` the rotation of a rigid fit of the nominal positions to the measured ones
(so that the three angles stay small, far from gimbal lock).

Residual per pose and marker, in the root frame: ``root_M_tracker · m - p(dk, o)``,
the measured point mapped by the tracker pose minus the marker's forward
kinematics; the tracker pose absorbs any rigid motion of the base (gauge: the
errors of every origin up to the first movable joint).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.measurements.records import PoseRecords
from calib.errors import SetupError
from calib.measurements.kinds.base import FileLayout, Nuisance, check_table_keys, gauss_newton_nuisance
from calib.measurements.kinds.instrument import placement
from calib.measurements.table_file import read_table, table_csv
from calib.measurements.units import check_positions, check_setup_lengths
from calib.model.chain import point_velocities
from calib.model.rig import Rig
from calib.model.transforms import rot
from calib.measurements.kinds.marks import (Lines, Model, SceneOptions, Spheres, View, node_label,
                                            point_error_scale, rms_3d, root_view)

NAME = "points"
MEASURED = "the marker positions"
"""What the kind measures, in messages (``calib analyze``: "moves the marker positions like ...")."""
CHAIN_END = "markers"
"""The ``[measurement]`` key whose table fixes the markers to one link: the end of the chain."""
GAUGE = "base"
"""The tracker pose absorbs a rigid motion of the base (:func:`calib.analysis.gauge.gauge_names`)."""
DEFAULT_SELECTION = "all"
"""Every non-gauge candidate: exact where a base set is only first-order exact (docs/real-data.md)."""
DEFAULT_SIGMA = 0.0001
_KEYS = ("markers", "offsets", "sigma", "tracker")
STARTER = """# offsets = { m1 = [0.0, 0.0, 0.0] }   # the marker in its link [m]: the start of its estimate (default 0)
sigma = 0.0001                          # the tracker's noise per coordinate [m]
# tracker = { xyz = [2.0, 0.0, 1.0], rpy = [0.0, 0.0, 3.14] }  # simulation only: where calib simulate puts it"""
"""``calib init --kind points``: the kind's keys after its measured link, with comments."""
_AXES = "xyz"


@dataclass(frozen=True)
class PointOptions:
    """The kind's setup keys.

    Attributes:
        markers: Marker names, in file-column order.
        offsets: (n_markers, 3) nominal offsets in the link [m].
        sigma: Noise per coordinate [m].
    """

    markers: tuple[str, ...]
    offsets: np.ndarray
    sigma: float = DEFAULT_SIGMA


def options(rig: Rig) -> PointOptions:
    """Parse the ``[measurement]`` keys of a points setup.

    Raises:
        SetupError: an unknown key, an offset for an unknown marker or not 3 numbers, a bad ``sigma``.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    table, path = rig.setup.measurement.options, rig.setup.path
    check_table_keys(rig.setup.measurement, _KEYS, path)
    markers = tuple(table["markers"])
    given = table.get("offsets", {})
    if not isinstance(given, dict):
        raise SetupError(f"'{where}.offsets' must be a table of marker = [x, y, z].", path=path,
                         key=f"{where}.offsets")
    offsets = np.zeros((len(markers), 3))
    for name, value in given.items():
        key = f"{where}.offsets.{name}"
        if name not in markers:
            raise SetupError(f"'{key}' names no marker of '{where}.markers'.", path=path, key=key)
        if not (isinstance(value, list) and len(value) == 3 and all(isinstance(v, (int, float)) and
                                                                     not isinstance(v, bool) for v in value)):
            raise SetupError(f"'{key}' must be [x, y, z] in metres, not {value!r}.", path=path, key=key)
        check_setup_lengths(value, path, key)
        offsets[markers.index(name)] = value
    sigma = table.get("sigma", DEFAULT_SIGMA)
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not (0 < sigma < 0.1) or not math.isfinite(sigma):
        raise SetupError(f"'{where}.sigma' must be a positive number of metres below 0.1, not {sigma!r}.",
                         path=path, key=f"{where}.sigma")
    return PointOptions(markers, offsets, float(sigma))


@dataclass(frozen=True)
class PointSet(PoseRecords):
    """Joint values and measured marker positions.

    Attributes:
        joint_names: Column names of ``q``.
        markers: Marker names.
        q: (n, n_joints) joint values [rad or m].
        points: (n, n_markers, 3) measured positions in the tracker frame [m].
        source: The file, if any.
        lines: (n,) line of each pose in ``source`` (0 when not from a file).
    """

    joint_names: tuple[str, ...]
    markers: tuple[str, ...]
    q: np.ndarray
    points: np.ndarray
    source: Path | None = None
    lines: np.ndarray | None = None

    PER_POSE = ("q", "points", "lines")

    def to_csv(self, comments: tuple[str, ...] = ()) -> str:
        columns = {f"{m}_{a}": self.points[:, k, i] for k, m in enumerate(self.markers) for i, a in enumerate(_AXES)}
        return table_csv(self.joint_names, self.q, columns, {}, comments)


DATA = PointSet
LAYOUT = FileLayout(per_item=tuple(f"_{a}" for a in _AXES), item="marker")
"""The file's columns besides the joints: ``<marker>_x,<marker>_y,<marker>_z`` per marker."""


def columns(markers: tuple[str, ...]) -> tuple[str, ...]:
    """The marker columns of the file."""
    return tuple(f"{m}_{a}" for m in markers for a in _AXES)


def read(path: str | Path, rig: Rig) -> PointSet:
    """Read a points file for ``rig``.

    Raises:
        MeasurementFileError: see :func:`calib.measurements.table_file.read_table`; also positions that look like
            millimetres (:func:`calib.measurements.units.check_positions`).
    """
    opts = options(rig)
    table = read_table(path, rig, columns(opts.markers))
    data = PointSet(rig.joint_names, opts.markers, table.q, table.values.reshape(len(table.q), len(opts.markers), 3),
                    table.path, table.lines)
    nominal = PointObservation.nominal_points(rig, data.q, opts.offsets)
    check_positions(data.points, nominal, table.path, int(table.lines[0]), columns(opts.markers)[0])
    return data


def _drot(axis: str, angle: float) -> np.ndarray:
    """d rot(axis, angle) / d angle (3, 3): ``rot(axis, angle) · [e_axis]x``."""
    K = np.zeros((3, 3))
    i = _AXES.index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    K[k, j], K[j, k] = 1.0, -1.0
    return rot(axis, angle) @ K


def rigid_fit(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R, t`` minimising ``||R a_i + t - b_i||`` over (m, 3) point sets (Kabsch)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return R, cb - R @ ca


@dataclass(frozen=True)
class MarkerFigures:
    """The 3-D errors of a set of poses, per marker: what a single-marker figure (FIGAROH's) compares with.

    Attributes:
        poses: Number of poses.
        markers: Marker names.
        distances: (n, n_markers) 3-D error of each marker [m].
    """

    poses: int
    markers: tuple[str, ...]
    distances: np.ndarray

    def as_dict(self) -> dict:
        """RMS and largest 3-D error of all markers [mm], and each marker's RMS when there are several."""
        d = np.asarray(self.distances, dtype=float)
        doc = {"rms_mm": 1e3 * float(np.sqrt(np.mean(d**2))), "max_mm": 1e3 * float(d.max())}
        if len(self.markers) > 1:
            doc.update({f"{m}_rms_mm": 1e3 * float(np.sqrt(np.mean(d[:, k] ** 2))) for k, m in enumerate(self.markers)})
        return doc


class PointObservation:
    """Measured marker positions, mapped to the root frame, against their forward kinematics.

    Args:
        rig: The rig.
        data: The measurements.
        R0: (3, 3) the tracker's reference rotation; default a rigid fit of the nominal
            positions to ``data``. Give a calibration's ``R0`` to evaluate held-out data with its nuisance values.
    """

    def __init__(self, rig: Rig, data: PointSet, R0: np.ndarray | None = None) -> None:
        self.rig, self.data = rig, data
        self.options = options(rig)
        self.sigma = self.options.sigma
        self.reference_offset = self.options.offsets[0]  # the rank rule's point: the first marker, where it is
        self.n_markers = len(data.markers)
        self.n_data = 3 * self.n_markers * len(data)
        nominal = self.marker_points(np.zeros(len(rig.parameters)), self.options.offsets)
        R_fit, t0 = rigid_fit(data.points.reshape(-1, 3), nominal.reshape(-1, 3))
        self.R0 = R_fit if R0 is None else np.asarray(R0, dtype=float)
        names = [f"tracker.{k}" for k in ("x", "y", "z", "alpha", "beta", "theta")]
        names += [f"marker.{m}.{a}" for m in data.markers for a in _AXES]
        units = ("m",) * 3 + ("rad",) * 3 + ("m",) * (3 * self.n_markers)
        groups = {"tracker": (0, 6), **{f"marker.{m}": (6 + 3 * k, 9 + 3 * k) for k, m in enumerate(data.markers)}}
        self.nuisance = Nuisance(tuple(names), units, np.concatenate([t0, np.zeros(3), self.options.offsets.ravel()]),
                                 groups)

    def root_M_tracker(self, nu: np.ndarray) -> np.ndarray:
        """(4, 4) the tracker pose of nuisance values ``nu``."""
        M = np.eye(4)
        M[:3, :3] = self.R0 @ rot("x", nu[3]) @ rot("y", nu[4]) @ rot("z", nu[5])
        M[:3, 3] = nu[:3]
        return M

    def marker_points(self, dk: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """(n, n_markers, 3) marker positions in the root frame [m]."""
        oMl = self.rig.model.tool_placements(self.data.q, dk)[:, 0]
        return np.einsum("nij,kj->nki", oMl[:, :3, :3], np.asarray(offsets, dtype=float)) + oMl[:, None, :3, 3]

    @staticmethod
    def nominal_points(rig: Rig, q: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """(n, n_markers, 3) the nominal robot's marker positions in the root frame [m] at joint values q (n, nq)."""
        oMl = rig.model.tool_placements(q, np.zeros(len(rig.parameters)))[:, 0]
        return np.einsum("nij,kj->nki", oMl[:, :3, :3], np.asarray(offsets, dtype=float)) + oMl[:, None, :3, 3]

    def evaluate(self, dk: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``e`` (3 n_markers n,) and ``J`` (same rows, p + 6 + 3 n_markers)."""
        n, K, n_dk = len(self.data), self.n_markers, len(dk)
        offsets = nu[6:].reshape(K, 3)
        oMl, J_joint = self.rig.model.tool_placements_and_joint_jacobian(self.data.q, dk)
        oMl = oMl[:, 0]
        R_l = oMl[:, :3, :3]
        p = np.einsum("nij,kj->nki", R_l, offsets) + oMl[:, None, :3, 3]  # (n, K, 3)
        Rx, Ry, Rz = rot("x", nu[3]), rot("y", nu[4]), rot("z", nu[5])
        R = self.R0 @ Rx @ Ry @ Rz
        m = self.data.points  # (n, K, 3)
        measured = m @ R.T + nu[:3]
        J = np.zeros((n, K, 3, n_dk + len(nu)))
        J[..., :n_dk] = point_velocities(p, J_joint)
        J[..., n_dk: n_dk + 3] = -np.eye(3)
        for c, dR in enumerate((self.R0 @ _drot("x", nu[3]) @ Ry @ Rz, self.R0 @ Rx @ _drot("y", nu[4]) @ Rz,
                                self.R0 @ Rx @ Ry @ _drot("z", nu[5]))):
            J[..., n_dk + 3 + c] = -(m @ dR.T)
        for k in range(K):
            J[:, k, :, n_dk + 6 + 3 * k: n_dk + 9 + 3 * k] = R_l
        return (measured - p).ravel(), J.reshape(-1, n_dk + len(nu))

    def predicted(self, dk: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """(n, n_markers, 3) the marker positions the model predicts in the tracker frame [m]."""
        M = self.root_M_tracker(nu)
        return (self.marker_points(dk, nu[6:].reshape(self.n_markers, 3)) - M[:3, 3]) @ M[:3, :3]

    def figures(self, dk: np.ndarray, nu: np.ndarray) -> "MarkerFigures":
        """The RMS 3-D error of each marker and of all together at ``(dk, nu)``."""
        r = self.data_residual(self.evaluate(dk, nu)[0])
        return MarkerFigures(len(self.data), self.data.markers, np.linalg.norm(r, axis=-1))

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        """(n, n_markers, 3) tracker-mapped measurement minus forward kinematics [m]."""
        return e[: self.n_data].reshape(len(self.data), self.n_markers, 3)

    def held_out(self, data: PointSet) -> "PointObservation":
        """The observation of held-out ``data`` whose nuisance values mean what this one's do (same ``R0``)."""
        return PointObservation(self.rig, data, R0=self.R0)

    def fixed_links(self, nu: np.ndarray) -> list[tuple[str, str, np.ndarray]]:
        """Each marker as a fixed link named after it, at its estimated offset in its link."""
        return fixed_links(self.rig, nu)

    def fit_nuisance(self, dk: np.ndarray) -> np.ndarray:
        """(6 + 3 n_markers,) tracker pose and offsets that best fit the data for fixed ``dk``."""
        return gauss_newton_nuisance(self, dk, self.nuisance.initial)


def fixed_links(rig: Rig, nu: np.ndarray) -> list[tuple[str, str, np.ndarray]]:
    """Each marker as a fixed link named after it, at its estimated offset in its link."""
    out = []
    for k, name in enumerate(options(rig).markers):
        M = np.eye(4)
        M[:3, 3] = nu[6 + 3 * k: 9 + 3 * k]
        out.append((name, rig.setup.measurement.link, M))
    return out


def observe(rig: Rig, data: PointSet) -> PointObservation:
    return PointObservation(rig, data)



def view(models: tuple[Model, ...], data: PointSet, options: SceneOptions, fitted, simulated_seed=None) -> View:
    """The measured marker positions, mapped into the root frame by the tracker pose, against the drawn model's
    predicted ones, with magnified error lines.

    Args:
        models: The models; the last is drawn.
        data: The points data set.
        options: Sizes, colours and error scale.
        fitted: ``fitted()`` is the drawn model's tracker pose and marker offsets.
        simulated_seed: The seed when ``data`` were simulated, for the summary.
    """
    model, geo = models[-1], fitted()
    obs = PointObservation(model.rig, data)
    offsets = np.array([geo.offsets[m] for m in data.markers])
    predicted = obs.marker_points(model.dk, offsets)  # (n, K, 3)
    M = geo.root_M_tracker
    measured = data.points @ M[:3, :3].T + M[:3, 3]
    scale = point_error_scale(measured - predicted, options)
    pal, marks = options.palette, []
    for k, marker in enumerate(data.markers):
        m = node_label(marker)
        marks.append(Spheres(f"points/measured/{m}", measured[:, k], options.point_radius, pal.measured))
        marks.append(Spheres(f"points/{model.name}/{m}", predicted[:, k], 0.7 * options.point_radius,
                             getattr(pal, model.name)))
        tips = predicted[:, k] + scale * (measured[:, k] - predicted[:, k])
        marks.append(Lines(f"points/errors/{m}", predicted[:, k], tips, options.line_width, pal.error))
    colours = (f"measured #{pal.measured:06x}, {model.name} #{getattr(pal, model.name):06x}, error lines "
               f"#{pal.error:06x}")
    return root_view(NAME, models, data, marks, rms_3d(measured - predicted), geo, "RMS marker position error",
                     colours, scale, simulated_seed=simulated_seed)


def simulate(rig: Rig, q: np.ndarray, dk: np.ndarray, root_M_tracker: np.ndarray, offsets: np.ndarray,
             rng: np.random.Generator, sigma: float = 0.0) -> PointSet:
    """Measured positions of the actual robot's markers in the tracker frame, with Gaussian noise ``sigma`` [m].

    Args:
        rig: The rig (its setup names the markers).
        q: (n, n_joints) poses.
        dk: (p,) the actual robot's errors [m, rad].
        root_M_tracker: (4, 4) the actual tracker pose.
        offsets: (n_markers, 3) the actual marker offsets [m].
        rng: The only source of randomness.
        sigma: Noise per coordinate [m].
    """
    markers = options(rig).markers
    oMl = rig.model.tool_placements(q, dk)[:, 0]
    p = np.einsum("nij,kj->nki", oMl[:, :3, :3], offsets) + oMl[:, None, :3, 3]
    tracker_M_root = np.linalg.inv(root_M_tracker)
    m = p @ tracker_M_root[:3, :3].T + tracker_M_root[:3, 3]
    return PointSet(rig.joint_names, markers, np.asarray(q, dtype=float), m + rng.normal(0, sigma, m.shape) if sigma else m)


DEFAULT_TRACKER = np.array([[-1.0, 0.0, 0.0, 2.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.5], [0.0, 0.0, 0.0, 1.0]])
"""The simulated tracker without ``measurement.tracker``: 2 m along the base's x, 0.5 m up, facing it (yaw pi)."""


def sample_poses(rig: Rig, n: int, rng: np.random.Generator, dk: np.ndarray | None = None) -> np.ndarray:
    """(n, n_joints) poses uniform in the sampling ranges (the tracker's line of sight is not modelled)."""
    lo, hi = rig.sampling_ranges.T
    return rng.uniform(lo, hi, (n, len(lo)))


def simulate_set(rig: Rig, q: np.ndarray, dk: np.ndarray, rng: np.random.Generator, noise: bool = True
                 ) -> tuple[PointSet, dict]:
    """The actual robot's markers seen by the tracker ``measurement.tracker`` (default :data:`DEFAULT_TRACKER`) at
    the setup's offsets, with the setup's ``sigma`` per coordinate when ``noise``.

    Returns:
        The set, and its truth: ``root_M_tracker`` (4, 4), ``offsets`` {marker: [x, y, z]} [m], ``noise``.
    """
    opts = options(rig)
    M = placement(rig, "tracker", DEFAULT_TRACKER)
    data = simulate(rig, q, dk, M, opts.offsets, rng, opts.sigma if noise else 0.0)
    truth = {"root_M_tracker": M.tolist(), "offsets": {m: o.tolist() for m, o in zip(opts.markers, opts.offsets)},
             "noise": f"gauss:{opts.sigma:g}" if noise else "none"}
    return data, truth
