"""A ball on the flange placed by hand in sockets of a fixture (MUKCa's method).

Only joint values are recorded. The ball's forward-kinematics position must be
the same for every pose in one socket, and the two sockets of a pair must be
a known distance apart.

File: header ``<joint columns>,placement,socket``, one row per pose
(:mod:`calib.measurements.table_file`). ``placement`` and ``socket`` are labels;
a socket is identified by both, since each placement of the fixture puts its
sockets elsewhere.

Setup::

    [measurement]
    kind = "sockets"
    point_link = "ball_link"            # its origin sits in the sockets
    distances = [["0", "1", 0.050]]     # socket pairs of one placement [m]
    sigma = 0.0002                      # [m] per coordinate (optional)
    distance_sigma = 0.0002             # [m] of a known distance (optional; default: sigma)
    sockets = { p1 = { "0" = [0.5, 0.0, 0.3], "1" = [0.5, 0.05, 0.3] } }  # simulation only: planned centres [m]

Unknowns: the robot errors ``dk`` and, per socket and placement, its centre
``c`` (3 nuisance coordinates, in the URDF root frame [m]).

Residuals, ``e = measured - predicted``:

* per pose, ``c_s - p_i(dk)`` (3,): the socket centre minus the ball;
* per placement and pair, ``(sigma / distance_sigma) (d - ||c_a - c_b||)``: weighed so that a distance known to
  ``distance_sigma`` [m] counts as a coordinate measured to ``sigma``.

Gauge: the centres absorb any rigid motion of the robot's base, so the six
errors of the origins up to the first movable joint are not identifiable; :data:`GAUGE`
names them for the base-parameter selection (:mod:`calib.analysis.gauge`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.measurements.records import PoseRecords
from calib.errors import MeasurementFileError, SetupError
from calib.measurements.kinds import ik
from calib.measurements.kinds.base import Nuisance, check_table_keys, gauss_newton_nuisance
from calib.measurements.kinds.instrument import default_sockets, setup_sockets
from calib.measurements.table_file import read_table, table_csv
from calib.measurements.units import check_setup_lengths
from calib.model.rig import Rig
from calib.measurements.kinds.marks import PAIRED, Marker, Model, SceneOptions, Spheres, View, node_label, root_view

NAME = "sockets"
MEASURED = "the ball positions"
"""What the kind measures, in messages (``calib analyze``: "moves the ball positions like ...")."""
CHAIN_END = "point_link"
"""The ``[measurement]`` key that names the link the ball is fixed to: the end of the chain."""
GAUGE = "base"
"""The nuisance parameters absorb a rigid motion of the base: the errors of every origin up to the first
movable joint's are the gauge (:func:`calib.analysis.gauge.gauge_names`)."""
DEFAULT_SELECTION = "base"
"""The gauge fixed and a base set of the rest (the MUKCa figures of docs/real-data.md)."""
DEFAULT_SIGMA = 0.0002
_KEYS = ("point_link", "distances", "sigma", "distance_sigma", "sockets")
STARTER = """sigma = 0.0002                          # ball-centre noise per coordinate [m]
distances = [["0", "1", 0.100]]         # known distances between sockets of one placement [m] (measure yours):
                                        # without one, nothing sees the arm's scale
# sockets = { p1 = { "0" = [0.5, 0.0, 0.3], "1" = [0.5, 0.1, 0.3] } }  # planned centres [m] (calib poses, simulate)"""
"""``calib init --kind sockets``: the kind's keys after its measured link, with comments."""


@dataclass(frozen=True)
class SocketOptions:
    """The kind's setup keys.

    Attributes:
        distances: ``(socket_a, socket_b, distance [m])`` per known pair.
        sigma: Noise standard deviation per coordinate [m].
        distance_sigma: Standard deviation of a known distance [m] (the fixture's tolerance); None = ``sigma``.
    """

    distances: tuple[tuple[str, str, float], ...] = ()
    sigma: float = DEFAULT_SIGMA
    distance_sigma: float | None = None

    @property
    def distance_weight(self) -> float:
        """``sigma / distance_sigma``: the distance rows' weight relative to the coordinates'."""
        return 1.0 if self.distance_sigma is None else self.sigma / self.distance_sigma


