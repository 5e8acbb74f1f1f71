"""Base parameters: a largest identifiable subset of a parameter selection,
the null-space directions it leaves out, and the setup file that selects it.

The generic model puts all six parameters on every joint origin. For a
revolute joint about its z axis, a translation along that axis and a rotation
about it commute with the joint's motion, so they can sit in the origin before
the joint or be re-expressed in the origin after it: two redundancies per
revolute joint (Hayati; Everett et al.), which is why MyBot's 8 origins x 6 =
48 parameters reduce to ``4R + 2P + 6 = 34``. The measurement cannot see
those directions; a base set drops one parameter per direction.

Two selection rules, both on the unit-scaled Jacobian ``A``:

* ``"qr"``: QR with column pivoting (LAPACK ``geqp3``). It keeps the ``rank``
  columns it pivots first: the best-conditioned choice, but which member of a
  redundant pair it keeps depends on the poses.
* ``"ordered"``: unpivoted QR of the columns in a preference order; a column
  is kept when its distance from the span of the earlier ones
  (``|R_kk|``) is above the rank tolerance. The default order keeps the
  Denavit-Hartenberg kinds (x, z, alpha, theta) first, then beta, then y,
  each in chain order, and the parameters of fixed joints inside the chain
  (a flange) last: the rule behind the paper's own 34 parameters, and one
  that does not depend on the poses.

Each redundant parameter ``d`` gives one null direction: ``A_d = A_B β``
with ``B`` the base, so ``e_d - Σ β_b e_b`` is invisible to the data. Its
dominant members name what cannot be told apart.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from calib.errors import InputError
from calib.files import atomic_write
from calib.model.parameters import ParameterSet
from calib.model.rig import Rig

BASE_METHODS = ("qr", "ordered")
KIND_PREFERENCE = {"x": 0, "z": 0, "alpha": 0, "theta": 0, "beta": 1, "y": 2}
"""Rank of each kind in the ``"ordered"`` rule (lower is kept first)."""


@dataclass(frozen=True)
class NullDirection:
    """A direction of parameter space that the measurements cannot see.

    Attributes:
        dependent: The parameter the base set drops for this direction.
        terms: ``(name, coefficient)`` of the dominant members: the
            dependent parameter first with coefficient 1, then the others,
            largest first. Coefficients are in scaled units (10 mm, 1 deg by
            default): moving the parameters by ``t · coefficient`` units
            leaves every spot unchanged to first order.
    """

    dependent: str
    terms: tuple[tuple[str, float], ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.terms)

    def describe(self) -> str:
        """For instance ``j1.theta + 1.00 j2.beta`` (scaled units)."""
        first, *rest = self.terms
        text = first[0] if first[1] > 0 else f"-{first[0]}"
        for name, c in rest:
            text += f" {'+' if c >= 0 else '-'} {abs(c):.2f} {name}"
        return text


def preference_order(parameters: ParameterSet, demoted_origins: Iterable[int] = ()) -> np.ndarray:
    """(p,) column order of the ``"ordered"`` rule.

    D-H kinds first, then beta, then y, each in chain order; parameters of
    the ``demoted_origins`` (fixed joints inside the chain, such as a
    flange, whose errors the next origin can absorb) come after all others.
    """
    demoted = set(demoted_origins)
    keys = [(p.origin in demoted, KIND_PREFERENCE[p.kind], i) for i, p in enumerate(parameters)]
    return np.array([k[-1] for k in sorted(keys)], dtype=int)


def intermediate_fixed_origins(rig: Rig) -> tuple[int, ...]:
    """Indices of the chain's fixed joint origins other than the laser module's (the last)."""
    return tuple(i for i, o in enumerate(rig.origins[:-1]) if o.motion == "fixed")


def base_columns(A: np.ndarray, rank: int, method: str, parameters: ParameterSet,
                 demoted_origins: Iterable[int] = ()) -> tuple[int, ...]:
    """Indices (ascending) of ``rank`` independent columns of ``A`` (m, p).

    Args:
        A: The unit-scaled stacked Jacobian.
        rank: Its numerical rank.
        method: ``"qr"`` or ``"ordered"`` (see the module docstring).
        parameters: The columns' parameters (for the preference order).
        demoted_origins: Origins whose parameters ``"ordered"`` keeps last.
    """
    if method not in BASE_METHODS:
        raise ValueError(f"method must be one of {BASE_METHODS}, not {method!r}")
    if rank == 0:
        return ()
    if method == "qr":
        import scipy.linalg  # about 0.3 s to import; numpy has no pivoted QR, and the default rule needs none

        piv = scipy.linalg.qr(A, mode="r", pivoting=True)[1]
        return tuple(sorted(int(i) for i in piv[:rank]))
    order = preference_order(parameters, demoted_origins)
    R = np.linalg.qr(A[:, order], mode="r")
    distance = np.zeros(len(order))  # |R_kk|: distance of column k from the span of the earlier ones
    distance[: min(R.shape)] = np.abs(np.diag(R))
    keep = order[np.argsort(-distance, kind="stable")[:rank]]  # the rank largest: above the tolerance
    return tuple(sorted(int(i) for i in keep))


def null_directions(A: np.ndarray, base: tuple[int, ...], names: tuple[str, ...], term_threshold: float = 0.1,
                    max_terms: int = 4, beta: np.ndarray | None = None) -> tuple[NullDirection, ...]:
    """One null direction per column not in ``base``, named by its dominant members.

    Args:
        A: (m, p) unit-scaled Jacobian.
        base: Indices of independent columns spanning the column space.
        names: (p,) parameter names.
        term_threshold: Members below this fraction of the largest are left out.
        max_terms: At most this many members per direction.
        beta: (len(base), p - len(base)) the least-squares fit of the other columns (ascending) by the base ones,
            when the caller has it; None = computed.
    """
    redundant = [i for i in range(A.shape[1]) if i not in set(base)]
    if not redundant:
        return ()
    B = list(base)
    if beta is None:
        beta = np.linalg.lstsq(A[:, B], A[:, redundant], rcond=None)[0] if B else np.zeros((0, len(redundant)))
    V = np.zeros((len(redundant), A.shape[1]))  # one direction per row: 1 on its column, -beta on the base ones
    V[np.arange(len(redundant)), redundant] = 1.0
    V[:, B] = -beta.T
    size = np.abs(V)
    order = np.argsort(-size, axis=1, kind="stable")
    big = size >= term_threshold * size.max(axis=1, keepdims=True)
    out = []
    for k, d in enumerate(redundant):
        row = order[k]
        others = row[big[k, row] & (row != d)][: max_terms - 1].tolist()
        terms = [(names[i], float(V[k, i])) for i in [d, *others]]
        out.append(NullDirection(dependent=names[d], terms=tuple(terms)))
    return tuple(out)


def write_base_setup(rig: Rig, names: Iterable[str], path: str | Path, *, force: bool = False,
                     comments: Iterable[str] = ()) -> Path:
    """Write a copy of the rig's setup file that estimates exactly ``names``.

    The copy is the setup's text with comments, key order and layout kept
    (:func:`calib.model.setup_text.edit_setup`); its ``[parameters]`` table
    holds ``preset = "custom"`` with ``estimate = names`` and the rig's
    ``error_model``, and no other key, so that ``calib run --setup path``
    calibrates the base set. ``comments`` go first, one ``#`` line each.

    Raises:
        InputError: the rig's setup was not read from a file, or a name is not
            a parameter of the chain.
    """
    from calib.model.setup_text import edit_setup  # tomlkit: imported when a setup is written

    names = list(names)
    if rig.setup.path is None:
        raise InputError("the rig's setup was built in code, not read from a file; there is nothing to copy.",
                         hint="Load the rig with load_rig(urdf, setup_file).")
    rig.parameter_set("custom", tuple(names))  # raises SetupError naming an unknown parameter
    text = Path(rig.setup.path).read_text(encoding="utf-8")
    values = {("parameters", "preset"): "custom", ("parameters", "error_model"): rig.parameters.error_model,
              ("parameters", "estimate"): names}
    others = [("parameters", key) for key in tomllib.loads(text).get("parameters", {}) if key not in
              ("preset", "error_model", "estimate")]
    header = "".join(f"# {line}\n" for line in comments)
    return atomic_write(path, header + edit_setup(text, values, drop=others), force=force, inputs=[rig.setup.path])
