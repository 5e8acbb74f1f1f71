"""Pose selection for measurement sets of any kind, one or several: which poses each set should measure.

This is what ``calib poses`` runs for every setup, one set of laser spots included. Each set's pool is its own kind's
candidates (:func:`calib.analysis.design_analysis.candidate_sets`: a ball in a socket, a point on a plane, spots that
stay on the screen under the prior's errors, ...). A pose's rows of its set's Jacobian over
``[dk; nu_1; nu_2; ...]`` (the union of the sets' robot errors with the gauge dropped, in the prior's scaled
units; every set's nuisance, in the same length and angle units; rows divided by the set's σ) are its information
block ``G_i``; a set's rows that belong to no pose (sockets' known distances) are counted in ``Λ`` with a ridge
``ε I``. The information is the stacked one: a pose of one set adds to what every other set determines, so a set's
poses are chosen for the joint estimate, not for that set alone. One set is a stack of one, with exactly the
figures of its own kind.

Each set gets its own number of poses: the greedy search adds, one at a time, the best candidate of any set whose
count is not reached; the exchange then swaps a chosen pose only for a candidate of the same set. A set's design
must make a file its kind's reader accepts (a socket needs two poses, a plane four): the search starts from the
greedy design when it does, else from each set's first poses (round robin over the targets), and the exchange
keeps it so. Every criterion judges the robot block once the nuisance is estimated beside it (what
:mod:`calib.analysis.design_analysis` projects out), searched by the greedy + exchange of
:mod:`calib.analysis.exchange`:

* ``"d"`` / ``"o1"``: Ds-optimality, ``log det M - log det M_nn``, the determinant of the robot block's information
  (its Schur complement ``S = M_rr - M_rn M_nn⁻¹ M_nr``);
* ``"o3"``: the smallest eigenvalue of ``S`` (E-optimality), exact on a shortlist of candidates;
* ``"i"``: I-optimality, ``-tr(W M⁻¹)`` with ``W`` (zero on the nuisance) the mean ``A_rᵀ A_r`` per row of the
  reference poses of every set's kind, each set's own nuisance projected out: the predicted variance of a held-out
  row with its nuisance re-fitted, averaged over the reference [m²]; ``tr(W M⁻¹)`` reads the robot block of
  ``M⁻¹``, the robot's covariance with the nuisance estimated.

**Poses already measured** (``given``, a data set per set) count with their information: a set's pool and given
poses are observed together, so that a given socket, tracker or plane is the same nuisance as the pool's, and their
blocks go into ``Λ``. A set's design must then make a complete file together with its given poses.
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
from calib.measurements.kinds import observe as observe_kind
from calib.measurements.stack import RigStack, SetsData
from calib.model.prior import Prior
from calib.model.rig import Rig
from calib.threads import single_threaded


@dataclass(frozen=True)
class SetPoseSelection:
    """The chosen poses of every set's pool.

    Attributes:
        chosen: ``{set name: (N_s,) rows of its pool}``, in the order chosen.
        log_det: Ds value ``log det M - log det M_nn`` of the design (given poses included) [log of 1/scaled
            unit²].
        greedy_log_det: The same of the greedy design (which may not make complete files).
        exchanges: Accepted swaps.
        stop_reason: ``"no_improvement"``, ``"max_passes"`` or ``"greedy_only"``.
        wall_time: Seconds spent.
        criterion: The criterion searched (``d``, ``o1``, ``o3`` or ``i``).
        value: Its value for the design: ``log det`` for ``d`` / ``o1``; for ``o3`` the smallest singular value of
            the robot block's information in units of the first set's σ [m per scaled unit]; for ``i`` the RMS
            predicted model error of a reference row [m].
        start: Where the kept exchange run started: ``"greedy"`` (the greedy design, or each set's first poses
            when it makes no complete file) or, for ``o3`` and ``i``, ``"d-optimal"`` (the Ds-optimal design,
            greedy + exchange), when that run ended better on the criterion.
    """

    chosen: dict[str, np.ndarray]
    log_det: float
    greedy_log_det: float
    exchanges: int
    stop_reason: str
    wall_time: float
    criterion: str = "d"
    value: float = float("nan")
    start: str = "greedy"

    @property
    def index(self) -> np.ndarray:
        """(N,) the chosen rows of the pool of a stack of one set."""
        if len(self.chosen) != 1:
            raise ValueError(f"{len(self.chosen)} sets were chosen for; use chosen[name]")
        return next(iter(self.chosen.values()))


def _free_columns(stack: RigStack, options: SelectionOptions) -> tuple[list[int], np.ndarray]:
    """The union's non-gauge columns and their scales [m or rad per scaled unit]."""
    gauge = set(gauge_names(stack if len(stack.names) > 1 else stack.rigs[stack.names[0]]))
    keep = [i for i, name in enumerate(stack.parameters.names) if name not in gauge]
    return keep, stack.parameters.scale(options.length_scale, options.angle_scale)[keep]


