"""Identifiability: what a set of poses can estimate, by one rank rule.

Everything here works on the stacked Jacobian of eq. (15) at a set of poses,
with its columns **scaled by the prior**: a parameter's column is multiplied
by its prior standard deviation (the setup's ``[prior]``: 10 mm on lengths,
1 deg on angles by default, with per-parameter overrides). One scaled unit of
every parameter is then one prior standard deviation, so singular values,
condition numbers and null-space coefficients compare lengths with angles
fairly.

**The rank rule** (the only one in the toolkit; ``calib analyze``, ``calib
run``, ``calib poses``, ``--base-setup`` and ``preset = "auto"`` all use it).
With ``A`` the scaled Jacobian (2 L n, p), ``s_i`` its singular values and
``σ`` the camera noise per coordinate [m], the estimate's covariance in
scaled units is ``σ² V diag(1 / s_i²) Vᵀ``: along the singular direction
``v_i``, the predicted standard deviation is ``σ / s_i`` prior standard
deviations. A direction is **unidentifiable** when that exceeds
``std_multiple`` (default 10: 100 mm or 10 deg with the default prior, an
error the data cannot bound), i.e. when ``s_i < σ / std_multiple``. MyBot's
weakest direction in the paper's 34 parameters (``j7.theta`` against
``lm.theta``) has 1.4 prior scales on 150 poses and 4.3 on 20: identifiable;
on 6 poses it has 118: not. ``σ`` is the
setup's noise (or the one given), never below :data:`SIGMA_FLOOR`;
singular values below ``rtol · s_max`` are zero in any case. The rank is
the number of identifiable directions. Two nearly parallel joint axes (a
URDF that writes π as 3.14159) give a direction whose predicted standard
deviation is thousands of prior scales: it counts as redundant, exactly
like an exactly redundant one.

From ``A`` the report gives the rank, the singular values and the condition
number; Sun & Hollerbach's observability indices O1-O5; the directions the
data cannot see, each named by its few dominant parameters; strongly
correlated pairs; and a base parameter set, a largest identifiable subset
(:mod:`calib.analysis.base_parameters`). :func:`check_identifiable` raises
before an estimation that the data cannot support.

Example:
    >>> from calib.model.bundled import mybot_urdf
    >>> from calib.model.rig import load_rig
    >>> from calib.measurements.simulation import sample_poses
    >>> import numpy as np
    >>> rig = load_rig(mybot_urdf())
    >>> q = sample_poses(rig, 150, np.random.default_rng(0))
    >>> analyze(rig, q).rank
    34
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field

import numpy as np

import math

from calib.measurements.kinds.laser_screen import laser_screen
from calib.threads import single_threaded
from calib.analysis.base_parameters import BASE_METHODS, NullDirection, base_columns, intermediate_fixed_origins, null_directions
from calib.errors import IdentifiabilityError, InputError, SetupError
from calib.model.prior import Prior
from calib.measurements.dataset import MeasurementSet
from calib.measurements.simulation import sample_poses
from calib.model.rig import Rig

STD_MULTIPLE = 10.0
"""Default rank rule: a direction is unidentifiable when its predicted std exceeds this many prior scales."""
SIGMA_FLOOR = 1e-5
"""Noise [m] assumed at least, so that a noise-free setup still has a physical threshold (10 um)."""
UNSEEN_LENGTH = 1000.0
"""A predicted error [m] above this (1 km) is no figure but the data not seeing the direction: printed as such."""


def predicted_length(value: float, spec: str = ".3g") -> str:
    """A predicted error ``value`` [m] for a message: ``f"{1e3 * value:{spec}} mm"``, or ``"above 1 km"`` beyond
    :data:`UNSEEN_LENGTH` (a direction the data see only through round-off: ``31149678605058 mm`` says nothing
    more)."""
    return "above 1 km" if value > UNSEEN_LENGTH else f"{1e3 * value:{spec}} mm"


@dataclass(frozen=True)
class AnalysisOptions:
    """Options of :func:`analyze`.

    Attributes:
        length_scale: One scaled unit of a length parameter [m]; None = the
            setup's prior (``[prior] length_sigma``, with its overrides).
        angle_scale: One scaled unit of an angle parameter [rad]; None = the
            setup's prior (``[prior] angle_sigma_deg``, with its overrides).
        std_multiple: The rank rule: a direction whose predicted standard
            deviation exceeds this many scaled units is unidentifiable.
        noise_sigma: Camera noise per coordinate [m] of the rule; None = the
            setup's ``[noise]``. Never below :data:`SIGMA_FLOOR`.
        rtol: Singular values below ``rtol · σ_max`` count as zero whatever the noise.
        null_tol: A parameter is unidentifiable when the squared norm of its
            unit vector's projection on the null space exceeds this (0 to 1).
        correlation_threshold: Report pairs with ``|ρ|`` above this.
        term_threshold: Null-space members smaller than this fraction of the
            largest are not shown.
        max_terms: At most this many members are shown per null direction.
        base_method: ``"ordered"`` (default: the first independent columns
            in a fixed preference order, which reproduces the paper's 34 and
            does not depend on the poses) or ``"qr"`` (QR with column
            pivoting: best conditioned, but pose-dependent); see
            :mod:`calib.analysis.base_parameters`.
    """

    length_scale: float | None = None
    angle_scale: float | None = None
    std_multiple: float = STD_MULTIPLE
    noise_sigma: float | None = None
    rtol: float = 1e-10
    null_tol: float = 1e-4
    correlation_threshold: float = 0.9
    term_threshold: float = 0.1
    max_terms: int = 4
    base_method: str = "ordered"

    def __post_init__(self) -> None:
        if self.base_method not in BASE_METHODS:
            raise InputError(f"base_method must be one of {', '.join(BASE_METHODS)}, not '{self.base_method}'.",
                             key="base_method")
        scales = [v for v in (self.length_scale, self.angle_scale, self.noise_sigma) if v is not None]
        if not (all(v > 0 for v in scales) and self.std_multiple > 0 and 0 < self.rtol < 1):
            raise InputError("length_scale, angle_scale, noise_sigma and std_multiple must be positive and "
                             "0 < rtol < 1.")

    def scales(self, rig: Rig) -> np.ndarray:
        """(p,) one scaled unit of each of the rig's parameters [m or rad]: the prior's standard deviations."""
        sigma = Prior.from_spec(rig).sigma
        if self.length_scale is not None:
            sigma = np.where(rig.parameters.is_length, self.length_scale, sigma)
        if self.angle_scale is not None:
            sigma = np.where(~rig.parameters.is_length, self.angle_scale, sigma)
        return sigma

    def sigma(self, rig: Rig) -> float:
        """The noise [m] of the rank rule: ``noise_sigma`` or the setup's, at least :data:`SIGMA_FLOOR`."""
        sigma = rig.setup.noise.sigma if self.noise_sigma is None else self.noise_sigma
        return max(float(sigma), SIGMA_FLOOR)


