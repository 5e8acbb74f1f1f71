"""Pose selection on laser spots alone: which poses to measure, from an array of candidate poses.

``calib poses`` runs :func:`calib.analysis.set_pose_selection.select_set_poses` for every kind, with
:class:`SelectionOptions` and :data:`CRITERIA` of this module; on one set of spots it makes the same D-optimal
choice as :func:`select_poses` from the same pool (``tests/test_poses.py``). :func:`select_poses` is the library form
on an array of poses, without files or nuisance (``scripts/pose_study.py``).

From a seeded pool of measurable candidate poses, choose N that maximise an
observability criterion of the information matrix

    M = Σ_i G_iᵀ G_i + Λ,    G_i = J_i · diag(scale) / σ   (2L, p) per pose,

with J_i the spot Jacobian at the nominal robot, ``scale`` the parameter units
of :mod:`calib.analysis.identifiability` (10 mm, 1 deg), σ the camera noise and Λ the prior's
information in the same units (``diag(scale² / σ_prior²)``), or a tiny ridge
``ε I`` without a prior so that the first picks are well defined. ``M⁻¹`` is
then the covariance of the scaled estimate.

Criteria (``SelectionOptions.criterion``):

* ``"d"``: D-optimality, ``log det M`` (the default).
* ``"o1"``: Sun & Hollerbach's O1, the geometric mean of the singular values
  over √N. For a fixed N it orders designs as ``log det M`` does, so it
  selects the same poses as ``"d"``; it is offered for completeness.
* ``"o3"``: O3 = the smallest singular value (E-optimality). Not smooth;
  each step evaluates it exactly on a shortlist of candidates.
* ``"i"``: I-optimality, ``tr(W M⁻¹)`` with ``W`` the mean of ``G_rᵀ G_r σ² / 2L``
  over a reference set of measurable poses: the predicted spot variance
  averaged over the workspace [m²], the quantity a held-out test measures.

The search is greedy (one pose at a time, rank-2L updates through the
Cholesky factor of M, no inverse) followed by exchange passes in the manner of
Fedorov and Mitchell's DETMAX: each chosen pose in turn is swapped for the
candidate that improves the criterion most, until a whole pass changes
nothing. Every step only accepts improvements, so the result is never worse
than the greedy design. For ``o3`` and ``i`` the exchange also runs from the
D-optimal design and the better result is kept: their own greedy phase
starts from an information matrix that sees nothing, and the test suite
caught it leading I-optimality to a design worse, on its own criterion, than
the D-optimal one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from calib.measurements.kinds.laser_screen import laser_screen
from calib.threads import single_threaded
from calib.errors import InputError
from calib.model.prior import Prior
from calib.analysis import exchange as _design
from calib.measurements.kinds.spot_pool import PoolOptions, candidate_pool, without_poses
from calib.model.rig import Rig

CRITERIA = ("d", "o1", "o3", "i")
"""Criterion names of :class:`SelectionOptions`."""

__all__ = ["CRITERIA", "PoolOptions", "PoseSelection", "SelectionOptions", "candidate_pool", "design_covariance",
           "design_value", "information_blocks", "prior_information", "reference_weight",
           "select_poses", "without_poses"]


@dataclass(frozen=True)
class SelectionOptions:
    """Options of :func:`select_poses`.

    Attributes:
        criterion: One of :data:`CRITERIA`.
        max_passes: Exchange passes at most (0 = greedy only).
        tol: An exchange must improve the criterion by this fraction.
        sigma: Camera noise per spot coordinate [m]; None = the setup's (1 mm
            when the setup has no noise). It weighs the data against a prior.
        length_scale: Scaled unit of lengths [m].
        angle_scale: Scaled unit of angles [rad].
        regularization: Ridge ε [1/scaled unit²] when there is no prior.
        shortlist: Candidates evaluated exactly per step by ``"o3"``.
    """

    criterion: str = "d"
    max_passes: int = 20
    tol: float = 1e-9
    sigma: float | None = None
    length_scale: float = 0.010
    angle_scale: float = float(np.deg2rad(1.0))
    regularization: float = 1e-6
    shortlist: int = 64

    def __post_init__(self) -> None:
        if self.criterion not in CRITERIA:
            raise InputError(f"criterion must be one of {', '.join(CRITERIA)}, not '{self.criterion}'.",
                             key="criterion")
        if self.max_passes < 0 or self.shortlist < 1:
            raise InputError("max_passes must be >= 0 and shortlist >= 1.")


@dataclass(frozen=True)
class PoseSelection:
    """The chosen poses and how the search went.

    Values are those of the whole design: the chosen poses plus any ``given`` ones.

    Attributes:
        q: (N, n_joints) chosen poses [rad or m], in the order chosen.
        index: (N,) their rows in the pool.
        criterion: The criterion used.
        value: Its value at the design: ``log det M`` (``d``); O1 or O3 [m per
            scaled unit] (``o1``, ``o3``); RMS predicted spot-coordinate error
            over the reference set [m] (``i``).
        greedy_value: The value of the criterion's own greedy design.
        history: The value at the start of the exchange and after each pass.
        start: Where the kept exchange run started: ``"greedy"`` (the
            criterion's greedy design) or ``"d-optimal"`` (the D-optimal
            design, greedy + exchange; tried as well for ``o3`` and ``i``,
            whose own greedy phase starts from the blind ridge ``ε I`` and can
            lead the exchange to a poor local optimum).
        exchanges: Number of accepted swaps.
        stop_reason: ``"no_improvement"``, ``"max_passes"`` or ``"greedy_only"``.
        log_det: ``log det M`` of the design (comparable across criteria).
        wall_time: Seconds spent.
    """

    q: np.ndarray
    index: np.ndarray
    criterion: str
    value: float
    greedy_value: float
    history: tuple[float, ...]
    start: str
    exchanges: int
    stop_reason: str
    log_det: float
    wall_time: float


# ------------------------------------------------------------------ information
def _sigma(rig: Rig, options: SelectionOptions) -> float:
    sigma = options.sigma if options.sigma is not None else rig.setup.noise.sigma
    return sigma if sigma > 0 else 0.001


def information_blocks(rig: Rig, q: np.ndarray, options: SelectionOptions = SelectionOptions()) -> np.ndarray:
    """(n, 2L, p) ``G_i = J_i diag(scale) / σ`` at the nominal robot [1/scaled unit]."""
    _, J = laser_screen(rig).spots_and_jacobian(q)
    return J * rig.parameters.scale(options.length_scale, options.angle_scale) / _sigma(rig, options)


def prior_information(rig: Rig, prior: Prior | None, options: SelectionOptions = SelectionOptions()) -> np.ndarray:
    """(p, p) Λ: the prior's information in scaled units, or ``ε I`` without a prior."""
    p = len(rig.parameters)
    if prior is None:
        return options.regularization * np.eye(p)
    scale = rig.parameters.scale(options.length_scale, options.angle_scale)
    return np.diag((scale / np.asarray(prior.sigma, dtype=float)) ** 2)