@dataclass(frozen=True)
class _Blocks:
    """Per-pose information of every set's data (pool or given + pool), in the stacked columns."""

    G: np.ndarray            # (n, m_max, p_free + k) [1/scaled unit], rows padded with zeros
    owner: np.ndarray        # (n,) set index of each pose
    fixed: np.ndarray        # (p_free + k, p_free + k) information of the rows that belong to no pose
    p: int                   # robot columns (the first of G)
    sigma: float             # the first set's σ [m]


def information_blocks(stack: RigStack, data: SetsData, options: SelectionOptions = SelectionOptions()) -> _Blocks:
    """Per-pose information blocks of one data set per set (module docstring), the poses set after set."""
    keep, robot_scale = _free_columns(stack, options)
    free = [stack.parameters.names[i] for i in keep]
    observations = {name: observe_kind(rig, data.sets[name]) for name, rig in stack.rigs.items()}
    k_total = sum(len(o.nuisance) for o in observations.values())
    width = len(keep) + k_total
    parts, fixed, offset = [], np.zeros((width, width)), len(keep)
    for name, o in observations.items():
        rig = stack.rigs[name]
        p_s, k = len(rig.parameters), len(o.nuisance)
        _, J = o.evaluate(np.zeros(p_s), o.nuisance.initial)
        cols = [free.index(n) if n in free else -1 for n in rig.parameters.names]
        A = np.zeros((J.shape[0], width))
        own = [j for j, c in enumerate(cols) if c >= 0]
        A[:, [cols[j] for j in own]] = J[:, own]
        A[:, offset: offset + k] = J[:, p_s:]
        scale = np.concatenate([robot_scale, np.concatenate([ob.nuisance.scale(options.length_scale,
                                                                               options.angle_scale)
                                                             for ob in observations.values()])])
        A = A * scale / float(o.sigma)
        n = len(data.sets[name])
        per_pose = o.data_residual(np.zeros(o.n_data)).size // n
        rest = A[n * per_pose:]
        fixed += rest.T @ rest
        parts.append(A[: n * per_pose].reshape(n, per_pose, -1))
        offset += k
    m_max = max(G.shape[1] for G in parts)
    G = np.concatenate([np.pad(G, ((0, 0), (0, m_max - G.shape[1]), (0, 0))) for G in parts])
    owner = np.concatenate([np.full(len(G_s), i) for i, G_s in enumerate(parts)])
    return _Blocks(G, owner, fixed, len(keep), float(next(iter(observations.values())).sigma))


def readable(rig: Rig, data) -> bool:
    """True when ``data`` written as the kind's file of planned poses reads back
    (:func:`calib.measurements.kinds.planned_csv`, :func:`~calib.measurements.kinds.read_planned`: a socket with
    two poses, a plane with four, ...)."""
    return why_unreadable(rig, data) is None


