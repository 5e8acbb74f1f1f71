"""Estimators of the error vector: LSE (eq. 14), damped LM, the paper's EKF
(eqs. 16-17) and an online EKF. Each returns a :class:`CalibrationResult`."""

from __future__ import annotations

from typing import Union

from calib.errors import InputError, suggest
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

Options = Union[LMOptions, GaussNewtonOptions, EKFOptions, OnlineOptions]
"""The options of any method."""

METHOD_OPTIONS: dict[str, type] = {"lm": LMOptions, "lse": GaussNewtonOptions, "ekf": EKFOptions,
                                   "online-ekf": OnlineOptions}
"""The options class each method takes."""

METHOD_NAMES = {"lm": "damped least squares (Levenberg-Marquardt)", "lse": "Gauss-Newton (the paper's LSE)",
                "ekf": "the paper's iterated EKF", "online-ekf": "the online EKF, one pose at a time"}
"""What each method name stands for, for messages."""


def check_method(method: str, options: Options | None = None) -> Options:
    """The options to run ``method`` with: ``options``, or the method's defaults.

    Raises:
        InputError: ``method`` is unknown, or ``options`` belong to another method;
            the message names what to pass.
    """
    if method not in METHOD_OPTIONS:
        listing = "; ".join(f"'{m}' ({METHOD_NAMES[m]})" for m in METHODS)
        raise InputError(f"unknown method {method!r}.{suggest(str(method), METHODS)}", key="method",
                         hint=f"Pass one of {listing}.")
    expected = METHOD_OPTIONS[method]
    if options is None:
        return expected()
    if not isinstance(options, expected):
        owner = next((m for m, cls in METHOD_OPTIONS.items() if isinstance(options, cls)), None)
        also = f", or method={owner!r} for {type(options).__name__}" if owner else ""
        raise InputError(f"method {method!r} takes {expected.__name__}, not {type(options).__name__}.",
                         key="options", hint=f"Pass options={expected.__name__}(...) or None{also}.")
    return options


@single_threaded
def calibrate(rig: Rig, data: MeasurementSet, method: str = "lm", *, sigma: float | None = None,
              prior: Prior | None = None, options: Options | None = None) -> CalibrationResult:
    """Estimate the rig's selected errors from measured spots.

    Args:
        rig: The rig; its parameter selection is what gets estimated.
        data: Calibration poses and measured spots.
        method: ``lm`` (default, damped least squares), ``lse`` (Gauss-Newton,
            the paper's LSE), ``ekf`` (the paper's EKF) or ``online-ekf``.
        sigma: Camera noise standard deviation [m]; None = estimated from the
            residuals (``online-ekf`` then uses the setup's noise model).
        prior: Gaussian prior (MAP). Not taken by ``ekf``, whose P0
            (``EKFOptions.p0``) plays that role.
        options: The method's options: :class:`LMOptions` for ``lm``,
            :class:`GaussNewtonOptions` for ``lse``, :class:`EKFOptions` for
            ``ekf``, :class:`OnlineOptions` for ``online-ekf``; None = defaults.

    Raises:
        InputError: an unknown method, options of another method, or a prior with ``ekf``.
    """
    options = check_method(method, options)
    if prior is not None and method == "ekf":
        raise InputError("method 'ekf' takes no prior: its initial covariance P0 plays that role.", key="prior",
                         hint="Pass prior=None with options=EKFOptions(p0=...), or use method 'lm' for a MAP "
                              "estimate.")
    if prior is not None and method != "online-ekf" and not (sigma is not None and sigma > 0):
        raise InputError("a prior needs the camera noise sigma > 0 [m], to weigh the prior against the data.",
                         key="sigma", hint="Pass sigma=<noise standard deviation per coordinate, m>.")
    if method == "online-ekf":
        return online_ekf(rig, data, prior=prior, sigma=sigma, options=options)
    problem = Problem(rig, data, prior=prior, sigma=sigma)
    if method == "lse":
        return gauss_newton(problem, options, sigma=sigma)
    if method == "ekf":
        return ekf(problem, options, sigma=sigma)
    return levenberg_marquardt(problem, options, sigma=sigma)


__all__ = ["CalibrationResult", "EKFOptions", "GaussNewtonOptions", "LMOptions", "LOSSES", "METHODS", "METHOD_OPTIONS",
           "OnlineEKF", "OnlineOptions", "Options", "check_method", "Prior", "Problem", "calibrate", "ekf", "gauss_newton", "levenberg_marquardt",
           "online_ekf"]
