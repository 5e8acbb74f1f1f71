"""Calibration from a measurement kind with nuisance parameters (sockets, points, poses, plane), as one typed
:class:`KindRun`.

:func:`calibrate_kind` runs four small steps, each a public function:

1. :func:`fit`: fix the gauge, keep a base set of the setup's selection
   (:mod:`calib.analysis.gauge`), and estimate it jointly with the kind's
   nuisance parameters by damped least squares with the setup's weak prior;
2. :func:`pose_outliers`: the outlying poses of the calibration data;
3. :func:`placement_figures` (sockets) or :func:`held_out_residuals` (the others):
   figures on the calibration data and, for held-out data (``--test``), with the
   calibrated kinematics fixed: sockets re-estimate only the held-out socket
   centres, the other kinds keep every estimate fixed;
4. :func:`calib.measurements.kinds.geometry.geometry`: the estimated frames and points.

:mod:`calib.report.outputs` writes the run (``results.json``, ``report.md``, the calibrated URDF).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.analysis.gauge import GaugeSelection, select_base, without_gauge
from calib.analysis.outliers import MAD_TO_SIGMA, THRESHOLD
from calib.estimators import CalibrationResult, LMOptions, Prior, calibrate
from calib.estimators.lm_normal import normal_lm
from calib.estimators.problem import Problem
from calib.measurements.kinds import kind_of, sockets
from calib.measurements.kinds.geometry import KindGeometry, geometry
from calib.model.rig import Rig
from calib.threads import single_threaded


@dataclass(frozen=True)
class KindRunOptions:
    """Options of :func:`calibrate_kind`.

    Attributes:
        loss: ``linear``, ``huber``, ``soft_l1`` or ``cauchy``.
        use_prior: Add the setup's weak Gaussian prior on the robot errors (default on: it bounds the gauge's
            near-null directions).
        sigma: Noise per coordinate [m]; None = the setup's ``measurement.sigma``.
        outlier_threshold: Poses whose residual distance exceeds this many σ are listed.
        selection: ``"base"`` (the gauge fixed and a base set of the rest, :mod:`calib.analysis.gauge`) or
            ``"all"`` (the gauge fixed, every other candidate estimated: the damped solver handles the
            redundant directions, and the fit is exact where a base set of the Rx·Ry·Rz convention is only
            first-order exact, see docs/real-data.md). None: the kind's ``DEFAULT_SELECTION``.
    """

    loss: str = "linear"
    use_prior: bool = True
    sigma: float | None = None
    outlier_threshold: float = THRESHOLD
    selection: str | None = None

    def __post_init__(self) -> None:
        if self.selection not in (None, "base", "all"):
            raise ValueError(f"selection must be 'base' or 'all', not {self.selection!r}")


@dataclass(frozen=True)
class KindCalibration:
    """A calibration of a kind with nuisance parameters.

    Attributes:
        selection: The gauge and the base set (``selection.rig`` is the base-set rig).
        result: The estimator's result (``result.dk`` on ``rig.parameters``).
        sigma: Noise per coordinate used for the prior and the covariance [m].
        rig: The rig whose selection was estimated (``result.dk``'s layout).
    """

    selection: GaugeSelection
    result: CalibrationResult
    sigma: float
    rig: Rig

    @property
    def converged(self) -> bool:
        """The estimator's stopping rule was met."""
        return self.result.converged


@dataclass(frozen=True)
class PoseOutlier:
    """A pose whose residual lies beyond the threshold.

    Attributes:
        pose: Index of the pose in the calibration data.
        line: Its line in the measurement file (0 when not from a file).
        residual: Length of its residual [m] (its data rows: 3 for sockets and points, 6 for poses, 1 for plane).
        sigmas: The same in robust σ [-].
    """

    pose: int
    line: int
    residual: float
    sigmas: float


@dataclass(frozen=True)
class PoseOutliers:
    """The outlying poses of the calibration data, largest first.

    Attributes:
        threshold: The threshold [σ].
        sigma: The robust σ, ``1.4826 · median(|e|)`` over every data coordinate [m].
        n_poses: Number of poses examined.
        poses: The poses beyond ``threshold · sigma``.
    """

    threshold: float
    sigma: float
    n_poses: int
    poses: tuple[PoseOutlier, ...]

    def __len__(self) -> int:
        return len(self.poses)


@dataclass(frozen=True)
class PlacementRow:
    """One sockets placement, with the nominal and the calibrated kinematics.

    Attributes:
        placement: The label.
        poses: Number of poses.
        nominal: Figures of the nominal kinematics (:class:`~calib.measurements.kinds.sockets.PlacementFigures`).
        calibrated: Figures of the calibrated kinematics.
    """

    placement: str
    poses: int
    nominal: sockets.PlacementFigures
    calibrated: sockets.PlacementFigures


@dataclass(frozen=True)
class HeldOutResiduals:
    """Residuals of held-out poses with every estimate of the calibration fixed, the nuisance included.

    Attributes:
        poses: Number of poses.
        rms: RMS of the per-pose residual lengths [m].
        max: The largest per-pose residual length [m].
    """

    poses: int
    rms: float
    max: float


@dataclass(frozen=True)
class FigureRow:
    """One row of the figures a user compares first: a set of poses under one model.

    Attributes:
        set: ``"calibration"``, or ``"testing"`` and the kind's held-out score (``"testing: transfer"``).
        model: ``"registration only"`` (the nominal robot, the nuisance fitted to the set) or ``"calibrated"``.
        poses: Number of poses.
        figures: ``{name with its unit: value}``, as the kind states them (``rms_mm``, ``height_rms_mm``, ...).
    """

    set: str
    model: str
    poses: int
    figures: dict[str, float]


def set_figures(observation, dk: np.ndarray, nu: np.ndarray) -> dict[str, float]:
    """The kind's own figures (``observation.figures``), else the RMS and largest per-pose residual length [mm]."""
    if hasattr(observation, "figures"):
        doc = dict(observation.figures(dk, nu).as_dict())
        doc.pop("poses", None)
        return doc
    e, _ = observation.evaluate(dk, nu)
    distance = np.linalg.norm(np.asarray(observation.data_residual(e)).reshape(len(observation.data), -1), axis=1)
    return {"rms_mm": 1e3 * float(np.sqrt(np.mean(distance**2))), "max_mm": 1e3 * float(distance.max())}


def figure_rows(rig: Rig, data, result: CalibrationResult, test=None) -> tuple[FigureRow, ...]:
    """Registration-only and calibrated figures of the calibration data and, with ``test``, of held-out data.

    Registration only is the nominal robot with the kind's nuisance fitted to the set (FIGAROH's first row).
    Held out, the calibrated row keeps every estimate (the kind's ``held_out_scores`` when it has its own).
    """
    zero = np.zeros(len(rig.parameters))
    observation = Problem(rig, data).observation
    rows = [FigureRow("calibration", "registration only", len(data),
                      set_figures(observation, zero, observation.fit_nuisance(zero))),
            FigureRow("calibration", "calibrated", len(data),
                      set_figures(observation, result.dk, result.nuisance_estimate))]
    if test is None:
        return tuple(rows)
    own = Problem(rig, test).observation
    rows.append(FigureRow("testing", "registration only", len(test), set_figures(own, zero, own.fit_nuisance(zero))))
    if hasattr(observation, "held_out_scores"):
        for name, doc in observation.held_out_scores(test, result.dk, result.nuisance_estimate).items():
            doc = dict(doc)
            poses = int(doc.pop("poses", len(test)))
            rows.append(FigureRow(f"testing: {name}", "calibrated", poses, doc))
    elif rig.kind != sockets.NAME:
        held = observation.held_out(test)
        rows.append(FigureRow("testing", "calibrated", len(test),
                              set_figures(held, result.dk, result.nuisance_estimate)))
    return tuple(rows)


SetFigures = tuple[PlacementRow, ...] | HeldOutResiduals
"""Figures of one set: per placement (sockets), or held-out residuals (the other kinds)."""


@dataclass(frozen=True, eq=False)
class KindRun:
    """The outcome of :func:`calibrate_kind`.

    Attributes:
        rig: The nominal rig of the setup (the candidates).
        data: The calibration data.
        test: The held-out data, or None.
        options: The options.
        calibration: The fit: gauge, base set, result, σ.
        outliers: Outlying poses of the calibration data.
        calibration_figures: Per-placement figures on the calibration data (sockets), else None.
        testing: Figures on ``test`` (sockets: per placement; others: :class:`HeldOutResiduals`), or None.
        geometry: The estimated frames and points of the nuisance parameters.
        fixed_links: ``(name, parent link, (4, 4) placement)`` of each estimated frame the calibrated URDF
            gets as a fixed link (markers, the tracked frame, the touching point).
        figures: Registration-only and calibrated figures of each set (:func:`figure_rows`).
    """

    rig: Rig
    data: object
    test: object | None
    options: KindRunOptions
    calibration: KindCalibration
    outliers: PoseOutliers
    calibration_figures: tuple[PlacementRow, ...] | None
    testing: SetFigures | None
    geometry: KindGeometry
    fixed_links: tuple[tuple[str, str, np.ndarray], ...]
    figures: tuple[FigureRow, ...] = ()

    @property
    def result(self) -> CalibrationResult:
        return self.calibration.result

    @property
    def base(self) -> Rig:
        """The rig whose parameters were estimated (``result.dk``'s layout)."""
        return self.calibration.rig

    @property
    def converged(self) -> bool:
        """The estimator's stopping rule was met."""
        return self.calibration.converged

    @property
    def sets(self) -> dict[str, SetFigures]:
        """``{"calibration": ..., "testing": ...}``: the sets that have figures."""
        named = (("calibration", self.calibration_figures), ("testing", self.testing))
        return {name: f for name, f in named if f is not None}


@single_threaded
def fit(rig: Rig, data, options: KindRunOptions = KindRunOptions()) -> KindCalibration:
    """Fix the gauge, choose the base set, and estimate it with the nuisance parameters.

    The linear loss uses Levenberg-Marquardt on the normal equations (:mod:`calib.estimators.lm_normal`,
    the same minimum as scipy's MINPACK LM in a fraction of the time on these tall problems); a robust
    loss uses scipy's ``trf`` through :func:`calib.estimators.calibrate`.
    """
    selection = select_base(rig, data)
    rule = options.selection or kind_of(rig).DEFAULT_SELECTION
    base = selection.rig if rule == "base" else without_gauge(rig)
    sigma = options.sigma if options.sigma is not None else Problem(base, data).observation.sigma
    prior = Prior.from_spec(base) if options.use_prior else None
    if options.loss == "linear":
        result = normal_lm(Problem(base, data, prior=prior, sigma=sigma), sigma=sigma)
    else:
        result = calibrate(base, data, "lm", sigma=sigma, prior=prior, options=LMOptions(loss=options.loss))
    return KindCalibration(selection, result, sigma, base)


def pose_outliers(result: CalibrationResult, data, threshold: float = THRESHOLD) -> PoseOutliers:
    """Poses whose residual length exceeds ``threshold`` robust σ, largest first.

    σ is ``1.4826 · median(|e|)`` over every data coordinate (insensitive to the outliers themselves).
    """
    r = np.asarray(result.residuals, dtype=float).reshape(len(data), -1)
    sigma = float(MAD_TO_SIGMA * np.median(np.abs(r)))
    distance = np.linalg.norm(r, axis=1)
    bad = np.flatnonzero(distance > threshold * max(sigma, np.finfo(float).tiny))
    rows = sorted((PoseOutlier(int(i), int(data.lines[i]), float(distance[i]), float(distance[i] / sigma))
                   for i in bad), key=lambda o: -o.residual)
    return PoseOutliers(threshold, sigma, len(data), tuple(rows))


def placement_figures(rig: Rig, data, dk: np.ndarray) -> tuple[PlacementRow, ...]:
    """Per-placement figures of sockets data, nominal and with ``dk`` (the centres re-estimated, dk fixed)."""
    nominal = sockets.evaluate_placements(rig, data, np.zeros(len(rig.parameters)))
    calibrated = sockets.evaluate_placements(rig, data, dk)
    return tuple(PlacementRow(a.placement, a.poses, a, b) for a, b in zip(nominal, calibrated))


def held_out_residuals(rig: Rig, train, test, result: CalibrationResult) -> HeldOutResiduals:
    """Residuals of held-out data with every estimate of the calibration fixed (nuisance included)."""
    observation = Problem(rig, train).observation.held_out(test)
    e, _ = observation.evaluate(result.dk, result.nuisance_estimate)
    r = np.asarray(observation.data_residual(e)).reshape(len(test), -1)
    distance = np.linalg.norm(r, axis=1)
    return HeldOutResiduals(len(test), float(np.sqrt(np.mean(distance**2))), float(distance.max()))


def calibrate_kind(rig: Rig, data, options: KindRunOptions = KindRunOptions(), test=None) -> KindRun:
    """Calibrate from a data set of a kind with nuisance parameters; evaluate on ``test`` when given."""
    cal = fit(rig, data, options)
    base, result = cal.rig, cal.result
    outliers = pose_outliers(result, data, options.outlier_threshold)
    is_sockets = rig.kind == sockets.NAME
    figures = placement_figures(base, data, result.dk) if is_sockets else None
    testing = None
    if test is not None:
        testing = placement_figures(base, test, result.dk) if is_sockets else held_out_residuals(base, data, test,
                                                                                                   result)
    observation = Problem(base, data).observation
    links = observation.fixed_links(result.nuisance_estimate) if hasattr(observation, "fixed_links") else []
    return KindRun(rig, data, test, options, cal, outliers, figures, testing,
                   geometry(observation, result.nuisance_estimate), tuple(links),
                   figure_rows(base, data, result, test))


__all__ = ["KindRunOptions", "KindCalibration", "KindRun", "PoseOutlier", "PoseOutliers", "PlacementRow",
           "HeldOutResiduals", "FigureRow", "figure_rows", "set_figures", "fit", "pose_outliers", "placement_figures", "held_out_residuals", "calibrate_kind"]