def why_unreadable(rig: Rig, data) -> str | None:
    """Why ``data`` written as the kind's file of planned poses does not read back (the reader's own message, its
    temporary file's name left out), or None when it does (:func:`readable`)."""
    from calib.measurements.kinds import planned_csv, read_planned

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "design.csv"
        path.write_text(planned_csv(rig, data), encoding="utf-8")
        try:
            read_planned(path, rig)
        except InputError as error:
            return error.message
    return None


class _SchurE(_design.Criterion):
    """``λ_min`` of the Schur complement of the nuisance block (E-optimality of the robot with the nuisance estimated),
    exact on a shortlist: the best candidates by Ds gain and by the first-order growth of ``λ_min``.

    With ``v`` the unit eigenvector of ``λ_min(S)`` and ``u = [v; -M_nn⁻¹ M_nr v]``, ``vᵀ S v = uᵀ M u``, and adding
    a pose grows ``λ_min`` by ``|G_i u|²`` to first order (as :class:`calib.analysis.exchange.EOptimal` without
    nuisance)."""

    def __init__(self, p: int, shortlist: int) -> None:
        self.p, self.shortlist = p, shortlist

    def scores(self, M0, G, allowed):
        p, idx = self.p, np.flatnonzero(allowed)
        gain = _design.DsOptimal(p).scores(M0, G, allowed)[idx]
        v = np.linalg.eigh(self._schur(M0))[1][:, 0]
        u = v if M0.shape[0] == p else np.concatenate([v, -np.linalg.solve(M0[p:, p:], M0[p:, :p] @ v)])
        growth = np.sum((G[idx] @ u) ** 2, axis=1)
        k = min(self.shortlist, len(idx))
        short = np.union1d(idx[np.argsort(-gain, kind="stable")[:k]], idx[np.argsort(-growth, kind="stable")[:k]])
        out = np.full(len(G), -np.inf)
        Ms = M0[None] + np.einsum("nap,naq->npq", G[short], G[short])
        out[short] = np.linalg.eigvalsh(self._schur(Ms))[:, 0]
        return out

    def _schur(self, M):
        """``S`` of one information matrix (w, w), or of a stack of them (n, w, w)."""
        p = self.p
        if M.shape[-1] == p:
            return M
        return M[..., :p, :p] - M[..., :p, p:] @ np.linalg.solve(M[..., p:, p:], M[..., p:, :p])

    def score(self, M):
        return float(np.linalg.eigvalsh(self._schur(M))[0])


def reference_weight(stack: RigStack, reference: SetsData, options: SelectionOptions = SelectionOptions()
                     ) -> np.ndarray:
    """(p_free, p_free) W of the I-criterion [m² per scaled unit²]: mean ``A_rᵀ A_r`` per residual row of the
    reference (a data set per set, of its kind), robot columns scaled as :func:`information_blocks` scales them,
    each set's own nuisance projected out, gauge dropped."""
    keep, robot_scale = _free_columns(stack, options)
    free = [stack.parameters.names[i] for i in keep]
    W, rows = np.zeros((len(keep), len(keep))), 0
    for name, data in reference.sets.items():
        rig = stack.rigs[name]
        o = observe_kind(rig, data)
        p_s = len(rig.parameters)
        _, J = o.evaluate(np.zeros(p_s), o.nuisance.initial)
        own = [j for j, n in enumerate(rig.parameters.names) if n in free]
        cols = [free.index(rig.parameters.names[j]) for j in own]
        J = np.hstack([J[:, own] * robot_scale[cols], J[:, p_s:]])
        A = _projected_robot_block(J, len(own))[0] if J.shape[1] > len(own) else J
        W[np.ix_(cols, cols)] += A.T @ A
        rows += o.n_data
    return W / rows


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
    """The reported value of a criterion from its internal score (see :class:`SetPoseSelection`)."""
    if criterion == "o3":
        return sigma * float(np.sqrt(max(score, 0.0)))
    if criterion == "i":
        return float(np.sqrt(max(-score, 0.0)))
    return score


