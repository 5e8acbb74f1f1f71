"""Is a calibration determined away from its data? The correction it makes against its predicted error.

A fit can converge, match its data and still leave the robot no better (or worse) than the nominal one at the
poses it was not measured in: one table seen from 60 touches determines the link lengths along the table's
normal and little else, a tracker on 37 postures of one arm leaves many combinations to the prior. The rank rule
(:func:`calib.analysis.gauge.unseen_directions`) refuses what the data cannot see at their own poses; this check
looks at the rest of the reach.

Over poses drawn uniformly within the joint ranges (:attr:`calib.model.rig.Rig.sampling_ranges`), with one rigid
motion of all the tool frames removed (what a check of the calibrated robot against the true one removes: the
base's placement is not the calibration's business), it compares:

* the **correction**: the RMS distance between the tool frames of the calibrated and of the nominal robot (their
  origins: the lasers' for laser spots, the measured link's for the other kinds, not the marker, tool or touch
  point offset from it; :func:`checked_frames` says which in the report);
* the **predicted error**: the RMS distance the estimate's covariance predicts between the calibrated and the
  true robot's frames (Cramér-Rao, as :func:`calib.analysis.frame_error.predicted_frame_error`, the prior and
  the nuisance's uncertainty included since the covariance is the posterior's, marginal over the nuisance).

If the estimate were unbiased with that covariance, the correction would be the true error plus the estimation
error, so ``E |correction|² = |true|² + predicted²``, and the calibrated robot is expected to be worse than the
nominal one (``predicted² > |true|²``) when ``predicted > correction / √2``. That is the warning's threshold
(:data:`NOT_DETERMINED`): the correction is then not established by the data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calib.analysis.identifiability import UNSEEN_LENGTH, predicted_length
from calib.model.chain import point_velocities, rigid_motion_columns
from calib.model.rig import Rig

NOT_DETERMINED = 1.0 / math.sqrt(2.0)
"""The check fails when the predicted error exceeds this fraction of the correction [-] (module docstring)."""

POSES = 200
"""Poses drawn within the joint ranges for the check."""


@dataclass(frozen=True)
class WorkspaceCheck:
    """The calibration's correction and predicted error over the joint ranges, one rigid motion removed.

    Attributes:
        correction: RMS distance between the calibrated and the nominal tool frames [m].
        predicted: RMS distance the covariance predicts between the calibrated and the true tool frames [m];
            NaN when the covariance is not finite (no noise estimate).
        poses: Poses drawn uniformly within the joint ranges.
        seed: The seed of their draw.
        frames: What the distances are measured at, in words (:func:`checked_frames`): the lasers' origins, or the
            measured link's origin (not a marker, tool or touch point offset from it).
    """

    correction: float
    predicted: float
    poses: int
    seed: int
    frames: str = "the rig's tool frames"

    @property
    def ratio(self) -> float:
        """``predicted / correction`` [-] (inf for no correction)."""
        return self.predicted / self.correction if self.correction > 0 else math.inf

    @property
    def determined(self) -> bool:
        """False when the correction is not established by the data (``ratio > NOT_DETERMINED``); True when the
        prediction is unknown (NaN)."""
        return not (self.ratio > NOT_DETERMINED)

    def as_dict(self) -> dict:
        return {"correction_mm": 1e3 * self.correction, "predicted_mm": 1e3 * self.predicted,
                "ratio": self.ratio, "threshold": NOT_DETERMINED, "determined": self.determined,
                "poses": self.poses, "seed": self.seed, "rigid_motion_removed": True, "measured_at": self.frames}

    def sentence(self, capital: bool = True) -> str:
        """One line for the report (``capital``: starting with a capital letter): the two figures and what they
        mean."""
        predicted = (predicted_length(self.predicted) if math.isfinite(self.predicted) else
                     "not known (the covariance is not finite: directions with no bound from the data or the prior)")
        if self.predicted > UNSEEN_LENGTH and math.isfinite(self.predicted):
            predicted += " (directions the data do not see and the prior does not bound)"
        figures = (f"over {self.poses} poses drawn within the joint ranges (one rigid motion removed), the calibration "
                   f"moves {self.frames} by {1e3 * self.correction:.3g} mm RMS and its predicted error there is "
                   f"{predicted}")
        if capital:
            figures = f"{figures[0].upper()}{figures[1:]}"
        if self.determined:
            return f"{figures}."
        return (f"{figures}: the correction is not established by the data away from the "
                "measured poses, and the calibrated robot may be no better than the nominal one there. Measure poses "
                "spread over the joint ranges, add a second kind of measurement, or estimate fewer parameters.")


def checked_frames(rig: Rig) -> str:
    """What :func:`workspace_check` measures at, in words: the rig's tool frames' origins, which are the lasers'
    (a set measured with the laser module) or the origin of the measured link (the set's ``[measurement]`` link:
    a marker's, a tool point's or a touch point's offset from it is the kind's nuisance, not part of the check)."""
    link = rig.setup.measurement.link
    if link is None:
        return f"the lasers' origins ({', '.join(rig.frame_names)})"
    return f"the origin of the measured link '{link}'"


def rigid_basis(points: np.ndarray) -> np.ndarray:
    """(3 m, 6) orthonormal basis of the rigid motions of ``points`` (m, 3) [m], stacked point after point."""
    return np.linalg.qr(rigid_motion_columns(points).reshape(-1, 6))[0]


def workspace_check(rig: Rig, dk: np.ndarray, covariance: np.ndarray, *, poses: int = POSES,
                    seed: int = 0) -> WorkspaceCheck:
    """The correction of ``dk`` and its predicted error over poses within the joint ranges.

    Args:
        rig: The rig of the estimated selection (``dk``'s layout); its tool frames are the ones checked (the lasers
            for spots, the measured link otherwise).
        dk: (p,) the estimated errors [m, rad].
        covariance: (p, p) their covariance [m², rad², m·rad], marginal over the nuisance.
        poses: Poses to draw.
        seed: Seed of the draw (the check is reproducible).
    """
    lo, hi = rig.sampling_ranges.T
    q = np.random.default_rng(seed).uniform(lo, hi, (poses, len(lo)))
    dk = np.asarray(dk, dtype=float)
    oMf, J_joint = rig.model.tool_placements_and_joint_jacobian(q, dk)
    calibrated = oMf[..., :3, 3]  # (n, T, 3)
    nominal = rig.model.tool_placements(q, np.zeros_like(dk))[..., :3, 3]
    m = calibrated.shape[0] * calibrated.shape[1]
    Q = rigid_basis(calibrated.reshape(-1, 3))
    d = (calibrated - nominal).reshape(-1)
    d = d - Q @ (Q.T @ d)
    C = np.asarray(covariance, dtype=float)
    predicted = math.nan
    if len(dk) and np.all(np.isfinite(C)):
        w, V = np.linalg.eigh(0.5 * (C + C.T))
        G = point_velocities(calibrated, J_joint).reshape(-1, len(dk))  # (3 m, p)
        M = G @ (V * np.sqrt(np.clip(w, 0.0, None)))
        M = M - Q @ (Q.T @ M)
        predicted = float(np.sqrt(np.sum(M**2) / m))
    return WorkspaceCheck(float(np.sqrt(np.sum(d**2) / m)), predicted, poses, seed, checked_frames(rig))


__all__ = ["NOT_DETERMINED", "POSES", "WorkspaceCheck", "checked_frames", "rigid_basis", "workspace_check"]