@dataclass(frozen=True)
class ObservabilityIndices:
    """Sun & Hollerbach's observability indices of the scaled Jacobian.

    With σ_1 >= ... >= σ_p the singular values [m per scaled unit] and n the
    number of poses (all are 0 when the rank is deficient):

    Attributes:
        o1: ``(σ_1 ⋯ σ_p)^(1/p) / √n``, the geometric mean (Borm & Menq; D-optimality).
        o2: ``σ_p / σ_1``, the inverse condition number (Driels & Pathre).
        o3: ``σ_p``, the smallest singular value (Nahvi et al.; E-optimality).
        o4: ``σ_p² / σ_1``, the noise amplification index (Nahvi & Hollerbach).
        o5: ``1 / (1/σ_1 + ... + 1/σ_p)`` (Sun & Hollerbach; A-optimality-like).
    """

    o1: float
    o2: float
    o3: float
    o4: float
    o5: float


@dataclass(frozen=True)
class IdentifiabilityReport:
    """What a set of poses can estimate of a parameter selection.

    Attributes:
        parameters: The analysed parameter names, in ``dk`` order.
        n_poses: Number of poses.
        n_rows: Rows of the stacked Jacobian (2 L n).
        rank: Number of identifiable directions (the rank rule of the module docstring).
        singular_values: (p,) descending [m per scaled unit].
        threshold: Singular values below this are unidentifiable directions [m per scaled unit].
        noise_sigma: The noise of the rule [m].
        condition_number: ``σ_max / σ_min`` (inf when rank deficient).
        indices: O1-O5.
        unidentifiable: Parameters that cannot be determined one by one (they
            take part in a null-space direction), in ``dk`` order.
        null_space: One direction per redundant parameter, named by its
            dominant members.
        correlated: ``(name, name, ρ)`` of pairs with ``|ρ|`` above the
            threshold, among the base parameters, strongest first.
        base: A largest identifiable subset of ``parameters`` (``dk`` order).
        redundant: The parameters the base set drops (``parameters`` minus ``base``).
        min_poses: When the deficiency comes from too few rows: the smallest
            number of poses that could give full rank; else None.
        options: The options used.
        structural: For a deficient report from :func:`check_identifiable`:
            True when a larger generic pose sample is as deficient (more poses
            will not help), False when it is not, None when not determined.
    """

    parameters: tuple[str, ...]
    n_poses: int
    n_rows: int
    rank: int
    singular_values: np.ndarray
    threshold: float
    noise_sigma: float
    condition_number: float
    indices: ObservabilityIndices
    unidentifiable: tuple[str, ...]
    null_space: tuple[NullDirection, ...]
    correlated: tuple[tuple[str, str, float], ...]
    base: tuple[str, ...]
    redundant: tuple[str, ...]
    min_poses: int | None
    options: AnalysisOptions = field(default_factory=AnalysisOptions)
    structural: bool | None = None
    measured: str = "the spots"
    """What the data measure, for the messages (a kind's word: ``the spots``, ``the sockets``, ...)."""

    @property
    def n_parameters(self) -> int:
        return len(self.parameters)

    @property
    def partners(self) -> dict[str, tuple[str, ...]]:
        """``{redundant parameter: the base parameters it moves the spots like}``."""
        return {d.dependent: d.names[1:] for d in self.null_space}

    @property
    def worst_std(self) -> float:
        """Predicted standard deviation of the weakest direction, in scaled units (inf when unseen)."""
        s = self.singular_values[-1] if self.singular_values.size else 0.0
        return self.noise_sigma / s if s > 0 else math.inf

    def rule_text(self) -> str:
        """One sentence stating the rank rule with its figures."""
        return (f"rank rule: a direction is unidentifiable when its predicted std at noise "
                f"{self.noise_sigma * 1e3:.3g} mm over these {self.n_poses} poses exceeds "
                f"{self.options.std_multiple:g}x its prior scale (singular value below {self.threshold:.3g})")

    def dropped_lines(self) -> list[str]:
        """``"j2.z: moves the spots like j1.z"`` for every redundant parameter."""
        return [f"{name}: moves {self.measured} like {' and '.join(like)}" if like else
                f"{name}: the data do not see it" for name, like in self.partners.items()]

    @property
    def identifiable(self) -> bool:
        """True when every parameter can be estimated from these poses."""
        return self.rank == self.n_parameters

    def as_dict(self) -> dict:
        """The report as plain JSON-ready types (floats, lists, dicts; an infinite condition number is None)."""
        return {
            "n_parameters": self.n_parameters, "n_poses": self.n_poses, "n_rows": self.n_rows, "rank": self.rank,
            "identifiable": self.identifiable, "parameters": list(self.parameters),
            "singular_values": [float(s) for s in self.singular_values],
            "condition_number": _json_float(self.condition_number),
            "observability_indices": {k: float(v) for k, v in asdict(self.indices).items()},
            "unidentifiable": list(self.unidentifiable),
            "null_space": [{"dependent": d.dependent,
                            "terms": [{"name": n, "coefficient": float(c)} for n, c in d.terms]}
                           for d in self.null_space],
            "correlated": [{"a": a, "b": b, "rho": float(r)} for a, b, r in self.correlated],
            "base_parameters": list(self.base), "redundant": list(self.redundant), "min_poses": self.min_poses,
            "dropped": self.dropped_lines(),
            "rule": {"std_multiple": self.options.std_multiple, "noise_sigma_m": self.noise_sigma,
                     "singular_value_threshold": self.threshold, "rtol": self.options.rtol,
                     "scales": "prior standard deviations" if self.options.length_scale is None else "given",
                     "base_method": self.options.base_method, "text": self.rule_text()},
        }

    def to_text(self) -> str:
        """A few lines for people (what the CLI prints)."""
        s = self.singular_values
        lines = [f"{self.n_parameters} parameters, {self.n_poses} poses ({self.n_rows} rows): rank {self.rank}"
                 + (" (full)" if self.identifiable else f" (deficient by {self.n_parameters - self.rank})"),
                 f"singular values [m per prior sigma]: max {s[0]:.4g}, min {s[-1]:.3g}; "
                 f"condition number {self.condition_number:.4g}",
                 self.rule_text() + ".",
                 "observability indices: " + ", ".join(f"{k.upper()} {v:.4g}" for k, v in asdict(self.indices).items())]
        if self.null_space:
            lines.append(f"not identifiable from these poses ({len(self.null_space)} null-space directions):")
            lines += [f"  {d.describe()}" for d in self.null_space]
            lines.append(f"base parameter set ({len(self.base)}, {self.options.base_method}) drops:")
            lines += [f"  {line}" for line in self.dropped_lines()]
        else:
            lines.append("every parameter is identifiable.")
        if self.correlated:
            lines.append(f"strongly correlated pairs (|rho| > {self.options.correlation_threshold:g}):")
            lines += [f"  {a} ~ {b}: rho = {r:+.3f}" for a, b, r in self.correlated]
        return "\n".join(lines)


