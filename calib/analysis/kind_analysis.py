"""Identifiability and predicted accuracy for any measurement kind: the design's Jacobian with the gauge fixed and
the nuisance projected out.

A kind measures the robot against unknowns of its own (socket centres, a tracker's pose, planes). What its data can
estimate of the robot is what is left of the robot's columns once the nuisance columns are projected out
(:func:`calib.analysis.gauge._projected_robot_block`) and the gauge (the origins a base motion reproduces,
:func:`calib.analysis.gauge.gauge_names`) is dropped. On that matrix :func:`design` gives the rank rule, the base
set, the null directions and the observability indices of :mod:`calib.analysis.identifiability`; laser spots, with
no nuisance and no gauge, give exactly the spots analysis.

**The predicted held-out figure** (Cramér–Rao): with ``C = σ² (A_bᵀ A_b)⁻¹`` the covariance of the base set
(scaled units) and ``A_ref`` the same projected Jacobian of held-out poses of the kind (their own nuisance re-fitted,
as sockets' held-out placements are scored; the other kinds' "re-registered" figure), the RMS model error of the
held-out residual rows is ``sqrt(trace(A_ref,b C A_ref,bᵀ) / m_ref)`` [m; a kind's angle rows count in metres
through its ``σ / σ_angle`` weight]. It is the model's error alone, without the held-out measurements' own noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.analysis.gauge import _projected_robot_block, gauge_names
from calib.analysis.identifiability import AnalysisOptions, IdentifiabilityReport, analyze_matrix
from calib.measurements.stack import observe
from calib.measurements.kinds import kind_of
from calib.model.rig import Rig
from calib.threads import single_threaded


@dataclass(frozen=True)
class Design:
    """The robot columns a data set determines, gauge dropped and nuisance projected out.

    Attributes:
        rig: The rig with the non-gauge parameters as its selection (the columns of ``A``).
        A: (r, p_free) [m per scaled unit]: ``Q2ᵀ (I - P_nu) J_robot · scales`` (rows compressed, figures kept).
        gauge: The parameters dropped as the gauge.
        n_poses: Poses of the data.
        n_rows: Measurement rows of the data.
        n_nuisance: The kind's nuisance parameters projected out.
        sigma: The kind's noise per row [m] (the setup's).
    """

    rig: Rig
    A: np.ndarray
    gauge: tuple[str, ...]
    n_poses: int
    n_rows: int
    n_nuisance: int
    sigma: float


def design(rig: Rig, data, options: AnalysisOptions = AnalysisOptions()) -> Design:
    """The projected, prior-scaled Jacobian of ``data`` (a data set of the rig's kind) at the nominal robot.

    Args:
        rig: The rig; its selection is the candidate set.
        data: The poses and what the kind needs of them (labels; the measured values are not used).
        options: The scales (default: the setup's prior).
    """
    observation = observe(rig, data)  # one set's kind, or several sets stacked
    p = len(rig.parameters)
    _, J = observation.evaluate(np.zeros(p), observation.nuisance.initial)
    J = np.array(J, dtype=float)
    J[:, :p] *= options.scales(rig)
    gauge = gauge_names(rig)
    keep = [i for i, name in enumerate(rig.parameters.names) if name not in set(gauge)]
    A = J[:, :p] if J.shape[1] == p else _projected_robot_block(J, p)[0]
    free = rig if len(keep) == p else rig.with_parameters(rig.parameter_set(
        "custom", tuple(rig.parameters.names[i] for i in keep), error_model=rig.parameters.error_model))
    return Design(free, A[:, keep], gauge, len(data), observation.n_data, len(observation.nuisance),
                  float(observation.sigma))


@dataclass(frozen=True)
class KindAnalysis:
    """What a design of any kind can estimate, and how well.

    Attributes:
        kind: The measurement kind.
        report: The rank rule's report over the non-gauge parameters (:class:`IdentifiabilityReport`).
        gauge: The parameters fixed as the gauge.
        n_nuisance: Nuisance parameters projected out.
        n_candidates: The selection before the gauge is dropped.
        predicted_rms: Predicted RMS model error of held-out residual rows [m] (module docstring); None without
            reference poses; inf when the base set is empty.
        reference_poses: Held-out poses of the prediction.
    """

    kind: str
    report: IdentifiabilityReport
    gauge: tuple[str, ...]
    n_nuisance: int
    n_candidates: int
    predicted_rms: float | None = None
    reference_poses: int = 0

    def to_text(self) -> str:
        """The report's lines, after one line of what was projected out, and the prediction."""
        head = (f"measurement kind {self.kind}: {self.n_candidates} candidate parameters, {len(self.gauge)} fixed as "
                f"the gauge, {self.n_nuisance} nuisance parameters projected out")
        lines = [head, self.report.to_text()]
        if self.predicted_rms is not None:
            lines.append(f"predicted held-out RMS model error (Cramér-Rao, base set, {self.reference_poses} "
                         f"reference poses, nuisance re-fitted): {1e3 * self.predicted_rms:.4g} mm per residual row")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        doc = {"kind": self.kind, "n_candidates": self.n_candidates, "gauge": list(self.gauge),
               "n_nuisance": self.n_nuisance, **self.report.as_dict()}
        if self.predicted_rms is not None:
            doc["predicted"] = {"held_out_rms_m": self.predicted_rms if math.isfinite(self.predicted_rms) else None,
                                "reference_poses": self.reference_poses,
                                "rule": "Cramér-Rao of the base set; reference poses' nuisance re-fitted; model error "
                                        "only"}
        return doc


def base_covariance(d: Design, report: IdentifiabilityReport) -> tuple[list[int], np.ndarray]:
    """Columns of the base set in ``d.A`` and their covariance ``σ² (A_bᵀ A_b)⁻¹`` [scaled units²]."""
    names = d.rig.parameters.names
    cols = [names.index(n) for n in report.base]
    if not cols:
        return cols, np.zeros((0, 0))
    _, s, Vt = np.linalg.svd(d.A[:, cols], full_matrices=False)
    X = Vt.T / s
    return cols, report.noise_sigma**2 * (X @ X.T)


def predicted_rms(d: Design, report: IdentifiabilityReport, reference: Design) -> float:
    """RMS model error [m] of ``reference``'s residual rows predicted from ``d``'s base-set covariance."""
    cols, C = base_covariance(d, report)
    if not cols:
        return math.inf
    B = reference.A[:, cols]
    return float(np.sqrt(np.trace(B @ C @ B.T) / reference.n_rows))


def sample_design_data(rig: Rig, n: int, rng: np.random.Generator):
    """``n`` poses valid for the rig's kind and their noise-free data on the nominal robot (the kind's
    ``sample_poses`` and ``simulate_set``)."""
    kind = kind_of(rig)
    zero = np.zeros(len(rig.parameters))
    return kind.simulate_set(rig, kind.sample_poses(rig, n, rng), zero, rng, False)[0]


@single_threaded
def analyze_kind(rig: Rig, data, options: AnalysisOptions = AnalysisOptions(), reference=None) -> KindAnalysis:
    """Identifiability of the rig's selection from ``data`` of its kind, gauge fixed and nuisance projected out,
    with the predicted held-out figure on ``reference`` (a data set of the kind) when given.

    Args:
        rig: The rig; its selection is the candidate set.
        data: The design (poses and labels; measured values unused).
        options: The rank rule; its ``noise_sigma`` replaces the kind's σ when given.
        reference: Held-out poses of the kind for the prediction.
    """
    d = design(rig, data, options)
    sigma = d.sigma if options.noise_sigma is None else options.noise_sigma
    rows_per_pose = max(1, d.n_rows // max(d.n_poses, 1))
    p = len(d.rig.parameters)
    fewest = math.ceil((p + d.n_nuisance) / rows_per_pose) if d.A.shape[0] < p else None
    measured = getattr(kind_of(rig), "MEASURED", "the measurements")
    report = analyze_matrix(d.A, d.rig, d.n_poses, d.n_rows, sigma, options, fewest, measured)
    prediction, n_ref = None, 0
    if reference is not None:
        prediction, n_ref = predicted_rms(d, report, design(rig, reference, options)), len(reference)
    return KindAnalysis(rig.kind, report, d.gauge, d.n_nuisance, len(rig.parameters), prediction, n_ref)
