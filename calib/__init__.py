"""calib: kinematic calibration of serial robot arms with a laser module and a screen.

The public API (each name is documented in docs/api.md)::

    rig = calib.load_rig("robot.urdf", "robot.toml")
    data = calib.read_measurements("data.csv", rig)
    result = calib.calibrate(rig, data)                  # damped least squares
    calib.write_calibrated_urdf("calibrated.urdf", rig, result.estimate)

Names are imported on first use (``__getattr__``), so ``import calib`` stays
cheap and does nothing else; the ``TYPE_CHECKING`` block below imports the same
names for IDEs and type checkers.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

_MODULES = {
    "calib.model.rig": ("load_rig", "Rig"),
    "calib.model.urdf": ("load_robot",),
    "calib.model.setup_file": ("load_setup",),
    "calib.model.bundled": ("mybot_urdf",),
    "calib.model.noise": ("NoiseModel",),
    "calib.model.urdf_writer": ("calibrated_urdf", "write_calibrated_urdf"),
    "calib.measurements.dataset": ("read_measurements", "write_measurements", "MeasurementSet"),
    "calib.measurements.simulation": ("simulate", "sample_poses"),
    "calib.measurements.kinds.laser_screen": ("laser_screen", "LaserScreen"),
    "calib.estimators": ("calibrate", "METHODS", "CalibrationResult", "Prior", "LMOptions", "GaussNewtonOptions",
                         "EKFOptions", "OnlineOptions", "OnlineEKF"),
    "calib.analysis.identifiability": ("analyze", "AnalysisOptions", "IdentifiabilityReport", "check_identifiable"),
    "calib.analysis.auto_selection": ("select_base", "BaseSelection", "load_calibration_rig", "resolve_parameters"),
    "calib.measurements.starter": ("starter_setup", "StarterOptions", "StarterSetup"),
    "calib.analysis.pose_selection": ("select_poses", "SelectionOptions", "PoseSelection"),
    "calib.measurements.kinds.spot_pool": ("candidate_pool",),
    "calib.analysis.outliers": ("find_outliers", "reject_outliers"),
    "calib.analysis.accuracy": ("distance_stats", "predicted_mean", "predicted_distances"),
    "calib.runs.study": ("paper_study", "StudyRun"),
    "calib.study.trials": ("StudyOptions",),
    "calib.study.figures": ("StudyFigures",),
    "calib.runs.kinds": ("KindRunOptions",),
    "calib.runs.run": ("calibrate_kind", "Run", "SetRun"),
    "calib.report.outputs": ("study_outputs", "calibration_outputs", "write_outputs", "output_names"),
    "calib.viz.show": ("show", "write_html"),
    "calib.errors": ("CalibError", "InputError", "NotMeasurable", "IdentifiabilityError"),
}
"""Where each public name lives: ``{module: names}``."""

_EXPORTS = {name: module for module, names in _MODULES.items() for name in names}

__all__ = sorted(_EXPORTS)

if TYPE_CHECKING:  # the same names, for IDEs and type checkers; at run time they load on first use
    from calib.analysis.accuracy import distance_stats, predicted_distances, predicted_mean
    from calib.analysis.auto_selection import BaseSelection, load_calibration_rig, resolve_parameters, select_base
    from calib.analysis.identifiability import AnalysisOptions, IdentifiabilityReport, analyze, check_identifiable
    from calib.analysis.outliers import find_outliers, reject_outliers
    from calib.measurements.kinds.spot_pool import candidate_pool
    from calib.analysis.pose_selection import PoseSelection, SelectionOptions, select_poses
    from calib.errors import CalibError, IdentifiabilityError, InputError, NotMeasurable
    from calib.estimators import (METHODS, CalibrationResult, EKFOptions, GaussNewtonOptions, LMOptions, OnlineEKF,
                                  OnlineOptions, Prior, calibrate)
    from calib.measurements.dataset import MeasurementSet, read_measurements, write_measurements
    from calib.measurements.kinds.laser_screen import LaserScreen, laser_screen
    from calib.measurements.simulation import sample_poses, simulate
    from calib.measurements.starter import StarterOptions, StarterSetup, starter_setup
    from calib.model.bundled import mybot_urdf
    from calib.model.noise import NoiseModel
    from calib.model.rig import Rig, load_rig
    from calib.model.setup_file import load_setup
    from calib.model.urdf import load_robot
    from calib.model.urdf_writer import calibrated_urdf, write_calibrated_urdf
    from calib.report.outputs import calibration_outputs, output_names, study_outputs, write_outputs
    from calib.runs.kinds import KindRunOptions
    from calib.runs.run import Run, SetRun, calibrate_kind
    from calib.runs.study import StudyRun, paper_study
    from calib.study.figures import StudyFigures
    from calib.study.trials import StudyOptions
    from calib.viz.show import show, write_html


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value  # later look-ups skip __getattr__
        return value
    raise AttributeError(f"module 'calib' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