def _json_float(x: float) -> float | None:
    """JSON has no infinity: an infinite condition number (rank deficient) is written as null."""
    return float(x) if np.isfinite(x) else None


# ------------------------------------------------------------------ pieces
def scaled_jacobian(rig: Rig, q: np.ndarray, dk: np.ndarray | None = None,
                    options: AnalysisOptions = AnalysisOptions()) -> np.ndarray:
    """The stacked Jacobian with columns in scaled units.

    Args:
        rig: The rig; its selection sets the columns.
        q: (n, n_joints) poses [rad or m].
        dk: (p,) linearisation point [m, rad]; None = the nominal robot.

    Returns:
        (2 L n, p) ``d spots / d (dk / scale)`` [m per scaled unit].
    """
    _, J = laser_screen(rig).spots_and_jacobian(q, dk)
    return J.reshape(-1, J.shape[-1]) * options.scales(rig)


def observability_indices(singular_values: np.ndarray, n_poses: int, rank: int | None = None) -> ObservabilityIndices:
    """O1-O5 from the descending singular values (p,) of a scaled Jacobian of ``n_poses`` poses."""
    s = np.asarray(singular_values, dtype=float)
    if s.size == 0 or (rank is not None and rank < s.size) or s[-1] <= 0:
        return ObservabilityIndices(0.0, 0.0, 0.0, 0.0, 0.0)
    o1 = float(np.exp(np.mean(np.log(s))) / np.sqrt(n_poses))
    return ObservabilityIndices(o1=o1, o2=float(s[-1] / s[0]), o3=float(s[-1]), o4=float(s[-1] ** 2 / s[0]),
                                o5=float(1.0 / np.sum(1.0 / s)))


