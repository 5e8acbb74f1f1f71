"""The check that a data set determines every selected parameter, before any estimation.

:func:`check_identifiable`: at least ``ceil(p / 2L)`` poses (each pose gives 2
coordinates per laser), and a stacked Jacobian of full rank. Run before
estimating without a prior; it raises :class:`~calib.errors.IdentifiabilityError`
with a message that says what to change.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from calib.errors import IdentifiabilityError, SetupError

from calib.measurements.dataset import MeasurementSet
from calib.measurements.simulation import sample_poses
from calib.model.rig import Rig

log = logging.getLogger(__name__)

RANK_RTOL = 1e-9
"""A singular value of the unit-column Jacobian below this fraction of the largest counts as zero."""


# ---------------------------------------------------------------- identifiability
@dataclass(frozen=True)
class Identifiability:
    """What a data set can determine, from the stacked Jacobian at the nominal robot.

    Attributes:
        n_poses: Number of poses.
        n_parameters: Number of selected parameters ``p``.
        rank: Numerical rank of the unit-column stacked Jacobian (2Ln x p).
        min_poses: ``ceil(p / (2 L))``: fewer poses give fewer equations than unknowns.
        condition: Largest over smallest singular value of the unit-column Jacobian (inf when singular).
        unidentifiable: ``p - rank`` parameters whose Jacobian column is a
            combination of the columns before it (in ``dk`` order): each could
            be removed from the selection without losing anything.
        partners: ``{unidentifiable name: the identifiable parameters it moves the spots like}``.
        structural: True when a large generic sample of poses has the same
            deficiency (more poses will not help), False when it does not (the
            poses are too few or too alike), None when not determined.
    """

    n_poses: int
    n_parameters: int
    rank: int
    min_poses: int
    condition: float
    unidentifiable: tuple[str, ...] = ()
    partners: dict[str, tuple[str, ...]] = field(default_factory=dict)
    structural: bool | None = None

    @property
    def identifiable(self) -> bool:
        """True when the data determine every selected parameter."""
        return self.rank == self.n_parameters


def min_poses(rig: Rig) -> int:
    """``ceil(p / (2 L))``: the fewest poses that give as many equations as parameters."""
    return math.ceil(len(rig.parameters) / (2 * rig.n_lasers))


def identifiability(rig: Rig, data: MeasurementSet, *, rtol: float = RANK_RTOL,
                    generic_seed: int = 0) -> Identifiability:
    """Rank analysis of the data's stacked Jacobian at the nominal robot (``dk = 0``).

    Columns are scaled to unit norm first, so that lengths [m] and angles [rad]
    compare. Near the nominal robot the rank is that of any nearby estimate.

    Args:
        rig: The rig and its parameter selection.
        data: The poses (the measured spots are not used).
        rtol: Relative singular-value threshold of the rank.
        generic_seed: Seed of the generic pose sample used to tell structural
            deficiencies from pose-limited ones.
    """
    p = len(rig.parameters)
    rank, condition, dependent, partners = _rank(rig, data.q, rtol)
    structural = None
    if dependent:
        generic = _generic_rank(rig, max(4 * min_poses(rig), 20), generic_seed, rtol)
        structural = None if generic is None else generic == rank
    return Identifiability(n_poses=len(data), n_parameters=p, rank=rank, min_poses=min_poses(rig),
                           condition=condition, unidentifiable=dependent, partners=partners, structural=structural)


def check_identifiable(rig: Rig, data: MeasurementSet, *, rtol: float = RANK_RTOL) -> Identifiability:
    """Raise when the data cannot determine every selected parameter.

    Returns:
        The :class:`Identifiability` report, when the data are sufficient.

    Raises:
        IdentifiabilityError: too few poses (the message names the minimum;
            which parameters are then undetermined is arbitrary, so none is
            named) or
            a rank-deficient Jacobian (the message names the parameters that
            cannot be identified, and whether more poses would help).
    """
    report = identifiability(rig, data, rtol=rtol)
    if report.identifiable:
        return report
    p, n, m = report.n_parameters, report.n_poses, report.min_poses
    names = _names(report)
    if n < m:
        raise IdentifiabilityError(
            f"{n} pose{'s' if n != 1 else ''} give {2 * rig.n_lasers * n} equations for {p} parameters: at least "
            f"{m} poses are needed (ceil({p} / {2 * rig.n_lasers})).", unidentifiable=(),
            min_poses=m, path=data.source,
            hint=f"Measure at least {m} poses (many more, spread over the workspace, for accuracy with noise), or "
                 "estimate with a prior.")
    if report.structural:
        advice = ("More poses will not help: these parameters move the spots exactly like others. Remove them from "
                  "the selection ([parameters] preset = \"paper\", or a custom 'estimate' list), or estimate with a "
                  "prior.")
    else:
        advice = (f"Add poses that move every joint (the {n} poses are too alike), or remove these parameters "
                  "from the selection, or estimate with a prior.")
    raise IdentifiabilityError(
        f"the data cannot determine {p - report.rank} of the {p} parameters (Jacobian rank {report.rank}): "
        f"{names}.", unidentifiable=report.unidentifiable, min_poses=m, path=data.source, hint=advice)


def _names(report: Identifiability, limit: int = 8) -> str:
    parts = []
    for name in report.unidentifiable[:limit]:
        like = report.partners.get(name, ())
        parts.append(f"{name} (like {' and '.join(like)})" if like else name)
    more = len(report.unidentifiable) - limit
    return ", ".join(parts) + (f" and {more} more" if more > 0 else "")


def _unit_jacobian(rig: Rig, q: np.ndarray) -> np.ndarray:
    """(2Ln, p) stacked Jacobian at the nominal robot with unit-norm columns (zero columns stay zero)."""
    _, J = rig.spots_and_jacobian(q)
    J = J.reshape(-1, J.shape[-1])
    norm = np.linalg.norm(J, axis=0)
    return J / np.where(norm > 0, norm, 1.0)


def _rank(rig: Rig, q: np.ndarray, rtol: float) -> tuple[int, float, tuple[str, ...], dict[str, tuple[str, ...]]]:
    """Rank, condition number, dependent parameters and their partners.

    The columns are taken in ``dk`` order (root first) and a column is
    dependent when, after removing its projection on the columns kept before
    it, less than ``sqrt(rtol)`` of its unit norm is left: of two parameters
    that move the spots alike, the one further from the root is named.
    """
    names = rig.parameters.names
    p = len(names)
    if len(q) == 0:
        return 0, math.inf, names, {}
    J = _unit_jacobian(rig, q)
    s = np.linalg.svd(J, compute_uv=False)
    basis = np.zeros((J.shape[0], 0))
    independent, dependent = [], []
    for col in range(p):
        c = J[:, col]
        r = c - basis @ (basis.T @ c)
        r = r - basis @ (basis.T @ r)  # twice: Gram-Schmidt loses orthogonality otherwise
        norm = np.linalg.norm(r)
        if norm > np.sqrt(rtol) and np.linalg.norm(c) > 0:
            basis = np.column_stack([basis, r / norm])
            independent.append(col)
        else:
            dependent.append(col)
    rank = len(independent)
    condition = float(s[0] / s[-1]) if rank == p and s.size == p and s[-1] > 0 else math.inf
    partners: dict[str, tuple[str, ...]] = {}
    if dependent:
        coef = (scipy.linalg.lstsq(J[:, independent], J[:, dependent])[0] if independent
                else np.zeros((0, len(dependent))))
        for k, col in enumerate(dependent):
            c = np.abs(coef[:, k])
            big = [i for i in np.argsort(-c)[:3] if c[i] > 0.1 * c.max()] if c.size and c.max() > 0 else []
            partners[names[col]] = tuple(names[independent[i]] for i in big)
    return rank, condition, tuple(names[i] for i in dependent), partners


def _generic_rank(rig: Rig, n: int, seed: int, rtol: float) -> int | None:
    """Rank at ``n`` random measurable poses, or None when they cannot be drawn."""

    try:
        q = sample_poses(rig, n, np.random.default_rng(seed))
    except SetupError:
        return None
    return _rank(rig, q, rtol)[0]