def _greedy(G: np.ndarray, group: np.ndarray, quota: np.ndarray, Lam: np.ndarray,
            criterion: _design.Criterion) -> list[int]:
    """Add, ``quota.sum()`` times, the candidate whose addition scores best among the groups whose quota is not
    reached (one group: :func:`calib.analysis.exchange.greedy`)."""
    design: list[int] = []
    allowed = np.ones(len(G), dtype=bool)
    taken = np.zeros(len(quota), dtype=int)
    M = Lam.copy()
    for _ in range(int(quota.sum())):
        best = int(np.argmax(criterion.scores(M, G, allowed)))
        design.append(best)
        allowed[best] = False
        taken[group[best]] += 1
        if taken[group[best]] == quota[group[best]]:
            allowed[group == group[best]] = False
        M = M + G[best].T @ G[best]
    return design


def _counts(stack: RigStack, pools: SetsData, count: int | dict[str, int]) -> dict[str, int]:
    counts = {name: count[name] if isinstance(count, dict) else count for name in stack.names}
    for name, n in counts.items():
        if not 1 <= n <= len(pools.sets[name]):
            where = "" if len(stack.names) == 1 else f" of set '{name}'"
            raise InputError(f"count{where} must be between 1 and the pool size {len(pools.sets[name])}, not {n}.",
                             key="count")
    return counts