def options(rig: Rig) -> SocketOptions:
    """Parse the ``[measurement]`` keys of a sockets setup.

    Raises:
        SetupError: an unknown key, a malformed ``distances`` entry or a non-positive ``sigma``.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    table, path = rig.setup.measurement.options, rig.setup.path
    check_table_keys(rig.setup.measurement, _KEYS, path)  # the registry's check, with its did-you-mean
    pairs = []
    given = table.get("distances", [])
    if not isinstance(given, list):
        raise SetupError(f"'{where}.distances' must be a list of [\"socket_a\", \"socket_b\", distance_m], not "
                         f"{given!r}.", path=path, key=f"{where}.distances",
                         hint='For example distances = [["0", "1", 0.05]].')
    for i, entry in enumerate(given):
        ok = (isinstance(entry, list) and len(entry) == 3 and all(isinstance(v, str) for v in entry[:2])
              and isinstance(entry[2], (int, float)) and not isinstance(entry[2], bool) and entry[2] > 0)
        if not ok or entry[0] == entry[1]:
            raise SetupError(f"'{where}.distances[{i}]' must be [\"socket_a\", \"socket_b\", distance_m] with two "
                             f"different socket labels and a positive distance, not {entry!r}.", path=path,
                             key=f"{where}.distances")
        check_setup_lengths([entry[2]], path, f"{where}.distances")
        pairs.append((entry[0], entry[1], float(entry[2])))
    sigma = table.get("sigma", DEFAULT_SIGMA)
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not (0 < sigma < 0.1) or not math.isfinite(sigma):
        raise SetupError(f"'{where}.sigma' must be a positive number of metres below 0.1, not {sigma!r}.",
                         path=path, key=f"{where}.sigma")
    distance_sigma = table.get("distance_sigma")
    if distance_sigma is not None and (isinstance(distance_sigma, bool) or not isinstance(distance_sigma, (int, float))
                                       or not (0 < distance_sigma < 0.1) or not math.isfinite(distance_sigma)):
        raise SetupError(f"'{where}.distance_sigma' must be a positive number of metres below 0.1, not "
                         f"{distance_sigma!r}.", path=path, key=f"{where}.distance_sigma")
    return SocketOptions(tuple(pairs), float(sigma), None if distance_sigma is None else float(distance_sigma))


@dataclass(frozen=True)
class SocketSet(PoseRecords):
    """Joint values of poses with the ball in a socket.

    Attributes:
        joint_names: Column names of ``q``.
        q: (n, n_joints) joint values [rad or m].
        placement: (n,) placement label of each pose.
        socket: (n,) socket label of each pose.
        source: The file the set was read from, if any.
        lines: (n,) line of each pose in ``source`` (0 when not from a file).
    """

    joint_names: tuple[str, ...]
    q: np.ndarray
    placement: np.ndarray
    socket: np.ndarray
    source: Path | None = None
    lines: np.ndarray | None = None

    PER_POSE = ("q", "placement", "socket", "lines")

    @property
    def placements(self) -> tuple[str, ...]:
        """Placement labels in order of first appearance."""
        return tuple(dict.fromkeys(self.placement.tolist()))

    def of_placements(self, labels) -> "SocketSet":
        """The poses of the placements ``labels``."""
        return self.subset(np.isin(self.placement, list(labels)))

    def to_csv(self, comments: tuple[str, ...] = ()) -> str:
        return table_csv(self.joint_names, self.q, {}, {"placement": self.placement, "socket": self.socket}, comments)


DATA = SocketSet


def read(path: str | Path, rig: Rig) -> SocketSet:
    """Read a sockets file for ``rig`` (header ``<joints>,placement,socket``).

    Raises:
        MeasurementFileError: see :func:`calib.measurements.table_file.read_table`; also a socket
            with a single pose (it cannot show any inconsistency) and a placement with a single socket
            when the setup gives distances (its scale is unknown).
    """
    table = read_table(path, rig, (), ("placement", "socket"))
    data = SocketSet(rig.joint_names, table.q, table.labels["placement"], table.labels["socket"], table.path,
                     table.lines)
    check(data, rig)
    return data


def check(data: SocketSet, rig: Rig) -> None:
    """Refuse a socket with one pose, a placement with one socket when distances are given, and a distance
    between sockets that the data does not hold."""
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    opts = options(rig)
    for placement in data.placements:
        here = data.placement == placement
        sockets = dict.fromkeys(data.socket[here].tolist())
        for s in sockets:
            rows = np.flatnonzero(here & (data.socket == s))
            if len(rows) < 2:
                raise MeasurementFileError(f"socket '{s}' of placement '{placement}' has a single pose: its centre "
                                           "would fit it exactly.", path=data.source, line=int(data.lines[rows[0]]),
                                           column="socket", hint="Record several poses per socket, or drop this one.")
        if opts.distances and len(sockets) < 2:
            row = np.flatnonzero(here)[0]
            raise MeasurementFileError(f"placement '{placement}' has a single socket ('{next(iter(sockets))}'); the "
                                       "setup's distances need both sockets of a pair.", path=data.source,
                                       line=int(data.lines[row]), column="placement",
                                       hint="Record poses in the other socket too, or drop the placement.")
    known = set(data.socket.tolist())
    for i, (a, b, _) in enumerate(opts.distances):
        unknown = [label for label in (a, b) if label not in known]
        if unknown:
            raise SetupError(f"'{where}.distances[{i}]' names socket '{unknown[0]}', which no pose of "
                             f"{data.source or 'the data'} is in: the scale constraint would be lost.",
                             path=rig.setup.path, key=f"{where}.distances",
                             hint=f"The data's sockets: {', '.join(sorted(known))}.")


class SocketObservation:
    """Ball positions against socket centres, and the pairs' distances."""

    def __init__(self, rig: Rig, data: SocketSet, with_distances: bool = True) -> None:
        self.rig, self.data = rig, data
        self.options = options(rig)
        keys = list(zip(data.placement.tolist(), data.socket.tolist()))
        self.groups = tuple(dict.fromkeys(keys))
        index = {g: i for i, g in enumerate(self.groups)}
        self.group = np.fromiter(map(index.__getitem__, keys), dtype=int, count=len(keys))  # (n,)
        pairs = []
        if with_distances:
            for placement in data.placements:
                for a, b, d in self.options.distances:
                    if (placement, a) in index and (placement, b) in index:
                        pairs.append((index[(placement, a)], index[(placement, b)], d))
        self.pairs = tuple(pairs)
        self.n_data = 3 * len(data) + len(self.pairs)
        self.sigma = self.options.sigma
        self._pair_index = np.array([(a, b) for a, b, _ in self.pairs], dtype=int).reshape(-1, 2)
        self._indicator = (self.group[None, :] == np.arange(len(self.groups))[:, None]).astype(float)  # (groups, n)
        self._counts = self._indicator.sum(axis=1)
        self._count_block = np.diag(np.repeat(self._counts, 3))  # the centres' block of JᵀJ without the pairs
        self._pair_distance = np.array([d for _, _, d in self.pairs], dtype=float)
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @functools.cached_property
    def _centre_entries(self) -> tuple[np.ndarray, np.ndarray]:
        """The rows and columns of the Jacobian's constant entries, the -1 of each centre on its poses' rows (only
        :meth:`evaluate` builds the tall Jacobian; the estimators' normal equations do not)."""
        n, p = len(self.data), len(self.rig.parameters)
        return np.arange(3 * n), p + 3 * np.repeat(self.group, 3) + np.tile(np.arange(3), n)

    @functools.cached_property
    def nuisance(self) -> Nuisance:
        """The socket centres, started at the mean ball position of each socket on the nominal robot."""
        names, groups = [], {}
        for g, (placement, socket) in enumerate(self.groups):
            groups[f"socket.{placement}.{socket}"] = (3 * g, 3 * g + 3)
            names += [f"socket.{placement}.{socket}.{c}" for c in "xyz"]
        p, _ = self._kinematics(np.zeros(len(self.rig.parameters)))
        return Nuisance(tuple(names), ("m",) * len(names), self._means(p).ravel(), groups)

    def points(self, dk: np.ndarray) -> np.ndarray:
        """(n, 3) ball positions in the root frame [m]."""
        if self._last is not None and np.array_equal(self._last[0], dk):
            return self._last[1]
        return self.rig.model.tool_placements(self.data.q, dk)[:, 0, :3, 3]

    def _kinematics(self, dk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) ball positions and the (n, 6, p) joint Jacobian of their link, kept for the last ``dk``."""
        dk = np.asarray(dk, dtype=float)
        if self._last is None or not np.array_equal(self._last[0], dk):
            oMf, J_joint = self.rig.model.tool_placements_and_joint_jacobian(self.data.q, dk)
            self._last = (dk.copy(), np.ascontiguousarray(oMf[:, 0, :3, 3]), J_joint)
        return self._last[1], self._last[2]

    def _means(self, p: np.ndarray) -> np.ndarray:
        counts = np.bincount(self.group, minlength=len(self.groups))[:, None]
        sums = np.stack([np.bincount(self.group, weights=p[:, i], minlength=len(self.groups)) for i in range(3)], 1)
        return sums / counts

    def _ball_jacobian(self, p: np.ndarray, J_joint: np.ndarray, out: np.ndarray) -> None:
        """``out`` (n, 3, p) ``d p / d dk = v_O + w x p`` of the ball positions ``p`` (n, 3)."""
        v, w = J_joint[:, :3], J_joint[:, 3:]
        for i, (j, k) in enumerate(((1, 2), (2, 0), (0, 1))):  # (w x p)_i = w_j p_k - w_k p_j
            np.add(v[:, i], w[:, j] * p[:, k, None], out=out[:, i])
            out[:, i] -= w[:, k] * p[:, j, None]

    def _pair_rows(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per pair: its residual ``w (d - ||c_a - c_b||)``, ``w u`` (pairs, 3) with ``u`` the unit vector from
        ``c_b`` to ``c_a``, and the groups ``a``, ``b``; ``w = sigma / distance_sigma``."""
        a, b = self._pair_index.T
        delta = c[a] - c[b]
        norm = np.linalg.norm(delta, axis=1)
        w = self.options.distance_weight
        return w * (self._pair_distance - norm), w * delta / norm[:, None], a, b

    def evaluate(self, dk: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``e`` (3n + pairs,) and ``J`` (3n + pairs, p + 3 groups) at ``(dk, nu)``."""
        p, J_joint = self._kinematics(dk)
        c = np.asarray(nu, dtype=float).reshape(-1, 3)
        n, n_dk = len(p), J_joint.shape[-1]
        J = np.zeros((self.n_data, n_dk + 3 * len(self.groups)))
        J[self._centre_entries] = -1.0
        self._ball_jacobian(p, J_joint, J[: 3 * n].reshape(n, 3, -1)[:, :, :n_dk])  # written in place
        e = np.empty(self.n_data)
        e[: 3 * n] = (c[self.group] - p).ravel()
        if len(self.pairs):
            e[3 * n:], u, a, b = self._pair_rows(c)
            rows = 3 * n + np.arange(len(self.pairs))[:, None]
            J[rows, n_dk + 3 * a[:, None] + np.arange(3)] = u
            J[rows, n_dk + 3 * b[:, None] + np.arange(3)] = -u
        return e, J

    def residual(self, dk: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """``e`` (3n + pairs,) at ``(dk, nu)``, as :meth:`evaluate`'s, without the Jacobian."""
        c = np.asarray(nu, dtype=float).reshape(-1, 3)
        p = self.points(dk)
        e = np.empty(self.n_data)
        e[: 3 * len(p)] = (c[self.group] - p).ravel()
        if len(self.pairs):
            e[3 * len(p):] = self._pair_rows(c)[0]
        return e

    def normal_equations(self, dk: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``e`` (3n + pairs,), ``JᵀJ`` and ``Jᵀe`` ((p + 3 groups) square and long) at ``(dk, nu)``.

        The same as from :meth:`evaluate`'s ``J``, without building it: a centre's columns are ``-I`` on
        its own poses' rows (plus the pairs' rows), so its blocks of ``JᵀJ`` are counts and per-socket
        sums of the ball Jacobian ``D`` (3n, p); only ``DᵀD`` is a dense product.
        """
        p, J_joint = self._kinematics(dk)
        c = np.asarray(nu, dtype=float).reshape(-1, 3)
        n, n_dk, g = len(p), J_joint.shape[-1], len(self.groups)
        D = np.empty((n, 3, n_dk))
        self._ball_jacobian(p, J_joint, D)
        r = c[self.group] - p  # (n, 3)
        e = np.empty(self.n_data)
        e[: 3 * n] = r.ravel()
        H = np.empty((n_dk + 3 * g, n_dk + 3 * g))
        Dr = D.reshape(3 * n, n_dk)
        H[:n_dk, :n_dk] = Dr.T @ Dr
        sums = (self._indicator @ D.reshape(n, 3 * n_dk)).reshape(3 * g, n_dk)  # per socket and axis
        H[n_dk:, :n_dk] = -sums
        H[:n_dk, n_dk:] = -sums.T
        H[n_dk:, n_dk:] = self._count_block
        grad = np.empty(n_dk + 3 * g)
        grad[:n_dk] = Dr.T @ e[: 3 * n]
        grad[n_dk:] = -(self._indicator @ r).ravel()
        if len(self.pairs):  # the pairs' rows: w u on c_a, -w u on c_b (U, pairs x 3 groups)
            e_pair, u, a, b = self._pair_rows(c)
            e[3 * n:] = e_pair
            U = np.zeros((len(self.pairs), g, 3))
            U[np.arange(len(self.pairs)), a] = u
            U[np.arange(len(self.pairs)), b] = -u
            U = U.reshape(len(self.pairs), 3 * g)
            H[n_dk:, n_dk:] += U.T @ U
            grad[n_dk:] += U.T @ e_pair
        return e, H, grad

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        """(n, 3) socket centre minus ball position per pose [m] (distance rows left out)."""
        return e[: 3 * len(self.data)].reshape(-1, 3)

    def fit_nuisance(self, dk: np.ndarray) -> np.ndarray:
        """(3 groups,) centres that best fit the data (with the distances) for fixed ``dk``."""
        start = self._means(self.points(dk)).ravel()
        return gauss_newton_nuisance(self, dk, start) if self.pairs else start


def held_out_indices(data: SocketSet, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """Sorted pose indices of whole placements, about ``fraction`` of the placements (at least one, not all).

    A held-out placement's socket centres are re-estimated with the calibrated kinematics fixed, so its poses
    must not be split between calibration and testing.
    """
    labels = list(data.placements)
    n = min(max(1, int(round(fraction * len(labels)))), len(labels) - 1) if fraction > 0 else 0
    chosen = [labels[i] for i in rng.permutation(len(labels))[:n]]
    return np.flatnonzero(np.isin(data.placement, chosen))


def observe(rig: Rig, data: SocketSet) -> SocketObservation:
    return SocketObservation(rig, data)



def view(models: tuple[Model, ...], data: SocketSet, options: SceneOptions, fitted, simulated_seed=None) -> View:
    """The forward-kinematics ``point_link`` position of every pose, coloured by placement and socket, and the
    socket centres (larger, translucent, same colour), root frame; the current pose's point moves.

    Args:
        models: The models; the last is drawn.
        data: The sockets data set.
        options: Sizes and colours.
        fitted: ``fitted()`` is the drawn model's socket centres (the results' where they hold them, else fitted).
        simulated_seed: The seed when ``data`` were simulated, for the summary.
    """
    model, geo = models[-1], fitted()
    obs = SocketObservation(model.rig, data)
    p = obs.points(model.dk)
    marks, errors, places = [], [], data.placements
    for g, (place, sock) in enumerate(obs.groups):
        pair = places.index(place) % 6
        socks = list(dict.fromkeys(data.socket[data.placement == place].tolist()))
        color = PAIRED[2 * pair + socks.index(sock) % 2]
        at = obs.group == g
        centre = geo.centres[(place, sock)]
        errors.append(p[at] - centre)
        path = f"sockets/{node_label(place)}/{node_label(sock)}"
        marks.append(Spheres(f"{path}/points", p[at], options.point_radius, color))
        marks.append(Spheres(f"{path}/centre", centre[None], options.centre_radius, color, opacity=0.4))
    marks.append(Marker("sockets/current", p, 1.6 * options.point_radius, options.palette.error))
    errors = np.concatenate(errors)
    rms = float(np.sqrt(np.mean(np.sum(errors**2, axis=-1))))
    return root_view(NAME, models, data, marks, rms, geo, "RMS distance of the FK points to their socket centre",
                     "FK points and socket centres by placement and socket (ColorBrewer Paired); current pose "
                     f"#{options.palette.error:06x}", simulated_seed=simulated_seed)


@dataclass(frozen=True)
class PlacementFigures:
    """Held-out figures of one placement, for one robot model.

    Attributes:
        placement: The label.
        poses: Number of poses.
        consistency_rms: RMS distance of the ball positions to their socket's centre [m].
        distance_errors: ``| ||c_a - c_b|| - d |`` per known pair present [m].
    """

    placement: str
    poses: int
    consistency_rms: float
    distance_errors: tuple[float, ...]

    @property
    def distance_error(self) -> float:
        """The largest of :attr:`distance_errors` [m] (nan without a pair)."""
        return max(self.distance_errors) if self.distance_errors else float("nan")


def evaluate_placements(rig: Rig, data: SocketSet, dk: np.ndarray) -> tuple[PlacementFigures, ...]:
    """Held-out figures per placement, the robot errors ``dk`` fixed.

    Each socket's centre is re-estimated as the mean of its ball positions (the
    least-squares centre of the position residuals alone: the known distance is
    not imposed, so that it can be checked).
    """
    out = []
    for placement in data.placements:
        part = data.of_placements([placement])
        obs = SocketObservation(rig, part, with_distances=False)
        p = obs.points(np.asarray(dk, dtype=float))
        c = obs._means(p)
        rms = float(np.sqrt(np.mean(np.sum((p - c[obs.group]) ** 2, axis=1))))
        index = {g[1]: i for i, g in enumerate(obs.groups)}
        errors = tuple(abs(float(np.linalg.norm(c[index[a]] - c[index[b]])) - d)
                       for a, b, d in obs.options.distances if a in index and b in index)
        out.append(PlacementFigures(placement, len(part), rms, errors))
    return tuple(out)


def simulate(rig: Rig, dk: np.ndarray, centres: dict[tuple[str, str], np.ndarray], poses_per_socket: int,
             rng: np.random.Generator, sigma: float = 0.0, spread: float = 0.6, joints: tuple[int, ...] = (0, 1, 3)
             ) -> SocketSet:
    """Poses of the actual robot with its ball in the given sockets, by moving three joints of random poses.

    Each pose starts from joint values drawn ``spread`` [rad] wide about a seed configuration per socket (the
    closest to the centre of 500 random draws in the sampling ranges); Newton's method on three joints then
    brings the ball to the socket centre, plus Gaussian noise ``sigma`` [m] per coordinate (the hand
    placement). Poses that do not converge to 1e-12 m within the joint limits are drawn again, up to
    ``50 · poses_per_socket`` times.

    Raises:
        ValueError: a socket the arm does not reach often enough from its seed.

    Args:
        rig: The rig (kind sockets).
        dk: (p,) the actual robot's errors [m, rad].
        centres: ``{(placement, socket): (3,) centre in the root frame [m]}``.
        poses_per_socket: Poses per socket.
        rng: The only source of randomness.
        sigma: Placement noise per coordinate [m].
        spread: Width of the draw about each socket's random configuration [rad or m].
        joints: The three columns of ``q`` that Newton's method moves.
    """
    lo, hi = rig.sampling_ranges.T
    cols = list(joints)
    q_all, placement, socket = [], [], []
    for (place, name), centre in centres.items():
        draws = rng.uniform(lo, hi, (500, len(lo)))
        seed_q = draws[np.argmin(np.linalg.norm(rig.model.tool_placements(draws, dk)[:, 0, :3, 3] - centre, axis=1))]
        found, attempts = 0, 0
        while found < poses_per_socket:
            attempts += 1
            if attempts > 50 * poses_per_socket:
                raise ValueError(f"socket {name!r} of placement {place!r} is out of reach from its seed")
            q = np.clip(seed_q + rng.uniform(-spread / 2, spread / 2, len(lo)), lo, hi)
            target = np.asarray(centre, dtype=float) + (rng.normal(0, sigma, 3) if sigma else 0.0)
            q = _reach(rig, dk, q, target, cols)
            if q is not None and np.all((q >= lo) & (q <= hi)):
                q_all.append(q)
                placement.append(place)
                socket.append(name)
                found += 1
    return SocketSet(rig.joint_names, np.array(q_all), np.array(placement), np.array(socket))


def _reach(rig: Rig, dk: np.ndarray, q: np.ndarray, target: np.ndarray, cols: list[int]) -> np.ndarray | None:
    """Joint values with the ball at ``target`` (Newton on ``cols``, finite-difference Jacobian), or None."""
    q = q.copy()

    def ball(qq: np.ndarray) -> np.ndarray:
        return rig.model.tool_placements(qq[None], dk)[0, 0, :3, 3]

    for _ in range(30):
        gap = ball(q) - target
        if np.linalg.norm(gap) < 1e-12:
            return q
        J = np.empty((3, 3))
        for k, c in enumerate(cols):
            h = np.zeros(len(q))
            h[c] = 1e-7
            J[:, k] = (ball(q + h) - ball(q - h)) / 2e-7
        if abs(np.linalg.det(J)) < 1e-9:
            return None
        q[cols] -= np.linalg.solve(J, gap)
    return None


def unseen_fix(rig: Rig, data=None, directions: tuple = ()) -> str:
    """What a sockets set can add to see a direction it does not (the rank rule's hint): a known distance, which
    sees the arm's scale (the sockets' centres alone do not)."""
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    return (f"a known distance between two sockets of one placement ({where}.distances = [[\"0\", \"1\", 0.100]], "
            "the fixture's, measured), which sees the arm's scale")


def planned_sockets(rig: Rig) -> dict[tuple[str, str], np.ndarray]:
    """``{(placement, socket): centre (3,) [m]}``: ``measurement.sockets``, else
    :func:`calib.measurements.kinds.instrument.default_sockets` for the setup's first distance pair."""
    given = setup_sockets(rig)
    if given is not None:
        return given
    distances = options(rig).distances
    return default_sockets(rig, distances[0] if distances else None)


