"""Estimators of the error vector: LSE (eq. 14), damped LM, the paper's EKF
(eqs. 16-17) and an online EKF. Each returns a :class:`CalibrationResult`.

:func:`calibrate` runs any of them; each method's own function is in its module (``lse.gauss_newton``,
``lm.levenberg_marquardt``, ``ekf.ekf``, ``online.online_ekf``). The names below that live in those modules
(the options, :class:`Problem`, :class:`Prior`, :class:`CalibrationResult`) are imported on first use
(``__getattr__``, as :mod:`calib` does), so that code needing :class:`Problem` alone (the analysis' rank rule:
``calib analyze`` runs no estimator) does not load the estimators; the ``TYPE_CHECKING`` block imports the same
names for IDEs and type checkers.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Union

from calib.errors import InputError, suggest
from calib.threads import single_threaded

if TYPE_CHECKING:  # the same names, for IDEs and type checkers; at run time they load on first use
    from calib.measurements.dataset import MeasurementSet
    from calib.model.rig import Rig

    from .ekf import EKFOptions
    from .lm import LOSSES, LMOptions
    from .lse import GaussNewtonOptions
    from .online import OnlineEKF, OnlineOptions
    from .problem import Prior, Problem
    from .result import CalibrationResult

_MODULES = {"ekf": ("EKFOptions",), "lm": ("LOSSES", "LMOptions"), "lse": ("GaussNewtonOptions",),
            "online": ("OnlineEKF", "OnlineOptions"), "problem": ("Prior", "Problem"), "result": ("CalibrationResult",)}
"""Where each name that loads on first use lives: ``{module of this package: names}``."""

_EXPORTS = {name: module for module, names in _MODULES.items() for name in names}


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    globals()[name] = value  # loaded once
    return value


METHODS = ("lm", "lse", "ekf", "online-ekf")
"""Method names; ``lm`` is the default (see docs/estimators.md for why)."""

if TYPE_CHECKING:
    Options = Union[LMOptions, GaussNewtonOptions, EKFOptions, OnlineOptions]
    """The options of any method."""

_METHOD_OPTIONS = {"lm": ("lm", "LMOptions"), "lse": ("lse", "GaussNewtonOptions"), "ekf": ("ekf", "EKFOptions"),
                   "online-ekf": ("online", "OnlineOptions")}
"""Each method's module of this package and the options class it takes (:func:`options_class`)."""


def options_class(method: str) -> type:
    """The options class that ``method`` (one of :data:`METHODS`) takes, its module imported."""
    module, name = _METHOD_OPTIONS[method]
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


METHOD_NAMES = {"lm": "damped least squares (Levenberg-Marquardt)", "lse": "Gauss-Newton (the paper's LSE)",
                "ekf": "the paper's iterated EKF", "online-ekf": "the online EKF, one pose at a time"}
"""What each method name stands for, for messages."""


def check_method(method: str, options: Options | None = None) -> Options:
    """The options to run ``method`` with: ``options``, or the method's defaults.

    Raises:
        InputError: ``method`` is unknown, or ``options`` belong to another method;
            the message names what to pass.
    """
    if method not in _METHOD_OPTIONS:
        listing = "; ".join(f"'{m}' ({METHOD_NAMES[m]})" for m in METHODS)
        raise InputError(f"unknown method {method!r}.{suggest(str(method), METHODS)}", key="method",
                         hint=f"Pass one of {listing}.")
    expected = options_class(method)
    if options is None:
        return expected()
    if not isinstance(options, expected):
        owner = next((m for m in METHODS if isinstance(options, options_class(m))), None)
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
    from .ekf import ekf
    from .lm import levenberg_marquardt
    from .lse import gauss_newton
    from .online import online_ekf
    from .problem import Problem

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


__all__ = ["CalibrationResult", "EKFOptions", "GaussNewtonOptions", "LMOptions", "LOSSES", "METHODS", "METHOD_NAMES",
           "OnlineEKF", "OnlineOptions", "check_method", "Prior", "Problem", "calibrate",
           "options_class"]
