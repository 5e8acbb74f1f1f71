"""The gauge and the base parameters of a measurement kind with nuisance parameters.

Kinds such as sockets or tracked points measure the robot against unknowns of
their own (socket centres, a tracker's pose). Those unknowns absorb any rigid
motion of the robot's base, so the errors of the chain's first origin cannot
be told from them: that is the *gauge*. (With a fixed joint before the first
movable one, as the UR10's ``world_joint``, both origins are part of it.)

A numerical rank alone misses part of it. The three base translations are
exactly null (the centres move with them), but a base rotation turns every
ball position about the world origin while a centre can only translate: the
column keeps a component ``w x (p_i - c_s)``, as small as the scatter of the
points about their centre. The cost does not change (the data are rotated
rigidly), but the Jacobian column is not null: its singular value is about
1e-3 of the largest on MUKCa's data, far above any rank tolerance.

So the selection here is explicit:

1. the kind declares that its nuisance parameters absorb a rigid motion of the
   base (``GAUGE = "base"``); the errors of every origin up to the first movable
   joint's are then fixed at nominal (dropped, not estimated);
2. the nuisance columns are projected out of the unit-scaled Jacobian and the
   base parameters of what remains are chosen by
   :func:`calib.analysis.base_parameters.base_columns` (rule ``"ordered"``,
   flange-type fixed origins demoted);
3. the estimation adds the setup's weak Gaussian prior on the physical errors (10 mm, 1 deg by default),
   which bounds any direction that is left nearly flat. On a base set it is that prior's marginal
   (:func:`base_prior`): each dropped parameter is, to first order, a combination of the base ones
   (``combination``), so a base parameter stands for ``b + K r`` and its prior is ``Σ_b + K Σ_r Kᵀ``. A
   base set and every candidate then give the same estimate of each identifiable combination.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np

from calib.analysis.base_parameters import NullDirection, base_columns, intermediate_fixed_origins, null_directions
from calib.analysis.r_factor import r_factor
from calib.measurements.kinds import kind_of
from calib.measurements.kinds.base import reference_offset
from calib.measurements.stack import RigStack
from calib.model.prior import Prior
from calib.model.rig import Rig


@dataclass(frozen=True)
class GaugeSelection:
    """The base parameters of a kind with nuisance parameters.

    Attributes:
        rig: The rig with the base parameters as its selection.
        gauge: Names of the parameters fixed at nominal as the gauge.
        gauge_sigma_ratio: ``{name: σ / σ_max}``: how visible each gauge column is
            once the nuisance columns are projected out (near zero, but not zero, for base rotations).
        rank: Rank of the robot columns once the nuisance columns are projected out.
        total_rank: Rank of the whole Jacobian (robot and nuisance columns, gauge included).
        null: The directions among the non-gauge parameters that the base set drops.
        total_rank: Rank of the whole Jacobian.
        dependent: Names of the non-gauge candidates the base set drops.
        combination: (base, dependent) ``K`` [m/m, m/rad, ...]: to first order the data see the base
            parameters as ``b + K r`` of the physical errors ``b`` (base) and ``r`` (dependent).
    """

    rig: Rig
    gauge: tuple[str, ...]
    gauge_sigma_ratio: dict[str, float]
    rank: int
    null: tuple[NullDirection, ...]
    total_rank: int = 0
    dependent: tuple[str, ...] = ()
    combination: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))


def gauge_origins(rig: Rig) -> tuple[int, ...]:
    """Indices of the origins a rigid motion of the base reproduces, for a kind whose gauge is ``"base"`` (its
    module's ``gauge(rig)``, or its ``GAUGE``).

    Every origin up to and including the first movable joint's: nothing before that
    joint's motion moves, so all of it is one rigid transform of the base. A first joint
    crossed child to parent (a chain from ``[chain] base``) moves before its origin, so its
    origin is not part of the gauge.
    """
    module = kind_of(rig)
    rule = getattr(module, "gauge", None)  # the kind's own rule for this setup, else its constant
    if (rule(rig) if rule is not None else getattr(module, "GAUGE", None)) != "base":
        return ()
    first = next(i for i, o in enumerate(rig.origins) if o.motion != "fixed")
    return tuple(range(first + (0 if rig.origins[first].reversed else 1)))


def gauge_names(rig: Rig) -> tuple[str, ...]:
    """The selected parameters on the kind's gauge origins (none for laser spots).

    For several measurement sets (a :class:`~calib.measurements.stack.RigStack`), a parameter is gauge only when
    every set's nuisance absorbs it: one set that sees the base (laser spots on a known screen) fixes it for all.
    """
    if isinstance(rig, RigStack):
        common = set.intersection(*(set(gauge_names(r)) for r in rig.rigs.values()))
        return tuple(n for n in rig.parameters.names if n in common)
    origins = set(gauge_origins(rig))
    return tuple(p.name for p in rig.parameters if p.origin in origins)


def select_base(rig: Rig, data, *, length_scale: float = 0.010, angle_scale: float = float(np.deg2rad(1.0)),
                rtol: float = 1e-8, problem=None) -> GaugeSelection:
    """Fix the gauge and choose the base parameters of the rig's selection for ``data``.

    Args:
        rig: The rig; its selection is the candidate set.
        data: The calibration data (any kind).
        length_scale: One scaled unit of a length [m].
        angle_scale: One scaled unit of an angle [rad].
        rtol: Singular values below ``rtol · σ_max`` count as zero.
        problem: ``Problem(rig, data)`` when the caller has one (:func:`unseen_directions` given the same one
            reuses its Jacobian and its projection).
    """
    gauge = gauge_names(rig)
    problem = _problem(rig, data, problem)
    p = problem.n_robot
    R22, s_all = _design(problem, length_scale, angle_scale)
    s_max = float(s_all[0])
    names = rig.parameters.names
    where = {name: i for i, name in enumerate(names)}
    ratios = {name: float(np.linalg.norm(R22[:, where[name]]) / s_max) for name in gauge}
    keep = [i for i, name in enumerate(names) if name not in set(gauge)]
    error_model = rig.parameters.error_model
    free = rig.parameter_set("custom", tuple(names[i] for i in keep), error_model=error_model)  # the non-gauge ones
    free_names = free.names
    A_free = R22[:, keep]
    s = np.linalg.svd(A_free, compute_uv=False)
    rank = int(np.sum(s > rtol * s_max))
    cols = base_columns(A_free, rank, "ordered", free, intermediate_fixed_origins(rig))
    rest = [i for i in range(len(free_names)) if i not in set(cols)]
    K_unit = np.linalg.lstsq(A_free[:, list(cols)], A_free[:, rest], rcond=None)[0] if cols and rest else None
    null = null_directions(A_free, cols, free_names, beta=K_unit)
    chosen = rig.parameter_set("custom", tuple(free_names[i] for i in cols), error_model=error_model)
    # the base set's model is made from the candidates' (no second Pinocchio model; their nominal kinematics kept)
    base = rig.selecting(chosen) if isinstance(rig, Rig) else rig.with_parameters(chosen, selecting=True)
    scale = free.scale(length_scale, angle_scale)
    K = np.zeros((len(cols), len(rest)))
    if K_unit is not None:
        K = scale[list(cols), None] * K_unit / scale[None, rest]
    return GaugeSelection(base, gauge, ratios, rank, null, int(np.sum(s_all > rtol * s_max)),
                          tuple(free_names[i] for i in rest), K)


def base_prior(selection: GaugeSelection) -> Prior:
    """The setup's prior on the physical errors, as the prior of the base set (its marginal).

    A base parameter stands for ``b + K r`` (``selection.combination``), so with independent physical priors
    ``Σ_b`` and ``Σ_r`` its prior covariance is ``Σ_b + K Σ_r Kᵀ``: correlated, never a per-parameter
    10 mm / 1 deg on a combination that may be much larger. Without dependent parameters it is the physical
    prior itself.
    """
    base = selection.rig
    prior = Prior.from_spec(base)
    if not selection.dependent:
        return prior
    rest = Prior.from_spec(base.with_parameters(base.parameter_set("custom", selection.dependent)))
    K = selection.combination
    return Prior.from_covariance(np.diag(prior.sigma**2) + (K * rest.sigma**2) @ K.T)


def _problem(rig, data, problem):
    """``problem``, or ``Problem(rig, data)`` (the estimators' layer, imported when a base set is chosen)."""
    if problem is not None:
        return problem
    from calib.estimators.problem import Problem

    return Problem(rig, data)


_DESIGNS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
"""Per problem (while it lives): ``{(length_scale, angle_scale): (R22, s_all)}`` of :func:`_design`."""


def _design(problem, length_scale: float, angle_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_projected_robot_block` of the unit-scaled Jacobian at the problem's start, computed once per problem
    (the base selection and the rank rule of one fit both need it: one QR of the tall Jacobian, not two)."""
    memo = _DESIGNS.setdefault(problem, {})
    key = (float(length_scale), float(angle_scale))
    if key not in memo:
        _, J = problem.evaluate(problem.x0)
        memo[key] = _projected_robot_block(J, problem.n_robot, problem.scale(length_scale, angle_scale))
    return memo[key]


def _projected_robot_block(A: np.ndarray, p: int, scale: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The robot columns with the nuisance columns projected out, compressed to at most ``p + k`` rows.

    The R factor of ``[A_nuisance | A_robot]``, ``R = [[R11, R12], [0, R22]]``: ``R22`` is ``Q2ᵀ (I - P) A_robot``
    with ``Q2`` orthonormal and ``P`` the projector on the nuisance columns, so its column norms, singular values,
    the ``|R_kk|`` of any QR of its columns and least-squares fits between its columns are those of the (m, p)
    projected block itself. The R factor is computed by blocks of rows (:func:`calib.analysis.r_factor.r_factor`).

    Args:
        A: (m, p + k) unit-scaled Jacobian, robot columns first (or a Jacobian and its ``scale``).
        p: Number of robot columns.
        scale: (p + k,) the unit scale of ``A``'s columns, when ``A`` is not scaled yet.

    Returns:
        R22: (r, p) with r = min(m, p + k) - k (at least 0).
        s_all: (min(m, p + k),) singular values of ``A``, largest first.
    """
    k = A.shape[1] - p
    R = r_factor(A, np.r_[p: p + k, :p] if k else None, scale)  # (min(m, p + k), p + k)
    return R[min(k, len(R)):, k:], np.linalg.svd(R, compute_uv=False)


def without_gauge(rig: Rig) -> Rig:
    """The rig with every selected parameter but the gauge's (for estimation over a redundant set)."""
    gauge = set(gauge_names(rig))
    return rig.with_parameters(rig.parameter_set("custom", tuple(n for n in rig.parameters.names if n not in gauge),
                                                 error_model=rig.parameters.error_model))


UNSEEN_MULTIPLE = 3.0
"""A direction is unseen when its predicted RMS point error exceeds this many prior length scales (30 mm by
default)."""


@dataclass(frozen=True)
class UnseenDirection:
    """A direction of the selected errors that the data cannot see but that moves the calibrated tool point.

    Attributes:
        terms: ``(name, coefficient)`` of the largest members (unit vector in scaled units, 10 mm / 1 deg).
        rank: ``reference_rank`` minus the directions the data leave to the prior.
        reference_rank: Rank of the same for the tool point's 3-D position at the same poses (a rigid base
            and the point's offset projected out): what a tracker of that point would determine.
        std: Predicted RMS error of the point along this direction, per pose, at the kind's σ [m]; inf when the
            data do not see it at all.
        symmetry: A kind's invariance (:func:`_symmetric_rows`: a plane set's overall scale): the data see it at
            the start only through the nominal robot's misfit and at no robot that fits them, so the fit moves
            along it with nothing to hold it but the prior; it is refused like a weakly seen direction.
    """

    terms: tuple[tuple[str, float], ...]
    rank: int
    reference_rank: int
    std: float = 0.0
    symmetry: bool = False

    def describe(self) -> str:
        """For instance ``0.45 link02.x + 0.44 link03.x - 0.30 link04.z`` (scaled units)."""
        return " ".join(f"{'+' if c >= 0 and i else ('-' if c < 0 else '')}{' ' if i else ''}{abs(c):.2f} {n}"
                        for i, (n, c) in enumerate(self.terms))


def unseen_directions(rig: Rig | RigStack, data, *, length_scale: float = 0.010,
                      angle_scale: float = float(np.deg2rad(1.0)), rtol: float = 1e-8,
                      max_terms: int = 4, problem=None, at: np.ndarray | None = None) -> tuple[UnseenDirection, ...]:
    """The directions of the non-gauge selection that the data cannot see but the tool point's position can.

    The rank rule of the kinds with nuisance parameters, for one measurement set or several (a
    :class:`~calib.measurements.stack.RigStack` with :class:`~calib.measurements.stack.SetsData`: one set is a
    stack of one). The data's robot columns, gauge dropped (for several sets, the parameters every set's nuisance
    absorbs) and every set's nuisance projected out (as in :func:`select_base`), have a null space. Part of it
    only re-parameterises the robot (a joint offset traded for the next one's), which no measurement sees and the
    calibrated URDF does not feel. The rest moves a measured point: per set, ``observation.reference_offset`` in
    that set's measured link (its origin when the kind has none), at that set's poses, as a tracker of a marker
    there would see it, with a rigid base and the marker's offset of its own per set projected out. The
    reference is the stack of those trackers: a direction is checked when some set's point moves along it.
    Rows are in units of each set's σ (at least ``SIGMA_FLOOR``; a tracker as noisy as the set's instrument).
    Writing ``C`` for the data's response to a unit motion of the points (over every pose of every set), a
    direction whose predicted RMS point error per pose, ``1 / (c sqrt(n))``, exceeds :data:`UNSEEN_MULTIPLE`
    times the prior's length scale is seen so weakly that the noise moves the fit along it, up to the prior's
    bound: the calibrated URDF is then wrong away from the data however well it fits them (a plane set's overall
    scale, when every plane's distance is estimated and the point has an offset). A direction that the tracker
    sees and the data do not see at all (``c`` zero to rounding: the overall scale when the point is the link's
    origin, or fewer data rows than the reference's directions once the nuisance is projected out) is returned too,
    with an infinite std: the fit keeps its nominal value, so whatever error the robot has along it stays in the
    calibrated URDF. A rigid motion of the base, the point's offset and the re-parameterisations (a joint offset
    traded for the next one's) are no direction of the reference, so they are never returned.

    Args:
        rig: The rig, or the stack of the sets' rigs; its selection is the candidate set.
        data: The calibration data (any kind with a measured link), or one data set per set.
        length_scale: One scaled unit of a length [m].
        angle_scale: One scaled unit of an angle [rad].
        rtol: Singular values below ``rtol · σ_max`` count as zero (for both Jacobians), and so do those whose
            direction's predicted std at the kind's σ exceeds ``STD_MULTIPLE`` prior scales (the rank rule of
            :mod:`calib.analysis.identifiability`).
        max_terms: Members named per direction.
        problem: ``Problem(rig, data)`` when the caller has one (shared with :func:`select_base`).
        at: (p + k,) ``[dk; nuisance]`` at which to linearise, in the problem's layout; default its start (the
            nominal robot). Elsewhere (a fitted robot: :func:`calib.analysis.rank_rule.refuse_moved_unseen`) the kinds'
            invariances are not taken out: at a robot that fits the data the data's rows see none of them anyway.

    Returns:
        One :class:`UnseenDirection` per such direction (none when the data see everything the points do).
    """
    from calib.analysis.identifiability import SIGMA_FLOOR, STD_MULTIPLE, rank_threshold

    gauge = set(gauge_names(rig))
    names = rig.parameters.names
    keep = [i for i, name in enumerate(names) if name not in gauge]
    if not keep:
        return ()
    problem = _problem(rig, data, problem)
    p = problem.n_robot
    sets = _measured_sets(rig, data, problem.observation)
    x = problem.x0 if at is None else np.asarray(at, dtype=float)
    scale = rig.parameters.scale(length_scale, angle_scale)
    weight = np.zeros(problem.n_data)  # the data's rows in units of each set's σ (at least SIGMA_FLOOR)
    sigmas = [max(s.sigma, SIGMA_FLOOR) for s in sets]
    for s, sigma in zip(sets, sigmas):
        weight[s.rows] = s.metres / sigma
    # per set, the point's motion per scaled unit [m] with its own rigid base and offset projected out
    R_ref, R_all, moved = _tracker_block([_point_tracker(s, p, scale, length_scale, x[:p]) for s in sets], sigmas, p)
    moved = [m[:, keep] for m in moved]
    if at is None and np.all(weight == weight[0]):  # one σ for every row (one set): the same projection, scaled
        R22 = weight[0] * _design(problem, length_scale, angle_scale)[0]
    else:
        _, J = problem.evaluate(x)
        unit = problem.scale(length_scale, angle_scale)
        R22, _ = _projected_robot_block(weight[:, None] * J[: problem.n_data], p, unit)
    A = R22[:, keep]
    symmetric, invariant = _symmetric_rows(sets, problem, length_scale, angle_scale) if at is None else (None, [])
    if symmetric is not None:  # each set's exact invariances taken out of its rows (the kinds' ``symmetries``)
        A = _projected_robot_block(weight[:, None] * symmetric, p)[0][:, keep]
    B = R_ref[:, keep]
    if rtol * np.linalg.norm(R_all) <= 1.0 / STD_MULTIPLE:  # s_max <= the Frobenius norm: rtol · s_max cannot bind
        threshold_ref = rank_threshold(np.zeros(1), 1.0, STD_MULTIPLE, rtol)
    else:
        threshold_ref = rank_threshold(np.linalg.svd(R_all, compute_uv=False), 1.0, STD_MULTIPLE, rtol)
    _, sb, Vbt = np.linalg.svd(B, full_matrices=True)  # full: the null space too
    reference_rank = int(np.sum(sb > threshold_ref))
    A = _without(A, A @ Vbt[reference_rank:].T)  # what no tracker sees (a rigid motion, ...) may come along for free
    # z: a unit motion of the points (over every pose, in σ); C z: the data's response [σ of residual per σ of motion]
    C = A @ (Vbt[:reference_rank].T / sb[:reference_rank])
    # every direction of the reference's range, the data's exact nulls included (C may have fewer rows than columns)
    _, c_rows, Zt = np.linalg.svd(C, full_matrices=True)
    c = np.zeros(reference_rank)
    c[: len(c_rows)] = c_rows[:reference_rank]
    exact = c <= 1e-8 * max(float(c[0]) if len(c) else 0.0, 1e-300)  # no data gradient at all along it
    symmetry = np.zeros(reference_rank, dtype=bool)
    for u in invariant:  # a kind's invariance among the exact nulls: one direction of its own, named as such
        z = sb[:reference_rank] * (Vbt[:reference_rank] @ (u / problem.scale(length_scale, angle_scale)[:p])[keep])
        rows = np.flatnonzero(exact & ~symmetry)
        coef = Zt[rows] @ z
        if not len(rows) or np.linalg.norm(coef) < 0.99 * np.linalg.norm(z):
            continue
        basis = np.linalg.svd(np.eye(len(rows)) - np.outer(coef, coef) / (coef @ coef))[0][:, : len(rows) - 1]
        Zt[rows] = np.vstack([coef / np.linalg.norm(coef), basis.T]) @ Zt[rows]
        symmetry[rows[0]] = True
    # each direction as scaled errors: at its predicted std (1 / c in σ) when seen, at unit motion when not
    X = (Vbt[:reference_rank].T / sb[:reference_rank]) @ Zt.T / np.where(exact, 1.0, np.maximum(c, 1e-300))
    n_poses = sum(len(s.data.q) for s in sets)
    motion = np.sqrt(sum(np.sum((m @ X) ** 2, axis=0) for m in moved) / n_poses)
    std = np.where(exact, np.inf, motion)
    # weakly seen: the noise moves it up to the prior's bound; exactly unseen: the data say nothing of it, and the
    # calibrated URDF keeps whatever error the robot has there. Both are refused (the docstring's rule).
    unseen = np.flatnonzero(std > UNSEEN_MULTIPLE * length_scale)
    unseen = unseen[np.argsort(~exact[unseen], kind="stable")]  # the exact nulls first
    out = []
    free_names = tuple(names[i] for i in keep)
    for k in unseen:
        v = X[:, k] / np.linalg.norm(X[:, k])
        v = v * np.sign(v[np.argmax(np.abs(v))])
        order = [i for i in np.argsort(-np.abs(v), kind="stable") if abs(v[i]) >= 0.1 * np.max(np.abs(v))]
        out.append(UnseenDirection(tuple((free_names[i], float(v[i])) for i in order[:max_terms]),
                                   reference_rank - len(unseen), reference_rank, float(std[k]), bool(symmetry[k])))
    return tuple(out)


def _without(A: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``A`` with the span of ``W``'s columns (to 1e-10 of the largest) projected out of its columns."""
    if W.size == 0:
        return A
    U, w, _ = np.linalg.svd(W, full_matrices=False)
    U = U[:, w > 1e-10 * max(float(w[0]) if len(w) else 0.0, np.linalg.norm(A), 1e-300)]
    return A - U @ (U.T @ A)


def _symmetric_rows(sets, problem, length_scale: float, angle_scale: float) -> tuple[np.ndarray | None, list]:
    """The column-scaled Jacobian at the start with each set's exact invariances removed from its rows (None when
    no set has any), and the invariances' robot parts ((p,) each, unscaled, in the stack's ``dk`` layout).

    A kind's optional ``symmetries(rig, observation)`` gives (k, p_set + nuisance_set) motions of its
    ``[dk; nuisance]`` that multiply every residual of the set by one factor (a plane set's overall scale,
    :func:`calib.measurements.kinds.plane.symmetries`): at any robot that fits the data their derivative is zero,
    although at the start it is the start's misfit ``w = J u``. That one direction ``w`` of the set's rows is
    removed (``J - ŵ ŵᵀ J``, one row's worth of information), so that the set sees none of ``u``, as at the
    solution, and still sees nothing of what it did not see (``J n = 0`` stays); another set's rows may see it.
    """
    from calib.measurements.kinds import kind_of

    found = []
    for s in sets:
        hook = getattr(kind_of(s.rig), "symmetries", None)
        xi = hook(s.rig, s.observation) if hook is not None else np.zeros((0, 0))
        if len(xi):
            found.append((s, xi))
    if not found:
        return None, []
    _, J = problem.evaluate(problem.x0)
    scale = problem.scale(length_scale, angle_scale)
    A = J[: problem.n_data] * scale
    p = problem.n_robot
    invariant = []
    for s, xi in found:
        columns = np.asarray(s.columns)
        where = np.concatenate([columns, p + s.nuisance_columns])
        for direction in xi:
            robot = np.zeros(p)
            robot[columns] = direction[: len(columns)]
            invariant.append(robot)
            u = np.zeros(A.shape[1])
            u[where] = direction / scale[where]
            u /= np.linalg.norm(u)
            rows = A[s.rows]
            w = rows @ u  # the rows' response along it; removing that one direction of the rows keeps the nulls
            if np.linalg.norm(w) > 0:
                w /= np.linalg.norm(w)
                A[s.rows] = rows - np.outer(w, w @ rows)
    return A, invariant


@dataclass(frozen=True)
class _MeasuredSet:
    """One measurement set as the rank rule sees it: its rig, data and observation, its rows of the data's
    Jacobian, its parameters' columns in ``dk``, its σ [m] and the factor that turns its rows into metres."""

    rig: Rig
    data: object
    observation: object
    rows: slice
    columns: np.ndarray
    sigma: float
    metres: float
    nuisance_columns: np.ndarray = None
    """(k_set,) its nuisance's indices in the stacked nuisance vector."""


def _measured_sets(rig: Rig | RigStack, data, observation) -> tuple[_MeasuredSet, ...]:
    """The sets of ``data``: the stack's (rows weighed by each set's ``weights``) or the one set of a rig (rows in
    metres)."""
    if isinstance(rig, RigStack):
        k = len(observation.nuisance.names)
        return tuple(_MeasuredSet(rig.rigs[name], data.sets[name], observation.observations[name],
                                  observation.rows[name], observation.columns[name], observation.sigmas[name],
                                  1.0 / observation.weights[name], np.arange(k)[observation.nuisance_slices[name]])
                     for name in rig.names)
    return (_MeasuredSet(rig, data, observation, slice(0, observation.n_data), np.arange(len(rig.parameters)),
                         float(observation.sigma), 1.0, np.arange(len(observation.nuisance.names))),)


def _tracker_block(trackers: list[np.ndarray], sigmas: list[float], p: int
                   ) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The stacked trackers of the sets (:func:`_point_tracker`, rows in units of each set's σ) with every set's
    rigid base and offset projected out, compressed to R factors (:func:`calib.analysis.r_factor.r_factor`).

    Returns:
        R_ref: The robot block ``R22`` of the R factor of ``[rigid per set | robot]`` (as
            :func:`_projected_robot_block`'s).
        R: That R factor (``R_ref`` its last block), whose singular values are the tracker's.
        moved: Per set, an (r, p) factor ``M`` of the point's motion per scaled unit with its own rigid columns
            projected out, ``X`` (3 n, p) [m]: ``MᵀM = XᵀX``, so that ``|M x| = |X x|`` for any ``x``.
    """
    k = 9 * len(trackers)
    own = [r_factor(T) for T in trackers]  # each set's [rigid | robot], its own rigid columns first
    moved = [R[9:, 9:] for R in own]
    if len(own) == 1:
        R = own[0] / sigmas[0]
    else:  # each set's factor in the stack's columns: its rigid block on its own, the robot's shared
        blocks = []
        for i, (Ri, sigma) in enumerate(zip(own, sigmas)):
            block = np.zeros((len(Ri), k + p))
            block[:, 9 * i: 9 * (i + 1)], block[:, k:] = Ri[:, :9], Ri[:, 9:]
            blocks.append(block / sigma)
        R = r_factor(np.vstack(blocks))
    return R[min(k, len(R)):, k:], R, moved


def _point_tracker(s: _MeasuredSet, p: int, scale: np.ndarray, length_scale: float, dk: np.ndarray) -> np.ndarray:
    """What a tracker of set ``s``'s measured point would see at its poses, the robot's errors at ``dk`` (p,) (the
    union's layout).

    Returns:
        (3 n, 9 + p): first the point's motion per ``length_scale`` of a rigid base (translation, rotation) and of
        the point's offset in its link (both unknown to the tracker) [m], then its motion per scaled unit of each
        union parameter [m] (zero off the set's chain).
    """
    from calib.model.chain import point_velocities, rigid_motion_columns

    offset = reference_offset(s.observation)
    oMl, J_joint = s.rig.model.tool_placements_and_joint_jacobian(s.data.q, dk[s.columns])
    oMl = oMl[:, 0]
    pts = oMl[:, :3, :3] @ offset + oMl[:, :3, 3]
    if np.array_equal(s.columns, np.arange(p)):  # the set's columns are the union's (one set): written in place
        out = np.empty((len(pts), 3, 9 + p))
        point_velocities(pts[:, None], J_joint, out=out[:, None, :, 9:])
        out[:, :, 9:] *= scale
    else:
        out = np.zeros((len(pts), 3, 9 + p))
        out[:, :, 9 + s.columns] = point_velocities(pts[:, None], J_joint)[:, 0] * scale[s.columns]
    out[:, :, :6] = rigid_motion_columns(pts) * length_scale
    out[:, :, 6:9] = oMl[:, :3, :3] * length_scale
    return out.reshape(-1, 9 + p)
