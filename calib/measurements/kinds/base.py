"""What every measurement kind provides: an observation model over the robot's
error parameters and the kind's own nuisance parameters.

An :class:`Observation` binds a rig to a data set of one kind. Its unknowns are
``x = [dk; nu]``: the selected robot errors ``dk`` (p,) and the nuisance
parameters ``nu`` (k,) of the kind (socket centres, a tracker's pose, planes).
It returns the residual ``e = measured - predicted`` and ``J = d predicted / d x``,
so that a Gauss-Newton step solves ``J · step = e``, as for the laser spots.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from calib.errors import SetupError, suggest


@dataclass(frozen=True)
class Nuisance:
    """The nuisance parameters of one observation.

    Attributes:
        names: (k,) e.g. ``socket.frontleft.0.x``, ``tracker.alpha``, ``marker.m1.z``.
        units: (k,) ``"m"`` or ``"rad"``.
        initial: (k,) starting values [m, rad] (for the nominal robot).
        groups: ``{group name: (start, stop)}`` slices of related parameters
            (one socket centre, one tracker pose), for reports.
    """

    names: tuple[str, ...] = ()
    units: tuple[str, ...] = ()
    initial: np.ndarray = field(default_factory=lambda: np.zeros(0))
    groups: dict[str, tuple[int, int]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def is_length(self) -> np.ndarray:
        """(k,) bool: True for lengths [m]."""
        return np.array([u == "m" for u in self.units], dtype=bool)

    def scale(self, length: float, angle: float) -> np.ndarray:
        """(k,) ``length`` for lengths, ``angle`` for angles."""
        return np.where(self.is_length, length, angle)


class Observation(Protocol):
    """A rig and a data set of one kind, as the estimators see them.

    Attributes:
        rig: The rig.
        data: The data set.
        nuisance: The kind's nuisance parameters for this data set.
        n_data: Number of measurement residuals (rows of ``e`` without a prior).
        sigma: Noise standard deviation per residual [m] from the setup, or None.
    """

    rig: object
    data: object
    nuisance: Nuisance
    n_data: int

    def evaluate(self, dk: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``e`` (n_data,) and ``J`` (n_data, p + k) at ``(dk, nu)``."""

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        """The measurement rows of ``e``, in the kind's natural shape."""

    def fit_nuisance(self, dk: np.ndarray) -> np.ndarray:
        """(k,) the nuisance parameters that best explain the data for fixed robot errors ``dk``."""

    # Optional: ``normal_equations(dk, nu) -> (e, JᵀJ, Jᵀe)`` from the kind's own structure, without building
    # ``J`` (:meth:`calib.estimators.problem.Problem.normal_equations` uses it when present).


@dataclass(frozen=True)
class FileLayout:
    """The columns of a kind's measurement file besides the joint columns (a kind module's ``LAYOUT``).

    Attributes:
        columns: Exactly these columns, in any order (``("placement", "socket")``); or, when empty,
        per_item: for each item (a laser, a marker), its name followed by each of these suffixes
            (``("_y", "_z")``: ``l1_y,l1_z,l2_y,l2_z``).
        item: What an item is, for messages (``"laser"``).
    """

    columns: tuple[str, ...] = ()
    per_item: tuple[str, ...] = ()
    item: str = "item"

    def matches(self, names) -> bool:
        """True when ``names`` (a header's columns, the joints' left out) are this layout's."""
        names = set(names)
        if self.columns:
            return names == set(self.columns)
        items: dict[str, set[str]] = {}
        for name in names:
            suffix = next((s for s in self.per_item if name.endswith(s) and len(name) > len(s)), None)
            if suffix is None:
                return False
            items.setdefault(name[: -len(suffix)], set()).add(suffix)
        return bool(items) and all(found == set(self.per_item) for found in items.values())

    def describe(self) -> str:
        """The columns in words: ``<joints>,placement,socket`` or ``<joints>,<laser>_y,<laser>_z per laser``."""
        if self.columns:
            return f"<joints>,{','.join(self.columns)}"
        return f"<joints>,{','.join(f'<{self.item}>{s}' for s in self.per_item)} per {self.item}"


TABLE_KEYS = ("kind", "limit_tolerance")
"""The keys every ``[measurement]`` table may have, read by :mod:`calib.model.setup_file` whatever its kind."""