def reference_weight(rig: Rig, q_reference: np.ndarray, options: SelectionOptions = SelectionOptions()) -> np.ndarray:
    """(p, p) W of the I-criterion: mean ``J_sᵀ J_s`` per spot coordinate over the reference poses [m²]."""
    G = information_blocks(rig, q_reference, options) * _sigma(rig, options)
    flat = G.reshape(-1, G.shape[-1])
    return flat.T @ flat / flat.shape[0]


def design_covariance(rig: Rig, q: np.ndarray, prior: Prior | None = None,
                      options: SelectionOptions = SelectionOptions()) -> np.ndarray:
    """(p, p) predicted covariance of the estimate from the poses ``q`` [m², rad²]: ``diag(s) M⁻¹ diag(s)``.

    Without a prior the ridge ε is left out; a singular design gives inf.
    """
    G = information_blocks(rig, q, options).reshape(-1, len(rig.parameters))
    Lam = prior_information(rig, prior, options) if prior is not None else 0.0
    scale = rig.parameters.scale(options.length_scale, options.angle_scale)
    M = G.T @ G + Lam
    lam = np.linalg.eigvalsh(M)
    if not lam[0] > 1e-12 * lam[-1]:
        return np.full(M.shape, np.inf)
    C = scipy.linalg.cho_solve(scipy.linalg.cho_factor(M), np.eye(len(scale)))
    return C * np.outer(scale, scale)


# ------------------------------------------------------------------ selection
def _criterion(rig: Rig, options: SelectionOptions, reference: np.ndarray | None):
    if options.criterion in ("d", "o1"):
        return _design.DOptimal()
    if options.criterion == "o3":
        return _design.EOptimal(options.shortlist)
    if reference is None or len(reference) == 0:
        raise InputError("the I-criterion needs a reference set of measurable poses.", key="reference",
                         hint="Pass reference=candidate_pool(rig, rng, PoolOptions(size=500)).")
    return _design.IOptimal(reference_weight(rig, reference, options))


