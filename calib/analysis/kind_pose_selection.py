"""Pose selection for a measurement kind with nuisance parameters (sockets, points, poses, plane, flush).

The pool is the kind's own valid poses (:func:`calib.analysis.kind_analysis.sample_design_data`: a ball in a
socket, a point on a plane, ...). A pose's rows of the kind's Jacobian over ``[dk; nu]`` (gauge dropped, robot
columns in the prior's scaled units, nuisance columns in the same length and angle units, rows divided by the
kind's σ) are its information block ``G_i``; rows that belong to no pose (sockets' known distances) are counted in
``Λ`` with a ridge ``ε I``. The design must make a file the kind's reader accepts (a socket needs two poses, a
plane four): the search starts from the greedy design when it does, else from the pool's first poses (round robin
over the targets), and the exchange keeps it so. Every criterion judges the robot block once the nuisance is
estimated beside it (what :mod:`calib.analysis.kind_analysis` projects out), searched by the greedy + exchange of
:mod:`calib.analysis.exchange`:

* ``"d"`` / ``"o1"``: Ds-optimality, ``log det M - log det M_nn``, the determinant of the robot block's information
  (its Schur complement ``S = M_rr - M_rn M_nn⁻¹ M_nr``);
* ``"o3"``: the smallest eigenvalue of ``S`` (E-optimality), exact on a shortlist of candidates;
* ``"i"``: I-optimality, ``-tr(W M⁻¹)`` with ``W`` (zero on the nuisance) the mean ``A_rᵀ A_r`` per row of
  reference poses of the kind, their own nuisance projected out: the predicted variance of a held-out row with
  its nuisance re-fitted, averaged over the reference [m²]; ``tr(W M⁻¹)`` reads the robot block of ``M⁻¹``, the
  robot's covariance with the nuisance estimated.

**Poses already measured** (``given``, a data set of the kind) count with their information: the pool and the given
poses are observed together, so that a given socket, tracker or plane is the same nuisance as the pool's, and
their blocks go into ``Λ``. The design must then make a complete file together with the given poses.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.analysis import exchange as _design
from calib.analysis.gauge import _projected_robot_block, gauge_names
from calib.analysis.pose_selection import SelectionOptions
from calib.errors import InputError
from calib.measurements.stack import observe
from calib.model.prior import Prior
from calib.model.rig import Rig
from calib.threads import single_threaded


@dataclass(frozen=True)
class KindPoseSelection:
    """The chosen poses of a kind's pool.

    Attributes:
        index: (N,) rows of the pool, in the order chosen.
        log_det: Ds value ``log det M - log det M_nn`` of the design (given poses included) [log of 1/scaled
            unit²].
        greedy_log_det: The same of the greedy design (which may not make a complete file).
        exchanges: Accepted swaps.
        stop_reason: ``"no_improvement"``, ``"max_passes"`` or ``"greedy_only"``.
        wall_time: Seconds spent.
        criterion: The criterion searched (``d``, ``o1``, ``o3`` or ``i``).
        value: Its value for the design: ``log det`` for ``d`` / ``o1``; for ``o3`` the smallest singular value of
            the robot block's information in units of σ [m per scaled unit]; for ``i`` the RMS predicted model
            error of a reference row [m].
    """

    index: np.ndarray
    log_det: float
    greedy_log_det: float
    exchanges: int
    stop_reason: str
    wall_time: float
    criterion: str = "d"
    value: float = float("nan")


def information_blocks(rig: Rig, data, options: SelectionOptions = SelectionOptions()
                       ) -> tuple[np.ndarray, np.ndarray, int]:
    """Per-pose information blocks of a data set of the rig's kind.

    Returns:
        G: (n, rows per pose, p_free + k) [1/scaled unit].
        fixed: (p_free + k, p_free + k) information of the rows that belong to no pose.
        p_free: Robot columns (the first of ``G``), gauge dropped.
    """
    observation = observe(rig, data)  # one set's kind, or several sets stacked
    p = len(rig.parameters)
    _, J = observation.evaluate(np.zeros(p), observation.nuisance.initial)
    gauge = set(gauge_names(rig))
    keep = [i for i, name in enumerate(rig.parameters.names) if name not in gauge]
    scale = np.concatenate([rig.parameters.scale(options.length_scale, options.angle_scale)[keep],
                            observation.nuisance.scale(options.length_scale, options.angle_scale)])
    A = np.hstack([J[:, keep], J[:, p:]]) * scale / float(observation.sigma)
    n = len(data)
    per_pose = observation.data_residual(np.zeros(observation.n_data)).size // n
    rest = A[n * per_pose:]
    return A[: n * per_pose].reshape(n, per_pose, -1), rest.T @ rest, len(keep)


def readable(rig: Rig, data) -> bool:
    """True when ``data`` written as the kind's file reads back (a socket with two poses, a plane with four, ...)."""
    from calib.measurements.kinds import read_data

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "design.csv"
        path.write_text(data.to_csv(), encoding="utf-8")
        try:
            read_data(path, rig)
        except InputError:
            return False
    return True