def _check_planned_distances(rig: Rig, planned: dict[tuple[str, str], np.ndarray]) -> None:
    """Refuse planned centres that contradict a known distance: a simulated fixture is the setup's truth.

    Two planned sockets of one placement named by a ``distances`` pair must lie that distance apart, within the
    distance's σ (``distance_sigma``, else ``sigma``) [m]; the default centres are placed so.

    Raises:
        SetupError: a pair farther from its known distance than that, naming ``measurement.sockets``.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    opts = options(rig)
    tolerance = opts.sigma if opts.distance_sigma is None else opts.distance_sigma
    for place in dict.fromkeys(p for p, _ in planned):
        for a, b, d in opts.distances:
            if (place, a) in planned and (place, b) in planned:
                gap = float(np.linalg.norm(np.asarray(planned[(place, a)]) - np.asarray(planned[(place, b)])))
                if abs(gap - d) > tolerance:
                    raise SetupError(
                        f"sockets '{a}' and '{b}' of placement '{place}' are planned {gap:.4f} m apart, where "
                        f"{where}.distances says {d:g} m: the simulated fixture would contradict the distance the "
                        f"calibration imposes.", path=rig.setup.path, key=f"{where}.sockets",
                        hint=f"Plan them {d:g} m apart (within {tolerance:g} m), or correct {where}.distances.")


def _ball_gap(rig: Rig, dk: np.ndarray, targets: np.ndarray):
    """The residual of :mod:`calib.measurements.kinds.ik`: ball minus ``targets`` (n, 3) (rows of the batch)."""
    def gap(q: np.ndarray, rows: np.ndarray) -> np.ndarray:
        return rig.model.tool_placements(q, dk)[:, 0, :3, 3] - targets[rows]
    return gap


def sample_poses(rig: Rig, n: int, rng: np.random.Generator, dk: np.ndarray | None = None) -> np.ndarray:
    """(n, n_joints) poses with the ball (of the actual robot ``dk``, else the nominal one) in the planned sockets,
    round robin over them, by inverse kinematics from random starts (spread orientations).

    Raises:
        SetupError: fewer than two poses per socket, or a socket out of reach.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    planned = planned_sockets(rig)
    default = setup_sockets(rig) is None  # calib's placement (instrument.default_sockets), not the user's
    whose = "the default " if default else ""
    give = (f"Give {where}.sockets = {{ PLACEMENT = {{ SOCKET = [x, y, z], ... }} }} within the arm's reach "
            "(`calib show` displays the rig)." if default else None)
    if n < 2 * len(planned):
        raise SetupError(f"{n} poses give a socket fewer than two poses: the {len(planned)} planned sockets need at "
                         f"least {2 * len(planned)}.", path=rig.setup.path, key=f"{where}.sockets")
    dk = np.zeros(len(rig.parameters)) if dk is None else np.asarray(dk, dtype=float)
    keys, centres = list(planned), np.array(list(planned.values()))
    placements = rig.actual_placements(dk)
    span = np.ptp(rig.sampling_ranges, axis=1)
    reach = float(np.linalg.norm(placements[:, :3, 3], axis=1).sum()) + float(sum(
        w for o, w in zip((o for o in rig.origins if o.motion != "fixed"), span) if o.motion == "prismatic"))
    for k, c in enumerate(centres):
        if np.linalg.norm(c - placements[0, :3, 3]) > reach:
            raise SetupError(f"{whose}socket '{keys[k][1]}' of placement '{keys[k][0]}' at {c.tolist()} m is out of "
                             f"reach: farther from the base than the arm's {reach:.3f} m of links.", path=rig.setup.path,
                             key=f"{where}.sockets", hint=give or "Move it within the arm's reach.")

    def residual(q: np.ndarray, targets: np.ndarray) -> np.ndarray:
        return rig.model.tool_placements(q, dk)[:, 0, :3, 3] - centres[targets]

    q, _ = ik.reach_targets(rig, residual, len(keys), n, rng,
                            lambda k: f"{whose}socket '{keys[k][1]}' of placement '{keys[k][0]}' at "
                                      f"{centres[k].tolist()} m" + (" (calib's, as the setup gives no "
                                                                    f"{where}.sockets)" if default else ""),
                            f"{where}.sockets", hint=give)
    return q


