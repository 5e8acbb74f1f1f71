"""Estimators of the error vector: LSE (eq. 14), damped LM, the paper's EKF
(eqs. 16-17) and an online EKF. Each returns a :class:`CalibrationResult`."""

from __future__ import annotations

from calib.threads import single_threaded
from calib.measurements.dataset import MeasurementSet
from calib.model.rig import Rig
from .ekf import EKFOptions, ekf
from .lm import LOSSES, LMOptions, levenberg_marquardt
from .lse import GaussNewtonOptions, gauss_newton
from .online import OnlineEKF, OnlineOptions, online_ekf
from .problem import Prior, Problem
from .result import CalibrationResult

METHODS = ("lm", "lse", "ekf", "online-ekf")
"""Method names; ``lm`` is the default (see docs/estimators.md for why)."""


@single_threaded
def calibrate(rig: Rig, data: MeasurementSet, method: str = "lm", *, sigma: float | None = None,
              prior: Prior | None = None, options=None) -> CalibrationResult:
    """Estimate the rig's selected errors from measured spots.

    Args:
        rig: The rig; its parameter selection is what gets estimated.
        data: Calibration poses and measured spots.
        method: ``lm`` (default), ``lse``, ``ekf`` or ``online-ekf``.
        sigma: Camera noise standard deviation [m]; None = estimated from the
            residuals (``online-ekf`` then uses the setup's noise model).
        prior: Gaussian prior (MAP); needs ``sigma``. Not used by ``ekf``, whose
            P0 plays that role.
        options: The method's options dataclass; None = defaults.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
    if method == "online-ekf":
        return online_ekf(rig, data, prior=prior, sigma=sigma, options=options or OnlineOptions())
    problem = Problem(rig, data, prior=prior if method != "ekf" else None, sigma=sigma)
    if method == "lse":
        return gauss_newton(problem, options or GaussNewtonOptions(), sigma=sigma)
    if method == "ekf":
        return ekf(problem, options or EKFOptions(), sigma=sigma)
    return levenberg_marquardt(problem, options or LMOptions(), sigma=sigma)


__all__ = ["CalibrationResult", "EKFOptions", "GaussNewtonOptions", "LMOptions", "LOSSES", "METHODS", "OnlineEKF",
           "OnlineOptions", "Prior", "Problem", "calibrate", "ekf", "gauss_newton", "levenberg_marquardt",
           "online_ekf"]