class _SchurE(_design.Criterion):
    """``λ_min`` of the Schur complement of the nuisance block (E-optimality of the robot with the nuisance estimated),
    exact on a shortlist: the best candidates by Ds gain."""

    def __init__(self, p: int, shortlist: int) -> None:
        self.p, self.shortlist = p, shortlist

    def scores(self, M0, G, allowed):
        idx = np.flatnonzero(allowed)
        gain = _design.DsOptimal(self.p).scores(M0, G, allowed)[idx]
        short = idx[np.argsort(-gain, kind="stable")[: min(self.shortlist, len(idx))]]
        out = np.full(len(G), -np.inf)
        out[short] = [self.score(M0 + G[i].T @ G[i]) for i in short]
        return out

    def score(self, M):
        p = self.p
        S = M[:p, :p] if M.shape[0] == p else M[:p, :p] - M[:p, p:] @ np.linalg.solve(M[p:, p:], M[p:, :p])
        return float(np.linalg.eigvalsh(S)[0])


def reference_weight(rig: Rig, reference, options: SelectionOptions = SelectionOptions()) -> np.ndarray:
    """(p_free, p_free) W of the I-criterion [m² per scaled unit²]: mean ``A_rᵀ A_r`` per residual row of
    ``reference`` (a data set of the kind), robot columns scaled as :func:`information_blocks` scales them, the
    reference's own nuisance projected out, gauge dropped."""
    observation = observe(rig, reference)
    p = len(rig.parameters)
    _, J = observation.evaluate(np.zeros(p), observation.nuisance.initial)
    gauge = set(gauge_names(rig))
    keep = [i for i, name in enumerate(rig.parameters.names) if name not in gauge]
    J = np.hstack([J[:, keep] * rig.parameters.scale(options.length_scale, options.angle_scale)[keep], J[:, p:]])
    A = _projected_robot_block(J, len(keep))[0] if J.shape[1] > len(keep) else J
    return A.T @ A / observation.n_data


def _seen_basis(G: np.ndarray, p: int, rtol: float = 1e-8) -> np.ndarray:
    """(p, r) orthonormal basis of the robot directions that the poses ``G`` (n, m, p + k) see, nuisance projected
    out: the right singular vectors of the projected robot block above ``rtol`` of the largest."""
    R22 = _projected_robot_block(G.reshape(-1, G.shape[-1]), p)[0]
    _, s, Vt = np.linalg.svd(R22, full_matrices=False)
    return Vt[: int(np.sum(s > rtol * s[0])) if len(s) and s[0] > 0 else 0].T


def _reference(reference):
    if reference is None or len(reference) == 0:
        raise InputError("the I-criterion needs reference poses of the kind.", key="--reference")
    return reference


def _criterion(options: SelectionOptions, p: int, W: np.ndarray | None):
    """The exchange criterion of ``options.criterion`` over ``p`` robot columns (then the nuisance's); ``W`` is the
    I-criterion's weight over all of them (zero on the nuisance)."""
    if options.criterion in ("d", "o1"):
        return _design.DsOptimal(p)
    if options.criterion == "o3":
        return _SchurE(p, options.shortlist)
    return _design.IOptimal(W)


def _value(criterion: str, score: float, sigma: float) -> float:
    """The reported value of a criterion from its internal score (see :class:`KindPoseSelection`)."""
    if criterion == "o3":
        return sigma * float(np.sqrt(max(score, 0.0)))
    if criterion == "i":
        return float(np.sqrt(max(-score, 0.0)))
    return score


