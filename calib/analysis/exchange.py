"""Greedy and exchange search for optimal designs (private; see :mod:`calib.analysis.pose_selection`).

A design is a set of rows of a candidate array ``G`` (n, m, p): the per-pose
information blocks. Its information matrix is ``M = Λ + Σ G_iᵀ G_i``. Each
criterion scores ``M0 + G_iᵀ G_i`` for every candidate i at once from one
Cholesky factor of ``M0``; higher scores are better.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg


def _cholesky(M: np.ndarray):
    return scipy.linalg.cho_factor(M, lower=True, check_finite=False)


def _logdet(c) -> float:
    return float(2.0 * np.sum(np.log(np.diag(c[0]))))


def _solve_blocks(c, G: np.ndarray) -> np.ndarray:
    """(n, m, p) rows of ``M0⁻¹ G_iᵀ``, transposed: ``Y_i = G_i M0⁻¹``."""
    n, m, p = G.shape
    Y = scipy.linalg.cho_solve(c, G.reshape(-1, p).T, check_finite=False)
    return Y.T.reshape(n, m, p)


class Criterion:
    """Scores of ``M0 + G_iᵀ G_i`` for all candidates; subclasses define the score."""

    def scores(self, M0: np.ndarray, G: np.ndarray, allowed: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def score(self, M: np.ndarray) -> float:
        raise NotImplementedError


class DOptimal(Criterion):
    """``log det M``; a candidate adds ``log det(I + G_i M0⁻¹ G_iᵀ)`` (determinant lemma)."""

    def scores(self, M0, G, allowed):
        c = _cholesky(M0)
        S = np.einsum("nap,nbp->nab", G, _solve_blocks(c, G))
        S[:, np.arange(G.shape[1]), np.arange(G.shape[1])] += 1.0
        out = np.full(len(G), -np.inf)
        out[allowed] = _logdet(c) + np.linalg.slogdet(S[allowed])[1]
        return out

    def score(self, M):
        return _logdet(_cholesky(M))


class IOptimal(Criterion):
    """``-tr(W M⁻¹)``; a candidate removes ``tr((I + S_i)⁻¹ Y_i W Y_iᵀ)`` (Woodbury)."""

    def __init__(self, W: np.ndarray) -> None:
        self.W = W

    def scores(self, M0, G, allowed):
        c = _cholesky(M0)
        Y = _solve_blocks(c, G[allowed])
        S = np.einsum("nap,nbp->nab", G[allowed], Y)
        S[:, np.arange(G.shape[1]), np.arange(G.shape[1])] += 1.0
        T = np.einsum("nap,nbp->nab", Y @ self.W, Y)
        gain = np.trace(np.linalg.solve(S, T), axis1=1, axis2=2)
        base = np.trace(scipy.linalg.cho_solve(c, self.W, check_finite=False))
        out = np.full(len(G), -np.inf)
        out[allowed] = -(base - gain)
        return out

    def score(self, M):
        return -float(np.trace(scipy.linalg.cho_solve(_cholesky(M), self.W, check_finite=False)))


class EOptimal(Criterion):
    """``λ_min(M)``, exact on a shortlist: the best candidates by D-gain and by ``|G_i v_min|²``."""

    def __init__(self, shortlist: int) -> None:
        self.shortlist = shortlist

    def scores(self, M0, G, allowed):
        idx = np.flatnonzero(allowed)
        v_min = np.linalg.eigh(M0)[1][:, 0]
        first_order = np.sum((G[idx] @ v_min) ** 2, axis=1)  # first-order growth of λ_min
        d_gain = DOptimal().scores(M0, G, allowed)[idx]
        k = min(self.shortlist, len(idx))
        short = np.union1d(idx[np.argsort(-first_order)[:k]], idx[np.argsort(-d_gain)[:k]])
        Ms = M0[None] + np.einsum("nap,naq->npq", G[short], G[short])
        out = np.full(len(G), -np.inf)
        out[short] = np.linalg.eigvalsh(Ms)[:, 0]
        return out

    def score(self, M):
        return float(np.linalg.eigvalsh(M)[0])


def information(G: np.ndarray, design: np.ndarray, Lam: np.ndarray) -> np.ndarray:
    """``Λ + Σ_{i in design} G_iᵀ G_i`` (p, p)."""
    flat = G[design].reshape(-1, G.shape[-1])
    return Lam + flat.T @ flat


def greedy(G: np.ndarray, count: int, Lam: np.ndarray, criterion: Criterion) -> list[int]:
    """Add, ``count`` times, the candidate whose addition scores best."""
    design: list[int] = []
    allowed = np.ones(len(G), dtype=bool)
    M = Lam.copy()
    for _ in range(count):
        best = int(np.argmax(criterion.scores(M, G, allowed)))
        design.append(best)
        allowed[best] = False
        M = M + G[best].T @ G[best]
    return design


def exchange(G: np.ndarray, design: list[int], Lam: np.ndarray, criterion: Criterion, max_passes: int,
             tol: float, valid=None, tries: int = 8, group: np.ndarray | None = None
             ) -> tuple[list[int], list[float], int, str]:
    """Swap each design point for the best outside candidate while that improves the score.

    With ``valid`` (design -> bool), a swap is only made when the new design stays valid: the ``tries`` best
    improving candidates are tried in turn. With ``group`` ((n,) a label per candidate: its measurement set), a
    point is only swapped for a candidate of its own group, so that each group keeps its count.

    Returns:
        design, score after each pass (the first entry: before any), number
        of swaps, stop reason (``"no_improvement"`` or ``"max_passes"``).
    """
    design = list(design)
    current = criterion.score(information(G, np.array(design), Lam))
    history, swaps = [current], 0
    for _ in range(max_passes):
        improved = False
        for pos in range(len(design)):
            others = np.array(design[:pos] + design[pos + 1:], dtype=int)
            M0 = information(G, others, Lam)
            allowed = np.ones(len(G), dtype=bool)
            allowed[others] = False
            if group is not None:
                allowed &= group == group[design[pos]]
            scores = criterion.scores(M0, G, allowed)
            bar = current + tol * abs(current)  # a fraction of the score, whatever its unit (m² for i)
            for best in np.argsort(-scores, kind="stable")[: 1 if valid is None else tries]:  # [0] is argmax
                best = int(best)
                if best == design[pos] or not scores[best] > bar:
                    break
                if valid is None or valid(design[:pos] + [best] + design[pos + 1:]):
                    design[pos], current, improved = best, float(scores[best]), True
                    swaps += 1
                    break
        history.append(current)
        if not improved:
            return design, history, swaps, "no_improvement"
    return design, history, swaps, "max_passes"


class DsOptimal(Criterion):
    """``log det M - log det M_nn``: D-optimality of the first ``p`` parameters with the rest (nuisance) estimated
    beside them (Ds-optimality; ``log det`` of the Schur complement), from two determinant lemmas."""

    def __init__(self, p: int) -> None:
        self.p = p

    def scores(self, M0, G, allowed):
        full = DOptimal().scores(M0, G, allowed)
        if M0.shape[0] == self.p:
            return full
        out = np.full(len(G), -np.inf)
        out[allowed] = full[allowed] - DOptimal().scores(M0[self.p:, self.p:], G[:, :, self.p:], allowed)[allowed]
        return out

    def score(self, M):
        return DOptimal().score(M) - (DOptimal().score(M[self.p:, self.p:]) if M.shape[0] > self.p else 0.0)