@single_threaded
def select_set_poses(stack: RigStack, pools: SetsData, count: int | dict[str, int],
                     options: SelectionOptions = SelectionOptions(), *, prior: Prior | None = None,
                     given: SetsData | None = None, reference: SetsData | None = None) -> SetPoseSelection:
    """Choose ``count`` poses of each set's pool by ``options.criterion`` on the stacked information (module
    docstring).

    Args:
        stack: The sets' rigs (:meth:`RigStack.of` for one rig); their selection (gauge dropped) is what the
            poses must determine.
        pools: The candidates of each set, valid for its kind.
        count: Poses to choose per set, or ``{set name: poses}``; each ``1..len(pool)``.
        options: Criterion, scales, ridge and exchange passes.
        prior: Add this prior's information on the robot errors (Bayesian design; over ``stack.parameters``).
        given: Poses already measured (a data set of the kind per set, for some of the sets; same joints and
            labels as the pool's): their information counts, and each set's design must make a complete file
            together with its given poses.
        reference: Reference poses of each set's kind, needed by ``"i"``.

    Raises:
        InputError: a count out of range, ``"i"`` without reference poses, or no complete design.
        ValueError: a given data set that cannot be appended to its pool (other joints or labels).
    """
    start = time.perf_counter()
    counts = _counts(stack, pools, count)
    given = given.sets if given is not None else {}
    both = SetsData({name: given[name].appended(pool) if name in given else pool
                     for name, pool in pools.sets.items()})
    blocks = information_blocks(stack, both, options)
    n_given = {name: len(given[name]) if name in given else 0 for name in stack.names}
    sizes = [len(both.sets[name]) for name in stack.names]
    starts = np.cumsum([0, *sizes])
    is_given = np.concatenate([np.arange(n) < n_given[name] for name, n in zip(stack.names, sizes)])
    candidates = np.flatnonzero(~is_given)  # rows of blocks.G that are candidates, set after set
    G, group, p = blocks.G[candidates], blocks.owner[candidates], blocks.p
    Lam = blocks.fixed + options.regularization * np.eye(G.shape[-1])
    if is_given.any():
        flat = blocks.G[is_given].reshape(-1, G.shape[-1])
        Lam += flat.T @ flat
    if prior is not None:
        keep, scale = _free_columns(stack, options)
        Lam[:p, :p] += np.diag((scale / np.asarray(prior.sigma, dtype=float)[keep]) ** 2)
    W = None
    if options.criterion in ("o3", "i"):  # on the directions the pool can see: a redundant selection's exact nulls
        V = _seen_basis(blocks.G, p)       # would pin λ_min at the ridge and drown tr(W M⁻¹) in its rounding
        T = np.zeros((G.shape[-1], len(V.T) + G.shape[-1] - p))
        T[:p, :V.shape[1]], T[p:, V.shape[1]:] = V, np.eye(G.shape[-1] - p)
        if options.criterion == "i":
            W = T.T[:, :p] @ reference_weight(stack, _reference(reference), options) @ T[:p]
        G, Lam, p = G @ T, T.T @ Lam @ T, V.shape[1]
    criterion = _criterion(options, p, W)
    ds = _design.DsOptimal(p)
    quota = np.array([counts[name] for name in stack.names])
    greedy = _greedy(G, group, quota, Lam, criterion)
    d_greedy = greedy
    if options.criterion in ("o3", "i"):  # their greedy starts blind (pose_selection's reason): keep the better
        d_greedy = _greedy(G, group, quota, Lam, ds)
        if criterion.score(_design.information(G, np.array(d_greedy), Lam)) > criterion.score(
                _design.information(G, np.array(greedy), Lam)):
            greedy = d_greedy
    pool_start = np.cumsum([0, *(len(pools.sets[name]) for name in stack.names)])
    checked: dict[tuple, bool] = {}

    def per_set(design: list[int]) -> dict[str, list[int]]:
        """``{set name: rows of its pool}`` of a design (rows of ``G``)."""
        out = {name: [] for name in stack.names}
        for i in design:
            out[stack.names[group[i]]].append(int(i - pool_start[group[i]]))
        return out

    def with_given(name: str, rows: list[int]):
        """Set ``name``'s data of a design: its given poses, then the design's rows of its pool."""
        return both.sets[name].subset(np.array(list(range(n_given[name])) + [n_given[name] + r for r in rows],
                                               dtype=int))

    def valid(design: list[int]) -> bool:
        for name, rows in per_set(design).items():
            key = (name, tuple(sorted(rows)))
            if key not in checked:
                checked[key] = readable(stack.rigs[name], with_given(name, rows))
            if not checked[key]:
                return False
        return True

    first = [int(pool_start[s] + i) for s, name in enumerate(stack.names) for i in range(counts[name])]
    start_design = greedy if valid(greedy) else first  # each pool's first poses: round robin, valid
    if not valid(start_design):
        name, why = next((name, why) for name, rows in per_set(start_design).items()
                         if (why := why_unreadable(stack.rigs[name], with_given(name, rows))) is not None)
        who = "" if len(stack.names) == 1 else f" of set {name}"
        raise InputError(f"{counts[name] + n_given[name]} poses{who} (measurement kind {stack.rigs[name].kind}) cannot "
                         f"make a complete file: {why}", key="--count",
                         hint="Choose more poses (--count" + ("" if len(stack.names) == 1 else f" {name}=N") + ").")
    starts = {"greedy": start_design}
    if options.criterion in ("o3", "i") and valid(d_greedy):  # and from the D-optimal design (the module's reason)
        starts["d-optimal"] = _design.exchange(G, d_greedy, Lam, ds, options.max_passes, options.tol, valid,
                                               group=group)[0]
    runs = {name: _design.exchange(G, d, Lam, criterion, options.max_passes, options.tol, valid, group=group)
            for name, d in starts.items()}
    kept = max(runs, key=lambda name: runs[name][1][-1])  # the first of equals: the criterion's own greedy start
    design, history, swaps, reason = runs[kept]
    if options.max_passes == 0:
        reason = "greedy_only"
    M = _design.information(G, np.array(design), Lam)
    value = _value(options.criterion, criterion.score(M), blocks.sigma)
    chosen = {name: np.array(rows, dtype=int) for name, rows in per_set(design).items()}
    return SetPoseSelection(chosen, ds.score(M), ds.score(_design.information(G, np.array(greedy), Lam)), swaps,
                            reason, time.perf_counter() - start, options.criterion, value, kept)


__all__ = ["SetPoseSelection", "information_blocks", "readable", "reference_weight", "select_set_poses"]