@single_threaded
def select_kind_poses(rig: Rig, pool, count: int, options: SelectionOptions = SelectionOptions(), *,
                      prior: Prior | None = None, given=None, reference=None) -> KindPoseSelection:
    """Choose ``count`` poses of ``pool`` (a data set of the rig's kind) by ``options.criterion`` (module docstring).

    Args:
        rig: The rig; its selection (gauge dropped) is what the poses must determine.
        pool: The candidates, valid for the kind.
        count: Poses to choose, ``1..len(pool)``.
        options: Criterion, scales, ridge and exchange passes.
        prior: Add this prior's information on the robot errors (Bayesian design).
        given: Poses already measured (a data set of the kind, same joints): their information counts, and the
            design must make a complete file together with them.
        reference: Reference poses of the kind (a data set), needed by ``"i"``.

    Raises:
        InputError: ``count`` out of range, ``"i"`` without reference poses, or no complete design.
    """
    start = time.perf_counter()
    if not 1 <= count <= len(pool):
        raise InputError(f"count must be between 1 and the pool size {len(pool)}, not {count}.", key="count")
    n_given = 0 if given is None else len(given)
    both = pool if not n_given else given.appended(pool)
    G_all, fixed, p = information_blocks(rig, both, options)
    G = G_all[n_given:]
    Lam = fixed + options.regularization * np.eye(G.shape[-1])
    if n_given:
        flat = G_all[:n_given].reshape(-1, G.shape[-1])
        Lam += flat.T @ flat
    if prior is not None:
        gauge = set(gauge_names(rig))
        keep = [i for i, name in enumerate(rig.parameters.names) if name not in gauge]
        scale = rig.parameters.scale(options.length_scale, options.angle_scale)[keep]
        Lam[:p, :p] += np.diag((scale / np.asarray(prior.sigma, dtype=float)[keep]) ** 2)
    W = None
    if options.criterion in ("o3", "i"):  # on the directions the pool can see: a redundant selection's exact nulls
        V = _seen_basis(G_all, p)         # would pin λ_min at the ridge and drown tr(W M⁻¹) in its rounding
        T = np.zeros((G.shape[-1], len(V.T) + G.shape[-1] - p))
        T[:p, :V.shape[1]], T[p:, V.shape[1]:] = V, np.eye(G.shape[-1] - p)
        if options.criterion == "i":
            W = T.T[:, :p] @ reference_weight(rig, _reference(reference), options) @ T[:p]
        G, Lam, p = G @ T, T.T @ Lam @ T, V.shape[1]
    criterion = _criterion(options, p, W)
    ds = _design.DsOptimal(p)
    greedy = _design.greedy(G, count, Lam, criterion)
    if options.criterion in ("o3", "i"):  # their greedy starts blind (pose_selection's reason): keep the better
        d_greedy = _design.greedy(G, count, Lam, ds)
        if criterion.score(_design.information(G, np.array(d_greedy), Lam)) > criterion.score(
                _design.information(G, np.array(greedy), Lam)):
            greedy = d_greedy
    given_index = list(range(n_given))

    def valid(design: list[int]) -> bool:
        return readable(rig, both.subset(np.array(given_index + [n_given + i for i in design])))

    start_design = greedy if valid(greedy) else list(range(count))  # the pool's first poses: round robin, valid
    if not valid(start_design):
        raise InputError(f"{count} poses cannot make a complete file of measurement kind {rig.kind} (see its "
                         "reader's rule: a socket needs two poses, a plane four).", key="--count",
                         hint="Choose more poses (--count).")
    design, history, swaps, reason = _design.exchange(G, start_design, Lam, criterion, options.max_passes,
                                                      options.tol, valid)
    if options.max_passes == 0:
        reason = "greedy_only"
    M = _design.information(G, np.array(design), Lam)
    value = _value(options.criterion, criterion.score(M), float(observe(rig, pool).sigma))
    return KindPoseSelection(np.array(design, dtype=int), ds.score(M),
                             ds.score(_design.information(G, np.array(greedy), Lam)), swaps, reason,
                             time.perf_counter() - start, options.criterion, value)
