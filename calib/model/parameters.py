"""The named geometric error parameters.

Every joint origin on the chain has six error parameters, named
``<joint>.<kind>`` with kind ``x, y, z, alpha, beta, theta``, for instance
``j2.alpha``. What they perturb is the selection's **error model**:

* ``"euler"`` (the paper's): the origin is ``Trans(x, y, z) · Rx(alpha) ·
  Ry(beta) · Rz(theta)`` and the errors are added to these six numbers.
* ``"local"`` (gimbal-free): the actual origin is ``N · Trans(dx, dy, dz) ·
  Rx(dalpha) · Ry(dbeta) · Rz(dtheta)``, N the nominal origin: a small rigid
  correction in the origin's own frame, composed on its right.

A :class:`ParameterSet` is an ordered selection of them: the order is the order
of the error vector ``dk``. Parameters are looked up by exact name through one
table, never by substring or position.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from calib.model.transforms import ORIGIN_KINDS

LENGTH_KINDS = ("x", "y", "z")
ANGLE_KINDS = ("alpha", "beta", "theta")
PAPER_SYMBOLS = {"x": "a", "y": "y", "z": "d", "alpha": "α", "beta": "β", "theta": "θ"}

ERROR_MODELS = ("euler", "local")
"""The two error models (see the module docstring and docs/model.md)."""

PAPER_ERROR_LENGTH = 0.010
"""Section V: every length error of the simulation [m]."""
PAPER_ERROR_ANGLE = np.deg2rad(1.0)
"""Section V: every angle error of the simulation [rad]."""


@dataclass(frozen=True)
class Parameter:
    """One error parameter of one joint origin.

    Attributes:
        name: ``<joint>.<kind>``, the key used everywhere (setup, results, CLI).
        joint: URDF joint whose origin it perturbs.
        kind: One of ``x, y, z, alpha, beta, theta``.
        origin: Index of that joint origin on the chain (0 = nearest the root).
        paper_index: The paper's index k of ``δk_k`` (1-34) when the selection
            is the paper's model, else None.
        symbol: A short label such as ``δa1`` or ``δθLM``.
    """

    name: str
    joint: str
    kind: str
    origin: int
    paper_index: int | None = None
    symbol: str = ""

    @property
    def unit(self) -> str:
        """``"m"`` for translations, ``"rad"`` for rotations."""
        return "m" if self.kind in LENGTH_KINDS else "rad"

    @property
    def slot(self) -> int:
        """Position of the kind in ``x, y, z, alpha, beta, theta``."""
        return ORIGIN_KINDS.index(self.kind)


@dataclass(frozen=True)
class ParameterSet:
    """An ordered selection of error parameters; the layout of ``dk``.

    Attributes:
        parameters: The parameters, in ``dk`` order.
        n_origins: Number of joint origins on the chain.
        error_model: ``"euler"`` (errors added to the paper's x, y, z, alpha,
            beta, theta of each origin) or ``"local"`` (a rigid correction on
            the right of each nominal origin); see the module docstring.
    """

    parameters: tuple[Parameter, ...]
    n_origins: int
    error_model: str = "euler"
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        index = {p.name: i for i, p in enumerate(self.parameters)}
        if len(index) != len(self.parameters):
            dupes = sorted({p.name for p in self.parameters if sum(q.name == p.name for q in self.parameters) > 1})
            raise ValueError(f"parameters selected twice: {', '.join(dupes)}")
        object.__setattr__(self, "_index", index)
        if self.error_model not in ERROR_MODELS:
            raise ValueError(f"error_model must be one of {ERROR_MODELS}, not {self.error_model!r}")

    def __len__(self) -> int:
        return len(self.parameters)

    def __iter__(self):
        return iter(self.parameters)

    def __getitem__(self, i: int) -> Parameter:
        return self.parameters[i]

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names in ``dk`` order."""
        return tuple(p.name for p in self.parameters)

    def index(self, name: str) -> int:
        """Position of ``name`` in ``dk``; KeyError if it is not selected."""
        return self._index[name]

    def __contains__(self, name: object) -> bool:
        return name in self._index

    @property
    def is_length(self) -> np.ndarray:
        """(p,) bool: True where the parameter is a length [m]."""
        return np.array([p.kind in LENGTH_KINDS for p in self.parameters], dtype=bool)

    def scale(self, length: float, angle: float) -> np.ndarray:
        """(p,) per-parameter scale: ``length`` [m] for lengths, ``angle`` [rad] for angles."""
        return np.where(self.is_length, length, angle)

    def paper_errors(self) -> np.ndarray:
        """(p,) the paper's Section V errors: 10 mm on lengths, 1 deg on angles."""
        return self.scale(PAPER_ERROR_LENGTH, PAPER_ERROR_ANGLE)

    def offsets(self, dk: np.ndarray) -> np.ndarray:
        """Scatter ``dk`` (p,) into per-origin offsets (n_origins, 6), in ``x, y, z, alpha, beta, theta``."""
        dk = np.asarray(dk, dtype=float)
        out = np.zeros((self.n_origins, 6))
        for p, value in zip(self.parameters, dk):
            out[p.origin, p.slot] = value
        return out

    def vector(self, values: dict[str, float]) -> np.ndarray:
        """(p,) ``dk`` from a ``{name: value}`` mapping; missing names are 0."""
        dk = np.zeros(len(self))
        for name, value in values.items():
            dk[self.index(name)] = value
        return dk


@functools.lru_cache(maxsize=4096)
def make_parameter(joint: str, kind: str, origin: int, label: str, paper_index: int | None = None) -> Parameter:
    """A :class:`Parameter` with its readable symbol (``δ`` + paper letter + origin label); the same arguments give
    the same (immutable) object: a selection made again, as a base set from its candidates, makes none anew."""
    return Parameter(name=f"{joint}.{kind}", joint=joint, kind=kind, origin=origin,
                     paper_index=paper_index, symbol=f"δ{PAPER_SYMBOLS[kind]}{label}")


def select(origin_joints: Sequence[str], kinds_per_origin: Sequence[Iterable[str]], labels: Sequence[str],
           paper: bool = False, error_model: str = "euler") -> ParameterSet:
    """Build a :class:`ParameterSet` in chain order.

    Args:
        origin_joints: The joint of each origin on the chain, root first.
        kinds_per_origin: For each origin, the kinds to estimate.
        labels: For each origin, its short label for symbols (``"1"``, ``"LM"``).
        paper: Number the parameters 1..p as the paper's ``δk`` indices.
        error_model: ``"euler"`` or ``"local"``.
    """
    params = []
    for i, (joint, kinds, label) in enumerate(zip(origin_joints, kinds_per_origin, labels)):
        for kind in ORIGIN_KINDS:
            if kind in set(kinds):
                params.append(make_parameter(joint, kind, i, label, len(params) + 1 if paper else None))
    return ParameterSet(tuple(params), len(origin_joints), error_model)


def from_names(names: Sequence[str], origin_joints: Sequence[str], labels: Sequence[str],
               error_model: str = "euler") -> ParameterSet:
    """Build a :class:`ParameterSet` in the given order from ``<joint>.<kind>`` names.

    Raises:
        KeyError: a name whose joint is not on the chain or whose kind is unknown;
            the message is the offending name.
    """
    where = {j: i for i, j in enumerate(origin_joints)}
    params = []
    for name in names:
        joint, _, kind = name.rpartition(".")
        if joint not in where or kind not in ORIGIN_KINDS:
            raise KeyError(name)
        params.append(make_parameter(joint, kind, where[joint], labels[where[joint]]))
    return ParameterSet(tuple(params), len(origin_joints), error_model)