def _value(criterion: str, score: float, n: int, p: int, sigma: float) -> float:
    """The reported value of a criterion from its internal score."""
    if criterion == "o1":
        return sigma * math.exp(score / (2 * p)) / math.sqrt(n)
    if criterion == "o3":
        return sigma * math.sqrt(max(score, 0.0))
    if criterion == "i":
        return math.sqrt(max(-score, 0.0))
    return score


@single_threaded
def select_poses(rig: Rig, pool: np.ndarray, count: int, options: SelectionOptions = SelectionOptions(), *,
                 prior: Prior | None = None, reference: np.ndarray | None = None,
                 given: np.ndarray | None = None) -> PoseSelection:
    """Choose ``count`` poses of ``pool`` that optimise the criterion: greedy, then exchange passes.

    Args:
        rig: The rig; its parameter selection is what the poses must determine.
        pool: (n_pool, n_joints) candidate poses [rad or m] (see :func:`candidate_pool`).
        count: Number of poses to choose, at most ``n_pool``.
        options: Criterion and search settings.
        prior: Include this prior's information (Bayesian design); None = no prior.
        reference: (n_ref, n_joints) workspace poses for the ``"i"`` criterion.
        given: (n_given, n_joints) poses already measured: their information
            is counted and the ``count`` new poses complement them (for
            instance to replace chosen poses the actual robot could not bring
            to the screen; remove those from ``pool`` first).

    Raises:
        InputError: ``count`` is not in ``1..n_pool``, or ``"i"`` without a reference.
    """
    start = time.perf_counter()
    pool = np.atleast_2d(np.asarray(pool, dtype=float))
    if not 1 <= count <= len(pool):
        raise InputError(f"count must be between 1 and the pool size {len(pool)}, not {count}.", key="count")
    criterion = _criterion(rig, options, reference)
    G = information_blocks(rig, pool, options)
    Lam = prior_information(rig, prior, options)
    n_given = 0
    if given is not None and len(given):
        G_given = information_blocks(rig, np.atleast_2d(given), options)
        Lam, n_given = _design.information(G_given, np.arange(len(G_given)), Lam), len(G_given)
    starts = {"greedy": _design.greedy(G, count, Lam, criterion)}
    if options.criterion in ("o3", "i"):  # their greedy phase starts blind (M = ε I); D's does not
        d_greedy = _design.greedy(G, count, Lam, _design.DOptimal())
        starts["d-optimal"] = _design.exchange(G, d_greedy, Lam, _design.DOptimal(), options.max_passes, options.tol)[0]
    runs = {name: _design.exchange(G, d, Lam, criterion, options.max_passes, options.tol) for name, d in starts.items()}
    best = max(runs, key=lambda name: runs[name][1][-1])
    design, history, swaps, reason = runs[best]
    if options.max_passes == 0:
        reason = "greedy_only"
    M = _design.information(G, np.array(design), Lam)
    p, sigma = len(rig.parameters), _sigma(rig, options)
    values = tuple(_value(options.criterion, h, count + n_given, p, sigma) for h in history)
    greedy_score = criterion.score(_design.information(G, np.array(starts["greedy"]), Lam))
    index = np.array(design, dtype=int)
    return PoseSelection(q=pool[index], index=index, criterion=options.criterion, value=values[-1],
                         greedy_value=_value(options.criterion, greedy_score, count + n_given, p, sigma),
                         history=values,
                         start=best, exchanges=swaps, stop_reason=reason, log_det=_design.DOptimal().score(M),
                         wall_time=time.perf_counter() - start)


@single_threaded
def design_value(rig: Rig, q: np.ndarray, options: SelectionOptions = SelectionOptions(), *,
                 prior: Prior | None = None, reference: np.ndarray | None = None) -> float:
    """The criterion value (as in :attr:`PoseSelection.value`) of any set of poses, e.g. a random one."""
    criterion = _criterion(rig, options, reference)
    G = information_blocks(rig, np.atleast_2d(q), options)
    M = _design.information(G, np.arange(len(G)), prior_information(rig, prior, options))
    return _value(options.criterion, criterion.score(M), len(G), len(rig.parameters), _sigma(rig, options))