def rank_threshold(singular_values: np.ndarray, sigma: float, std_multiple: float, rtol: float) -> float:
    """The rank rule's singular-value threshold: ``max(sigma / std_multiple, rtol · s_max)``.

    Args:
        singular_values: (p,) descending, of the prior-scaled Jacobian [m per scaled unit].
        sigma: Camera noise per coordinate [m].
        std_multiple: Largest predicted standard deviation, in scaled units, of an identifiable direction.
        rtol: Relative floor (numerical zero).
    """
    s = np.asarray(singular_values)
    top = float(s[0]) if s.size else 0.0
    return max(sigma / std_multiple, rtol * top)


def numerical_rank(singular_values: np.ndarray, threshold: float) -> int:
    """Number of singular values at or above ``threshold`` (and positive)."""
    s = np.asarray(singular_values)
    return int(np.sum((s >= threshold) & (s > 0)))


def correlated_pairs(A: np.ndarray, names: tuple[str, ...], threshold: float) -> tuple[tuple[str, str, float], ...]:
    """Pairs of columns of a full-rank ``A`` whose estimates correlate with ``|ρ| > threshold``.

    The correlation is that of ``(AᵀA)⁻¹``, computed from the SVD of ``A``
    (no normal equations).
    """
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    X = Vt.T / s  # C = X Xᵀ
    C = X @ X.T
    d = np.sqrt(np.diag(C))
    rho = C / np.outer(d, d)
    i, j = np.triu_indices(len(names), k=1)
    strong = np.abs(rho[i, j]) > threshold
    pairs = sorted(zip(i[strong], j[strong]), key=lambda ij: -abs(rho[ij]))
    return tuple((names[a], names[b], float(rho[a, b])) for a, b in pairs)