def check_table_keys(spec, known: tuple[str, ...], path=None, *, typos_only: bool = False) -> None:
    """Refuse a key of a set's ``[measurement]`` (or ``[measurement.NAME]``) table that its kind does not read.

    Args:
        spec: The set's :class:`~calib.model.setup_file.MeasurementSpec` (its ``options`` are the table's keys but
            ``kind`` and ``limit_tolerance``; the key naming the measured link is checked by the registry's
            ``check_chain_end``, not here).
        known: The kind's own keys (its module's ``_KEYS``).
        path: The setup file, for the message.
        typos_only: Refuse only a key close to a known one (a misspelling, named with its likely spelling).

    Raises:
        SetupError: naming the file and the key ``TABLE.KEY``, the closest known key when there is one, and every
            key the table may have.
    """
    candidates = (*TABLE_KEYS, *known)
    for key in spec.options:
        if key in known or key == spec.chain_end:
            continue
        close = suggest(key, candidates)
        if typos_only and not close:
            continue
        raise SetupError(f"unknown key '{spec.table}.{key}' for kind = \"{spec.kind}\".{close}", path=path,
                         key=f"{spec.table}.{key}", hint=f"Known keys in [{spec.table}]: {', '.join(candidates)}.")


def residual_of(observation: Observation, dk: np.ndarray, nu: np.ndarray, evaluated=None) -> np.ndarray:
    """(n_data,) ``e`` at ``(dk, nu)``: the observation's own ``residual`` when it has one (no Jacobian), else the
    rows of its ``evaluate`` (or of ``evaluated()``, a caller's cached evaluation at the same point)."""
    residual = getattr(observation, "residual", None)
    if residual is not None:
        return residual(dk, nu)
    e = evaluated() if evaluated is not None else observation.evaluate(dk, nu)[0]
    return e[: observation.n_data]


