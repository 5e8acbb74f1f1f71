"""Identifiability: what a set of poses can estimate. 

Everything here works on the stacked Jacobian of eq. (15) at a set of poses,
with its columns **scaled by parameter units**: a length column is multiplied
by ``length_scale`` (default 10 mm) and an angle column by ``angle_scale``
(default 1 deg), the size of the paper's errors. One scaled unit of every
parameter then moves the spots by a comparable amount, so singular values,
condition numbers and null-space coefficients compare lengths with angles
fairly. (Scaling by column norms would hide a parameter the poses barely
excite; unit scaling shows it as a small singular value.)

From the scaled Jacobian ``A`` (2 L n, p) the report gives

* the rank (singular values below ``rtol · σ_max`` count as zero), the
  singular values and the condition number ``σ_max / σ_min``;
* Sun & Hollerbach's observability indices O1-O5;
* the directions of parameter space the data cannot see, each named by its
  few dominant parameters, and the parameters that are not identifiable one
  by one;
* strongly correlated parameter pairs;
* a base parameter set: a largest identifiable subset of the selection
  (:mod:`calib.analysis.base_parameters`).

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

from dataclasses import asdict, dataclass, field

import numpy as np

from calib.threads import single_threaded
from calib.analysis.base_parameters import BASE_METHODS, NullDirection, base_columns, intermediate_fixed_origins, null_directions
from calib.errors import IdentifiabilityError, InputError
from calib.model.rig import Rig


@dataclass(frozen=True)
class AnalysisOptions:
    """Options of :func:`analyze`.

    Attributes:
        length_scale: One scaled unit of a length parameter [m].
        angle_scale: One scaled unit of an angle parameter [rad].
        rtol: Singular values below ``rtol · σ_max`` count as zero.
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

    length_scale: float = 0.010
    angle_scale: float = float(np.deg2rad(1.0))
    rtol: float = 1e-8
    null_tol: float = 1e-4
    correlation_threshold: float = 0.9
    term_threshold: float = 0.1
    max_terms: int = 4
    base_method: str = "ordered"

    def __post_init__(self) -> None:
        if self.base_method not in BASE_METHODS:
            raise InputError(f"base_method must be one of {', '.join(BASE_METHODS)}, not '{self.base_method}'.",
                             key="base_method")
        if not (self.length_scale > 0 and self.angle_scale > 0 and 0 < self.rtol < 1):
            raise InputError("length_scale and angle_scale must be positive and 0 < rtol < 1.")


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
        rank: Numerical rank of the scaled Jacobian.
        singular_values: (p,) descending [m per scaled unit].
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
    """

    parameters: tuple[str, ...]
    n_poses: int
    n_rows: int
    rank: int
    singular_values: np.ndarray
    condition_number: float
    indices: ObservabilityIndices
    unidentifiable: tuple[str, ...]
    null_space: tuple[NullDirection, ...]
    correlated: tuple[tuple[str, str, float], ...]
    base: tuple[str, ...]
    redundant: tuple[str, ...]
    min_poses: int | None
    options: AnalysisOptions = field(default_factory=AnalysisOptions)

    @property
    def n_parameters(self) -> int:
        return len(self.parameters)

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
            "scaling": {"length_scale_m": self.options.length_scale, "angle_scale_rad": self.options.angle_scale,
                        "rtol": self.options.rtol, "base_method": self.options.base_method},
        }

    def to_text(self) -> str:
        """A few lines for people (what the CLI prints)."""
        s = self.singular_values
        lines = [f"{self.n_parameters} parameters, {self.n_poses} poses ({self.n_rows} rows): rank {self.rank}"
                 + (" (full)" if self.identifiable else f" (deficient by {self.n_parameters - self.rank})"),
                 f"singular values [m per 10 mm / 1 deg unit]: max {s[0]:.4g}, min {s[-1]:.3g}; "
                 f"condition number {self.condition_number:.4g}",
                 "observability indices: " + ", ".join(f"{k.upper()} {v:.4g}" for k, v in asdict(self.indices).items())]
        if self.null_space:
            lines.append(f"not identifiable from these poses ({len(self.null_space)} null-space directions):")
            lines += [f"  {d.describe()}" for d in self.null_space]
            lines.append(f"base parameter set ({len(self.base)}, {self.options.base_method}): drops "
                         + ", ".join(self.redundant))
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
    _, J = rig.spots_and_jacobian(q, dk)
    return J.reshape(-1, J.shape[-1]) * rig.parameters.scale(options.length_scale, options.angle_scale)


def observability_indices(singular_values: np.ndarray, n_poses: int, rank: int | None = None) -> ObservabilityIndices:
    """O1-O5 from the descending singular values (p,) of a scaled Jacobian of ``n_poses`` poses."""
    s = np.asarray(singular_values, dtype=float)
    if s.size == 0 or (rank is not None and rank < s.size) or s[-1] <= 0:
        return ObservabilityIndices(0.0, 0.0, 0.0, 0.0, 0.0)
    o1 = float(np.exp(np.mean(np.log(s))) / np.sqrt(n_poses))
    return ObservabilityIndices(o1=o1, o2=float(s[-1] / s[0]), o3=float(s[-1]), o4=float(s[-1] ** 2 / s[0]),
                                o5=float(1.0 / np.sum(1.0 / s)))


def numerical_rank(singular_values: np.ndarray, rtol: float) -> int:
    """Number of singular values above ``rtol`` times the largest."""
    s = np.asarray(singular_values)
    return int(np.sum(s > rtol * s[0])) if s.size and s[0] > 0 else 0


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
    names = rig.parameters.names
    A = scaled_jacobian(rig, q, dk, options)
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    s = np.concatenate([s, np.zeros(len(names) - s.size)])  # fewer rows than parameters
    rank = numerical_rank(s, options.rtol)
    base = base_columns(A, rank, options.base_method, rig.parameters, intermediate_fixed_origins(rig))
    V_null = _null_basis(A, Vt, rank)
    in_null = np.sum(V_null**2, axis=1) > options.null_tol
    directions = null_directions(A, base, names, options.term_threshold, options.max_terms)
    base_names = tuple(names[i] for i in base)
    n_rows = A.shape[0]
    return IdentifiabilityReport(
        parameters=names, n_poses=q.shape[0], n_rows=n_rows, rank=rank, singular_values=s,
        condition_number=float(s[0] / s[-1]) if rank == len(names) else float("inf"),
        indices=observability_indices(s, q.shape[0], rank),
        unidentifiable=tuple(n for n, bad in zip(names, in_null) if bad), null_space=directions,
        correlated=correlated_pairs(A[:, base], base_names, options.correlation_threshold) if base else (),
        base=base_names, redundant=tuple(n for n in names if n not in set(base_names)),
        min_poses=-(-len(names) // (2 * rig.n_lasers)) if rank < len(names) and rank == n_rows else None,
        options=options)


def _null_basis(A: np.ndarray, Vt: np.ndarray, rank: int) -> np.ndarray:
    """(p, p - rank) orthonormal basis of the null space of A."""
    p = A.shape[1]
    if Vt.shape[0] < p:  # fewer rows than columns: complete the basis
        _, _, Vt = np.linalg.svd(A, full_matrices=True)
    return Vt[rank:].T


def require_identifiable(report: IdentifiabilityReport) -> None:
    """Raise :class:`IdentifiabilityError` unless every parameter is identifiable.

    The error names the unidentifiable parameters, the base set's redundant
    ones in its message, and the minimum number of poses when more poses
    would help.
    """
    if report.identifiable:
        return
    if report.min_poses is not None:
        why = f"{report.n_poses} poses give {report.n_rows} equations for {report.n_parameters} parameters"
        hint = f"Measure at least {report.min_poses} poses (more in practice), or add a prior."
    else:
        why = f"the Jacobian has rank {report.rank} < {report.n_parameters}"
        hint = ("Estimate a base parameter set instead (`calib analyze --base-setup FILE`), or add a prior. "
                f"Redundant: {', '.join(report.redundant)}.")
    raise IdentifiabilityError(f"the data cannot determine every selected parameter: {why}.",
                               unidentifiable=report.unidentifiable, min_poses=report.min_poses, hint=hint)