def simulate_set(rig: Rig, q: np.ndarray, dk: np.ndarray, rng: np.random.Generator, noise: bool = True
                 ) -> tuple[SocketSet, dict]:
    """Each pose in its nearest planned socket (the actual robot's ball), moved to the centre plus the setup's
    ``sigma`` per coordinate (the hand placement) when ``noise``.

    Returns:
        The set, and its truth: ``socket_centres`` {"placement.socket": [x, y, z]} [m] in the chain's base
        frame, ``noise``.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    planned = planned_sockets(rig)
    _check_planned_distances(rig, planned)
    keys, centres = list(planned), np.array(list(planned.values()))
    ball = rig.model.tool_placements(q, dk)[:, 0, :3, 3]
    nearest = np.argmin(np.linalg.norm(ball[:, None] - centres[None], axis=2), axis=1)
    q = np.array(q, dtype=float)
    if noise:
        targets = centres[nearest] + rng.normal(0, options(rig).sigma, (len(q), 3))
        q = ik.resolve(rig, _ball_gap(rig, dk, targets), q, "the noisy socket poses", f"{where}.sigma")
    data = SocketSet(rig.joint_names, q, np.array([keys[k][0] for k in nearest]),
                     np.array([keys[k][1] for k in nearest]))
    check(data, rig)
    truth = {"socket_centres": {f"{p}.{s}": c.tolist() for (p, s), c in planned.items()},
             "noise": f"gauss:{options(rig).sigma:g}" if noise else "none"}
    return data, truth