def scaled_normal_equations(observation: Observation, dk: np.ndarray, nu: np.ndarray,
                            scale: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """The cost ``e·e``, ``H = AᵀA`` and ``g = Aᵀe`` of ``A = J · diag(scale)`` (p + k,) at ``(dk, nu)``: from the
    observation's own ``normal_equations`` when it has one (without building ``J``), else from ``evaluate``; an
    observation of several sets gives its own sum (``scaled_normal_equations``: each set's structure kept)."""
    stacked = getattr(observation, "scaled_normal_equations", None)
    if stacked is not None:
        return stacked(dk, nu, scale)
    own = getattr(observation, "normal_equations", None)
    if own is None:
        e, J = observation.evaluate(dk, nu)
        A = J * scale
        return float(e @ e), A.T @ A, A.T @ e
    e, H, g = own(dk, nu)
    return float(e @ e), H * np.outer(scale, scale), g * scale


def pose_groups_of(observation: Observation, n_poses: int) -> list[np.ndarray]:
    """The rows of each pose, then the rows that belong to no single pose (a sockets placement's distances): the
    observation's own ``pose_groups`` (several sets: each set's poses in turn), else ``data_residual``'s rows
    split evenly over the ``n_poses`` poses."""
    own = getattr(observation, "pose_groups", None)
    if own is not None:
        return own()
    per_pose = observation.data_residual(np.zeros(observation.n_data)).size // n_poses
    groups = [np.arange(i * per_pose, (i + 1) * per_pose) for i in range(n_poses)]
    if observation.n_data > n_poses * per_pose:
        groups.append(np.arange(n_poses * per_pose, observation.n_data))
    return groups


def fixed_links_of(observation: Observation, nu: np.ndarray) -> list[tuple[str, str, np.ndarray]]:
    """``(name, parent link, (4, 4) placement)`` of each frame the observation's nuisance ``nu`` places on the robot
    (markers, a tracked tool frame, a touching point): its ``fixed_links``, or none."""
    own = getattr(observation, "fixed_links", None)
    return list(own(nu)) if own is not None else []


def reference_offset(observation: Observation) -> np.ndarray:
    """(3,) the measured point in the measured link [m]: the observation's ``reference_offset`` (a plane's
    touch point), else the link's origin."""
    return np.asarray(getattr(observation, "reference_offset", np.zeros(3)), dtype=float)


def noise_residual_of(observation: Observation, e: np.ndarray) -> np.ndarray:
    """The measurement rows of ``e`` in metres of equal noise, grouped as ``data_residual`` groups them: what σ is
    estimated from and outliers are measured in. The observation's own ``noise_residual`` (flush: the tilts kept
    weighed by ``sigma / sigma_angle``), else its ``data_residual`` (every row already in metres)."""
    own = getattr(observation, "noise_residual", None)
    return own(e) if own is not None else observation.data_residual(e)


def figures_of(observation: Observation, dk: np.ndarray, nu: np.ndarray) -> dict[str, float]:
    """The kind's own figures at ``(dk, nu)`` (``observation.figures(dk, nu).as_dict()``, its ``poses`` left out),
    else the RMS and largest per-pose residual length [mm]."""
    own = getattr(observation, "figures", None)
    if own is not None:
        doc = dict(own(dk, nu).as_dict())
        doc.pop("poses", None)
        return doc
    e, _ = observation.evaluate(dk, nu)
    distance = np.linalg.norm(np.asarray(observation.data_residual(e)).reshape(len(observation.data), -1), axis=1)
    return {"rms_mm": 1e3 * float(np.sqrt(np.mean(distance**2))), "max_mm": 1e3 * float(distance.max())}


def held_out_of(observation: Observation, test, observe) -> Observation:
    """The observation of held-out ``test``: the kind's ``held_out`` (its nuisance meaning the training's, e.g. a
    tracker's pose about the same reference), else ``observe(rig, test)`` (its own nuisance)."""
    own = getattr(observation, "held_out", None)
    return own(test) if own is not None else observe(observation.rig, test)


def held_out_scores_of(observation: Observation):
    """The kind's own held-out scores ``(test, dk, nu) -> {name: figures}`` (flush: transfer), or None."""
    return getattr(observation, "held_out_scores", None)


def plain_of(observation: Observation) -> Observation:
    """The kind's own observation under an added model (joint compliances, kinds/elastic.py), else itself."""
    return getattr(observation, "inner", observation)


def item_names_of(observation: Observation) -> tuple[str, ...]:
    """Names of the items of a pose (the beams of laser spots, the markers of a tracker), or ()."""
    return tuple(getattr(observation, "item_names", ()))


def gauss_newton_nuisance(observation: Observation, dk: np.ndarray, nu0: np.ndarray, iterations: int = 20,
                          tol: float = 1e-13) -> np.ndarray:
    """Least-squares ``nu`` for fixed ``dk``, by Gauss-Newton on the nuisance columns alone.

    Args:
        observation: The observation.
        dk: (p,) robot errors, held fixed [m, rad].
        nu0: (k,) starting point.
        iterations: At most this many steps.
        tol: Stop when the step norm falls below this [m, rad].
    """
    p, nu = len(dk), np.array(nu0, dtype=float)
    for _ in range(iterations):
        e, J = observation.evaluate(dk, nu)
        step = np.linalg.lstsq(J[:, p:], e, rcond=None)[0]
        nu += step
        if np.linalg.norm(step) < tol:
            break
    return nu


def small_rotation(R0: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R = R0 · Rx(a) · Ry(b) · Rz(c)`` and its derivatives, for angles kept small about a reference ``R0``.

    Args:
        R0: (3, 3) the reference rotation.
        angles: (3,) ``a, b, c`` [rad].

    Returns:
        R: (3, 3).
        dR: (3, 3, 3) ``dR[k] = dR / d angles[k]``.
    """
    a, b, c = (float(v) for v in angles)
    Rs = [_rot(0, a), _rot(1, b), _rot(2, c)]
    Ds = [Rs[i] @ _generator(i) for i in range(3)]
    R = R0 @ Rs[0] @ Rs[1] @ Rs[2]
    dR = np.stack([R0 @ Ds[0] @ Rs[1] @ Rs[2], R0 @ Rs[0] @ Ds[1] @ Rs[2], R0 @ Rs[0] @ Rs[1] @ Ds[2]])
    return R, dR


def _generator(i: int) -> np.ndarray:
    K = np.zeros((3, 3))
    j, k = (i + 1) % 3, (i + 2) % 3
    K[k, j], K[j, k] = 1.0, -1.0
    return K


def _rot(i: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    j, k = (i + 1) % 3, (i + 2) % 3
    R = np.eye(3)
    R[j, j], R[k, k], R[j, k], R[k, j] = c, c, -s, s
    return R


def vee(S: np.ndarray) -> np.ndarray:
    """(..., 3) the vector of (..., 3, 3) skew-symmetric matrices."""
    return np.stack([S[..., 2, 1], S[..., 0, 2], S[..., 1, 0]], axis=-1)
