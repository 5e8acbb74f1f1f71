"""Calibration of a real robot from a measurement file, as one typed :class:`CalibrationRun`.

:func:`calibrate_measurements` runs five small steps, each a public function:

1. :func:`split_poses`: a seeded split into calibration and held-out testing poses;
2. :func:`check_data`: can the calibration poses determine the parameters;
3. :func:`estimate`: the estimator, with optional iterative outlier rejection;
4. :func:`find_outliers` (:mod:`calib.analysis.outliers`): the outlying spots left, and the one noise σ
   of the run (:func:`with_sigma`);
5. :func:`set_figures`: distances before and after, and the predicted accuracy, on each set.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from calib.analysis.accuracy import DistanceStats, distance_stats, predicted_mean
from calib.analysis.outliers import THRESHOLD, OutlierReport, find_outliers, reject_outliers
from calib.analysis.auto_selection import BaseSelection
from calib.analysis.identifiability import AnalysisOptions, IdentifiabilityReport, analyze, check_identifiable
from calib.errors import InputError
from calib.estimators import CalibrationResult, LMOptions, Prior, calibrate, check_method
from calib.measurements.dataset import MeasurementSet
from calib.model.rig import Rig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CalibrationOptions:
    """Options of :func:`calibrate_measurements`, checked when built.

    Attributes:
        method: ``lm`` (default, damped least squares), ``lse`` (Gauss-Newton),
            ``ekf`` (the paper's EKF) or ``online-ekf``.
        test_fraction: Fraction of poses held out for testing (seeded split), in [0, 1).
        seed: Seed of the split.
        loss: ``linear``, ``huber``, ``soft_l1`` or ``cauchy``; anything but ``linear`` needs ``lm``.
        use_prior: Add the setup's Gaussian prior (MAP); needs ``sigma`` and a method other than ``ekf``.
        sigma: Camera noise per coordinate [m]; None = estimated from the residuals.
        reject: Iterative outlier rejection (whole poses; see :func:`calib.analysis.outliers.reject_outliers`).
        outlier_threshold: Spots further than this many σ from the model are listed as outliers.

    Raises:
        InputError: an unknown method or loss, a robust loss without ``lm``, a
            prior without ``sigma`` or with ``ekf``, a test fraction outside [0, 1),
            a non-positive ``sigma``.
    """

    method: str = "lm"
    test_fraction: float = 0.2
    seed: int = 0
    loss: str = "linear"
    use_prior: bool = False
    sigma: float | None = None
    reject: bool = False
    outlier_threshold: float = THRESHOLD

    def __post_init__(self) -> None:
        check_method(self.method)
        LMOptions(loss=self.loss)  # raises on an unknown loss
        if self.loss != "linear" and self.method != "lm":
            raise InputError(f"loss {self.loss!r} applies to method 'lm' only, not {self.method!r}.", key="loss",
                             hint="Pass method='lm', or loss='linear'.")
        if self.sigma is not None and not self.sigma > 0:
            raise InputError(f"sigma must be a positive number of metres, not {self.sigma}.", key="sigma")
        if self.use_prior and self.sigma is None:
            raise InputError("a prior needs sigma, to weigh the prior against the data.", key="use_prior",
                             hint="Pass sigma=<camera noise per coordinate, m> (CLI: --noise-sigma).")
        if self.use_prior and self.method == "ekf":
            raise InputError("method 'ekf' takes no prior: its initial covariance P0 plays that role.",
                             key="use_prior", hint="Use method 'lm' or 'lse' for a MAP estimate.")
        if not 0.0 <= self.test_fraction < 1.0:
            raise InputError(f"test_fraction must be in [0, 1), not {self.test_fraction}.", key="test_fraction")

    @property
    def estimator_options(self) -> LMOptions | None:
        """The estimator's options: the loss for ``lm``, defaults otherwise."""
        return LMOptions(loss=self.loss) if self.method == "lm" else None


@dataclass(frozen=True)
class Split:
    """A seeded split of the poses.

    Attributes:
        calibration: Sorted indices of the calibration poses in the input data.
        testing: Sorted indices of the held-out poses.
        seed: Seed of the split.
        test_fraction: The requested fraction held out.
    """

    calibration: np.ndarray
    testing: np.ndarray
    seed: int
    test_fraction: float


@dataclass(frozen=True)
class SetFigures:
    """Accuracy on one set of poses.

    Attributes:
        poses: Number of poses in the set.
        before: Distances between nominal-model and measured spots [m].
        after: Distances between calibrated-model and measured spots [m].
        predicted_model_error: (L,) Cramér-Rao expected distance between the
            calibrated model and the true spots, mean over the set [m].
        predicted_measured_distance: (L,) the same plus the camera noise: what
            ``after`` should show on the testing set [m].
    """

    poses: int
    before: DistanceStats
    after: DistanceStats
    predicted_model_error: np.ndarray
    predicted_measured_distance: np.ndarray


@dataclass(frozen=True, eq=False)
class CalibrationRun:
    """The outcome of :func:`calibrate_measurements`.

    Attributes:
        rig: The rig.
        data: Every measured pose of the file.
        options: The options.
        split: Which poses calibrate and which test.
        identifiability: The rank check of the calibration poses.
        result: The estimate, on the kept calibration poses.
        kept: The calibration poses the estimate used (all of them without rejection).
        rejected_lines: File lines (or pose indices) of the poses dropped by outlier rejection.
        outliers: Outlying spots of the kept calibration poses against the estimate.
        calibration: Figures on the kept calibration poses.
        testing: Figures on the held-out poses; None when none is held out.
        selection: What ``preset = "auto"`` chose (:mod:`calib.analysis.auto_selection`); None for other presets.
        test: The held-out file's poses (``--test FILE``), or None when the held-out poses come from ``split``.
    """

    rig: Rig
    data: MeasurementSet
    options: CalibrationOptions
    split: Split
    identifiability: IdentifiabilityReport
    result: CalibrationResult
    kept: MeasurementSet
    rejected_lines: tuple[int, ...]
    outliers: OutlierReport
    calibration: SetFigures
    testing: SetFigures | None
    selection: BaseSelection | None = None
    test: MeasurementSet | None = None

    @property
    def converged(self) -> bool:
        """The estimator's stopping rule was met (else the estimate is the last good one)."""
        return self.result.converged

    @property
    def prior(self) -> Prior | None:
        """The prior used, if any."""
        return Prior.from_spec(self.rig) if self.options.use_prior else None


def split_poses(n: int, test_fraction: float, seed: int) -> Split:
    """Seeded split of ``n`` poses into sorted calibration and testing indices."""
    n_test = int(round(test_fraction * n))
    order = np.random.default_rng(seed).permutation(n)
    return Split(np.sort(order[n_test:]), np.sort(order[:n_test]), seed, test_fraction)


def check_data(rig: Rig, data: MeasurementSet, prior: Prior | None, sigma: float | None = None) -> IdentifiabilityReport:
    """The rank check of the calibration poses, by the one rank rule of :mod:`calib.analysis.identifiability`.

    Without a prior the data must determine every parameter; with one, the
    parameters only the prior determines are logged as a warning.

    Args:
        sigma: Camera noise per coordinate [m] for the rule; None = the setup's.

    Raises:
        IdentifiabilityError: no prior and too few or too alike poses.
    """
    rule = AnalysisOptions(noise_sigma=sigma)
    if prior is None:
        return check_identifiable(rig, data, rule)
    report = analyze(rig, data.q, options=rule)
    if report.redundant:
        log.warning("only the prior determines %s", ", ".join(report.redundant))
    return report


def estimate(rig: Rig, data: MeasurementSet, options: CalibrationOptions,
             prior: Prior | None) -> tuple[CalibrationResult, MeasurementSet, tuple[int, ...]]:
    """Estimate from the calibration poses, with outlier rejection when asked.

    Returns:
        The result, the poses it used, and the file lines of the rejected poses.
    """
    if not options.reject:
        result = calibrate(rig, data, options.method, sigma=options.sigma, prior=prior,
                           options=options.estimator_options)
        return result, data, ()
    rejection = reject_outliers(rig, data, options.method, sigma=options.sigma, prior=prior,
                                options=options.estimator_options, threshold=options.outlier_threshold)
    return rejection.result, data.subset(rejection.kept), tuple(data.lines[rejection.rejected].tolist())


def with_sigma(result: CalibrationResult, sigma: float) -> CalibrationResult:
    """``result`` with its estimated noise σ replaced by ``sigma`` [m] (the outliers' estimate, which they do not
    inflate) and its covariance scaled to it; a given σ is kept. One σ serves the report, the outlier threshold,
    the standard deviations and the predictions."""
    if not result.sigma_estimated or not result.sigma > 0 or sigma == result.sigma:
        return result
    return dataclasses.replace(result, sigma=float(sigma), covariance=result.covariance * (sigma / result.sigma) ** 2)


def set_figures(rig: Rig, data: MeasurementSet, result: CalibrationResult) -> SetFigures:
    """Distances before and after calibration on ``data``, and what the covariance predicts there."""
    before = distance_stats(rig.spots(data.q, check=False), data.spots, rig.laser_names)
    after = distance_stats(rig.spots(data.q, result.estimate, check=False), data.spots, rig.laser_names)
    model = predicted_mean(rig, data.q, result.estimate, result.covariance)
    measured = predicted_mean(rig, data.q, result.estimate, result.covariance, noise_sigma=result.sigma)
    return SetFigures(len(data), before, after, model, measured)


def calibrate_measurements(rig: Rig, data: MeasurementSet, options: CalibrationOptions = CalibrationOptions(),
                           selection: BaseSelection | None = None, test: MeasurementSet | None = None
                           ) -> CalibrationRun:
    """Calibrate from measured spots, hold out a test set, and measure before, after and the prediction.

    ``selection``: what ``preset = "auto"`` chose for ``rig``, carried to the outputs. ``test``: held-out poses
    from another file; every pose of ``data`` then calibrates (``options.test_fraction`` must be 0).

    Raises:
        IdentifiabilityError: the calibration poses cannot determine the parameters (without a prior).
        InputError: the options do not fit the data.
    """
    if test is not None and options.test_fraction > 0:
        raise InputError("give a held-out file or a test fraction, not both.", key="test_fraction",
                         hint="Pass test_fraction=0 with a test set (CLI: --test FILE without --test-fraction).")
    given_test = test
    split = split_poses(len(data), options.test_fraction, options.seed)
    cal = data.subset(split.calibration)
    test = data.subset(split.testing) if given_test is None else given_test
    prior = Prior.from_spec(rig) if options.use_prior else None
    rank = check_data(rig, cal, prior, options.sigma)
    result, kept, rejected = estimate(rig, cal, options, prior)
    outliers = find_outliers(result, kept, sigma=options.sigma, threshold=options.outlier_threshold)
    result = with_sigma(result, outliers.sigma)
    testing = set_figures(rig, test, result) if len(test) else None  # --test-fraction 0: no held-out set
    return CalibrationRun(rig, data, options, split, rank, result, kept, rejected, outliers,
                          set_figures(rig, kept, result), testing, selection, given_test)
