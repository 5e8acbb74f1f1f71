"""Outlying spots: the camera's misdetections, found in the residuals of a fit.

A spot is an outlier when its residual distance (measured minus predicted, 2-D)
exceeds ``threshold`` times the noise standard deviation per coordinate
``sigma``. The default threshold, :data:`THRESHOLD` = 3.5, gives Gaussian noise
the false-alarm rate of the familiar one-dimensional 3σ rule: the distance of a
2-D Gaussian residual exceeds ``t σ`` with probability ``exp(-t² / 2)``, 0.22 %
for 3.5 (1.1 % for 3). When ``sigma`` is not given it is estimated from the
residuals of the spots within the threshold (:func:`inlier_sigma`, started from
the MAD of :func:`robust_sigma`), so that the outliers do not inflate it.

Outliers are meaningful after a robust fit (``LMOptions(loss="huber")``, or
``soft_l1`` / ``cauchy``): a least-squares fit spreads a large error over many
spots, which hides it (masking) and flags good spots (swamping).

:func:`reject_outliers` is the iterative alternative: fit, drop the poses with
an outlying spot, refit, and repeat until the kept set stops changing. It drops
whole poses, because the estimators take complete poses (every beam) only;
with 3 beams and 5 % bad spots, about 14 % of the poses go.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from calib.analysis.identifiability import min_poses
from calib.errors import IdentifiabilityError
from calib.estimators import CalibrationResult, calibrate
from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.prior import Prior
from calib.measurements.dataset import MeasurementSet
from calib.model.rig import Rig

log = logging.getLogger(__name__)

THRESHOLD = 3.5
"""Default outlier threshold, in noise standard deviations of the 2-D residual distance."""
MAD_TO_SIGMA = 1.4826
"""Median absolute deviation to standard deviation, for Gaussian data."""


@dataclass(frozen=True)
class Outlier:
    """One spot whose residual is beyond the threshold.

    Attributes:
        pose: Index of the pose in the data set.
        line: Line of the pose in the measurement file, or None when the data
            are not from a file.
        beam: Laser name.
        residual: (2,) measured minus predicted (y, z) [m].
        distance: Length of ``residual`` [m].
        sigmas: ``distance / sigma``: the residual in noise standard deviations.
    """

    pose: int
    line: int | None
    beam: str
    residual: np.ndarray
    distance: float
    sigmas: float

    @property
    def distance_mm(self) -> float:
        """``distance`` [mm]."""
        return 1e3 * self.distance


@dataclass(frozen=True)
class OutlierReport:
    """The outlying spots of a data set against one estimate.

    Attributes:
        outliers: Largest residual first.
        sigma: Noise standard deviation per coordinate used for the threshold [m].
        sigma_estimated: True when ``sigma`` was estimated robustly from the residuals.
        threshold: In units of ``sigma``.
        n_spots: Number of spots examined (poses x beams).
    """

    outliers: tuple[Outlier, ...]
    sigma: float
    sigma_estimated: bool
    threshold: float
    n_spots: int

    def __len__(self) -> int:
        return len(self.outliers)

    @property
    def poses(self) -> np.ndarray:
        """Indices of the poses with at least one outlier, ascending."""
        return np.unique(np.array([o.pose for o in self.outliers], dtype=int))

    def rows(self) -> list[dict[str, object]]:
        """One dict per outlier (pose, line, beam, residual_mm, sigmas), for tables and JSON."""
        return [{"pose": o.pose, "line": o.line, "beam": o.beam, "residual_mm": round(o.distance_mm, 3),
                 "sigmas": round(o.sigmas, 2)} for o in self.outliers]


def robust_sigma(residuals: np.ndarray) -> float:
    """Noise standard deviation per coordinate from residuals, insensitive to outliers.

    ``1.4826 · median(|e|)`` over every coordinate of every spot: the median
    absolute deviation about zero (fit residuals are centred), scaled to a
    Gaussian's standard deviation. Up to half of the coordinates may be outliers.

    Args:
        residuals: (n, L, 2) measured minus predicted spots [m].

    Returns:
        sigma [m]; 0.0 for an empty or exactly fitted set.
    """
    e = np.abs(np.asarray(residuals, dtype=float)).ravel()
    return float(MAD_TO_SIGMA * np.median(e)) if e.size else 0.0


def inlier_sigma(residuals: np.ndarray, n_parameters: int = 0, threshold: float = THRESHOLD,
                 max_rounds: int = 20) -> float:
    """Noise standard deviation per coordinate from the residuals of the spots within ``threshold · sigma``.

    Starts from :func:`robust_sigma`, then takes the root mean square of the
    coordinates of the spots within ``threshold · sigma``, with ``n_parameters``
    degrees of freedom taken off, and repeats until those spots stop changing.
    Without outliers it is the fit's own estimate ``sqrt(||e||² / (m - p))``
    (:attr:`calib.estimators.CalibrationResult.sigma`), for any noise
    distribution (the MAD alone overestimates uniform noise by 28 %); outliers do
    not inflate it.

    Args:
        residuals: (n, L, 2) measured minus predicted spots [m].
        n_parameters: Estimated parameters p (degrees of freedom of the fit).
        threshold: In units of ``sigma``.
        max_rounds: Most re-estimations.

    Returns:
        sigma [m]; 0.0 for an empty or exactly fitted set.
    """
    e = np.asarray(residuals, dtype=float)
    distance = np.linalg.norm(e, axis=-1).ravel()
    squares = np.sum(e**2, axis=-1).ravel()
    s, inside = robust_sigma(e), None
    for _ in range(max_rounds):
        now = distance <= threshold * s
        if inside is not None and np.array_equal(now, inside):
            break
        inside = now
        dof = e.shape[-1] * np.count_nonzero(inside) - n_parameters if e.ndim else 0
        if dof <= 0:
            return s
        s = float(np.sqrt(np.sum(squares[inside]) / dof))
    return s


def outliers_in(residuals: np.ndarray, data: MeasurementSet, *, sigma: float | None = None,
                threshold: float = THRESHOLD, n_parameters: int = 0) -> OutlierReport:
    """The spots of ``data`` whose residual distance exceeds ``threshold · sigma``.

    Args:
        residuals: (n, L, 2) measured minus predicted spots of ``data`` [m].
        data: The poses the residuals belong to (for file lines and beam names).
        sigma: Noise standard deviation per coordinate [m]; None = :func:`inlier_sigma`.
        threshold: In units of ``sigma``.
        n_parameters: Parameters the fit estimated, for :func:`inlier_sigma`'s degrees of freedom.
    """
    residuals = np.asarray(residuals, dtype=float)
    if residuals.shape != data.spots.shape:
        raise ValueError(f"residuals must have shape {data.spots.shape}, not {residuals.shape}")
    if not threshold > 0:
        raise ValueError(f"threshold must be positive, not {threshold}")
    estimated = sigma is None
    s = inlier_sigma(residuals, n_parameters, threshold) if estimated else float(sigma)
    distance = np.linalg.norm(residuals, axis=-1)
    scale = s if s > 0 else np.finfo(float).tiny
    bad = np.argwhere(distance > threshold * scale)
    from_file = data.source is not None
    found = [Outlier(pose=int(i), line=int(data.lines[i]) if from_file else None, beam=data.laser_names[j],
                     residual=residuals[i, j].copy(), distance=float(distance[i, j]),
                     sigmas=float(distance[i, j] / scale)) for i, j in bad]
    found.sort(key=lambda o: -o.distance)
    return OutlierReport(tuple(found), sigma=s, sigma_estimated=estimated, threshold=threshold,
                         n_spots=int(distance.size))


def find_outliers(result: CalibrationResult, data: MeasurementSet, *, sigma: float | None = None,
                  threshold: float = THRESHOLD) -> OutlierReport:
    """The outlying spots of the data a calibration was fitted to.

    Args:
        result: A calibration of ``data`` (best a robust one).
        data: The measurement set given to :func:`calib.estimators.calibrate`.
        sigma: Noise standard deviation per coordinate [m]; None = estimated
            from ``result.residuals`` of the spots within the threshold
            (:func:`inlier_sigma`; ``result.sigma`` when there is no outlier,
            which would inflate ``result.sigma``).
        threshold: In units of ``sigma``.
    """
    return outliers_in(result.residuals, data, sigma=sigma, threshold=threshold, n_parameters=len(result.estimate))


@dataclass(frozen=True)
class RejectionResult:
    """The outcome of :func:`reject_outliers`.

    Attributes:
        result: The calibration of the kept poses.
        kept: Indices of the kept poses in the input data, ascending.
        rejected: Indices of the dropped poses, ascending.
        outliers: Outlying spots of every input pose (kept or not) against the final estimate.
        rounds: Number of fits.
        stable: True when the kept set stopped changing; False when ``max_rounds`` ended it.
    """

    result: CalibrationResult
    kept: np.ndarray
    rejected: np.ndarray
    outliers: OutlierReport
    rounds: int
    stable: bool


def reject_outliers(rig: Rig, data: MeasurementSet, method: str = "lm", *, sigma: float | None = None,
                    prior: Prior | None = None, options=None, threshold: float = THRESHOLD,
                    max_rounds: int = 10) -> RejectionResult:
    """Iterative rejection: fit, drop every pose with an outlying spot, refit, until stable.

    Each round tests every input pose, including those dropped earlier, against
    the latest estimate, so a pose wrongly dropped while the fit was still
    pulled by outliers comes back. The threshold's ``sigma`` is the given one,
    or the robust estimate from the kept poses' residuals of that round.

    Args:
        rig: The rig.
        data: All poses.
        method: Estimator, as for :func:`calib.estimators.calibrate`.
        sigma: Noise standard deviation per coordinate [m], for the estimator
            and the threshold; None = estimated.
        prior: Optional prior, passed to the estimator.
        options: The estimator's options (a robust ``LMOptions`` makes the first round robust).
        threshold: In units of ``sigma``.
        max_rounds: Most fits.

    Raises:
        IdentifiabilityError: fewer than ``ceil(p / 2L)`` poses would remain.
    """
    kept = np.arange(len(data))
    history: list[tuple[int, ...]] = []
    stable = False
    for rounds in range(1, max_rounds + 1):
        result = calibrate(rig, data.subset(kept), method, sigma=sigma, prior=prior, options=options)
        residuals = data.spots - laser_screen(rig).spots(data.q, result.estimate, check=False)
        s = sigma if sigma is not None else robust_sigma(residuals[kept])
        report = outliers_in(residuals, data, sigma=s, threshold=threshold)
        new = np.setdiff1d(np.arange(len(data)), report.poses)
        log.debug("rejection round %d: %d poses kept, %d outlying spots", rounds, len(new), len(report))
        if np.array_equal(new, kept):
            stable = True
            break
        if tuple(new) in history or rounds == max_rounds:  # a cycle, or out of rounds: keep this fit
            break
        if len(new) < min_poses(rig):
            raise IdentifiabilityError(
                f"outlier rejection would keep only {len(new)} of {len(data)} poses; at least {min_poses(rig)} are "
                "needed.", min_poses=min_poses(rig), path=data.source,
                hint="Most spots disagree with the model: check the setup and the measurement file, or use a robust "
                     "loss without rejection.")
        history.append(tuple(kept))
        kept = new
    if not stable:
        log.warning("outlier rejection did not settle in %d rounds; the last fit is kept.", rounds)
    return RejectionResult(result=result, kept=kept, rejected=np.setdiff1d(np.arange(len(data)), kept),
                           outliers=report, rounds=rounds, stable=stable)