# ------------------------------------------------------------------ entry point
@single_threaded
def analyze(rig: Rig, q: np.ndarray, dk: np.ndarray | None = None,
            options: AnalysisOptions = AnalysisOptions()) -> IdentifiabilityReport:
    """Identifiability of the rig's parameter selection from the poses ``q``.

    Args:
        rig: The rig; analyse another selection with ``rig.with_parameters``
            (``rig.parameter_set("full")`` is the generic six-per-origin model).
        q: (n, n_joints) poses [rad or m].
        dk: (p,) linearisation point [m, rad]; None = the nominal robot.
        options: Scaling, tolerances and the base-set method.

    Raises:
        InputError: no poses.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[0] == 0:
        raise InputError("no poses to analyse.", hint="Give at least one pose.")
    A = scaled_jacobian(rig, q, dk, options)
    n_rows = A.shape[0]
    return analyze_matrix(A, rig, q.shape[0], n_rows, options.sigma(rig), options,
                          min_poses(rig) if n_rows < len(rig.parameters) else None)


def analyze_matrix(A: np.ndarray, rig: Rig, n_poses: int, n_rows: int, sigma: float,
                   options: AnalysisOptions = AnalysisOptions(), fewest_poses: int | None = None,
                   measured: str = "the spots") -> IdentifiabilityReport:
    """The report of a prior-scaled Jacobian ``A`` (r, p) of the rig's selection: the rank rule, base set, null
    directions, correlations and indices of :func:`analyze`, for any measurement kind.

    Args:
        A: (r, p) [m per scaled unit]; its rows may be compressed (``Qᵀ A`` with ``Q`` orthonormal: the rows of a
            kind's Jacobian with its nuisance projected out), which changes none of the figures.
        rig: The rig whose selection names the columns.
        n_poses: Number of poses.
        n_rows: Measurement rows behind ``A``.
        sigma: The noise of the rule [m] (raised to :data:`SIGMA_FLOOR`).
        options: Tolerances and the base-set method.
        fewest_poses: The fewest poses that could give full rank, when ``n_rows`` is below ``p``.
        measured: What the data measure, for the messages.
    """
    names = rig.parameters.names
    sigma = max(float(sigma), SIGMA_FLOOR)
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    s = np.concatenate([s, np.zeros(len(names) - s.size)])  # fewer rows than parameters
    threshold = rank_threshold(s, sigma, options.std_multiple, options.rtol)
    rank = numerical_rank(s, threshold)
    base = identifiable_base(A, rank, threshold, options.base_method, rig)
    V_null = _null_basis(A, Vt, rank)
    in_null = np.sum(V_null**2, axis=1) > options.null_tol
    directions = null_directions(A, base, names, options.term_threshold, options.max_terms)
    base_names = tuple(names[i] for i in base)
    return IdentifiabilityReport(
        parameters=names, n_poses=n_poses, n_rows=n_rows, rank=rank, singular_values=s, threshold=threshold,
        noise_sigma=sigma, condition_number=float(s[0] / s[-1]) if rank == len(names) else float("inf"),
        indices=observability_indices(s, n_poses, rank),
        unidentifiable=tuple(n for n, bad in zip(names, in_null) if bad), null_space=directions,
        correlated=correlated_pairs(A[:, base], base_names, options.correlation_threshold) if base else (),
        base=base_names, redundant=tuple(n for n in names if n not in set(base_names)),
        min_poses=fewest_poses if rank < len(names) and n_rows < len(names) else None,
        options=options, measured=measured)


def identifiable_base(A: np.ndarray, rank: int, threshold: float, method: str, rig: Rig) -> tuple[int, ...]:
    """Base columns of ``A`` that are themselves identifiable by the rank rule.

    The ``method``'s choice of ``rank`` columns (:func:`base_columns`) is kept when
    the smallest singular value of those columns is at or above ``threshold``;
    otherwise QR with column pivoting is tried, and then one column fewer, until
    the set passes. (The ``ordered`` rule can keep a column that is only nearly
    independent of its predecessors when a better-conditioned member of the
    same redundancy exists.)
    """
    demoted = intermediate_fixed_origins(rig)
    for r in range(rank, 0, -1):
        for m in dict.fromkeys((method, "qr")):
            base = base_columns(A, r, m, rig.parameters, demoted)
            if np.linalg.svd(A[:, list(base)], compute_uv=False)[-1] >= threshold:
                return base
    return ()


def _null_basis(A: np.ndarray, Vt: np.ndarray, rank: int) -> np.ndarray:
    """(p, p - rank) orthonormal basis of the null space of A."""
    p = A.shape[1]
    if Vt.shape[0] < p:  # fewer rows than columns: complete the basis
        _, _, Vt = np.linalg.svd(A, full_matrices=True)
    return Vt[rank:].T


def min_poses(rig: Rig) -> int:
    """``ceil(p / (2 L))``: the fewest poses that give as many equations as parameters."""
    return math.ceil(len(rig.parameters) / (2 * len(rig.frame_names)))


FIX = ('set preset = "auto" in the setup\'s parameters section (the toolkit then picks an identifiable base set), or write one with '
       '`calib analyze --base-setup FILE` and run with --setup FILE')
"""The exact fix a refusal of a redundant selection names."""


def require_identifiable(report: IdentifiabilityReport, path=None) -> None:
    """Raise :class:`IdentifiabilityError` unless every parameter is identifiable.

    The error names the redundant parameters with the parameters each moves
    the spots like, the rule's figures, and the fix: the minimum number of
    poses when more poses would help, else ``preset = "auto"`` or
    ``calib analyze --base-setup FILE``.
    """
    if report.identifiable:
        return
    p, n = report.n_parameters, report.n_poses
    if report.min_poses is not None:
        raise IdentifiabilityError(
            f"{n} pose{'s' if n != 1 else ''} give {report.n_rows} equations for {p} parameters: at least "
            f"{report.min_poses} poses are needed (ceil({p} / {report.n_rows // max(n, 1) or 1})).",
            unidentifiable=(), min_poses=report.min_poses, path=path,
            hint=f"Measure at least {report.min_poses} poses (many more, spread over the workspace, for accuracy "
                 "with noise), or estimate with a prior.")
    named = "; ".join(report.dropped_lines()[:8]) + (f"; and {len(report.redundant) - 8} more"
                                                     if len(report.redundant) > 8 else "")
    if report.structural is False:
        advice = (f"Add poses that move every joint (the {n} poses are too alike), or {FIX}, or estimate with "
                  "a prior.")
    else:
        advice = (("More poses will not help: these parameters move the spots like others. " if report.structural
                   else "") + f"Remove them from the selection: {FIX}.")
    raise IdentifiabilityError(
        f"the data cannot determine {p - report.rank} of the {p} selected parameters ({report.rule_text()}): "
        f"{named}.", unidentifiable=report.redundant, min_poses=None, path=path, hint=advice)


def check_identifiable(rig: Rig, data: MeasurementSet, options: AnalysisOptions = AnalysisOptions(), *,
                       generic_seed: int = 0) -> IdentifiabilityReport:
    """Raise when the data cannot determine every selected parameter; run before estimating without a prior.

    Args:
        rig: The rig and its parameter selection.
        data: The poses (the measured spots are not used).
        options: The rank rule (default: the setup's prior scales and noise).
        generic_seed: Seed of the generic pose sample, ten times the data's size (at
            least 200 poses), that tells structural deficiencies (more poses will not
            help) from pose-limited ones.

    Returns:
        The :class:`IdentifiabilityReport`, when the data are sufficient.

    Raises:
        IdentifiabilityError: too few poses (naming the minimum), or redundant
            parameters (naming them, their partners, and the fix).
    """
    if len(data) == 0:
        raise IdentifiabilityError(
            f"0 poses give 0 equations for {len(rig.parameters)} parameters: at least {min_poses(rig)} poses are "
            "needed.", min_poses=min_poses(rig), path=data.source, hint="Measure poses, or estimate with a prior.")
    report = analyze(rig, data.q, options=options)
    if not report.identifiable and report.min_poses is None:
        structural = None
        try:
            n = max(10 * len(data), 200, 4 * min_poses(rig))  # ten times the data: "more poses" as a user would try
            generic = sample_poses(rig, n, np.random.default_rng(generic_seed))
            structural = analyze(rig, generic, options=options).rank <= report.rank
        except SetupError:
            pass
        report = dataclasses.replace(report, structural=structural)
    require_identifiable(report, path=data.source)
    return report
