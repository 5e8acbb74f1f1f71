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

_EXPORTS = {
    # model
    "load_rig": "calib.model.rig", "Rig": "calib.model.rig", "load_robot": "calib.model.urdf",
    "load_setup": "calib.model.setup_file", "mybot_urdf": "calib.model.bundled", "NoiseModel": "calib.model.noise",
    "calibrated_urdf": "calib.model.urdf_writer", "write_calibrated_urdf": "calib.model.urdf_writer",
    # measurements
    "read_measurements": "calib.measurements.dataset", "write_measurements": "calib.measurements.dataset",
    "MeasurementSet": "calib.measurements.dataset",
    "simulate": "calib.measurements.simulation", "sample_poses": "calib.measurements.simulation",
    # estimators
    "calibrate": "calib.estimators", "METHODS": "calib.estimators", "CalibrationResult": "calib.estimators",
    "Prior": "calib.estimators", "LMOptions": "calib.estimators", "GaussNewtonOptions": "calib.estimators",
    "EKFOptions": "calib.estimators", "OnlineOptions": "calib.estimators", "OnlineEKF": "calib.estimators",
    # analysis
    "analyze": "calib.analysis.identifiability", "AnalysisOptions": "calib.analysis.identifiability",
    "IdentifiabilityReport": "calib.analysis.identifiability",
    "check_identifiable": "calib.analysis.identifiability",
    "select_base": "calib.analysis.auto_selection", "BaseSelection": "calib.analysis.auto_selection",
    "load_calibration_rig": "calib.analysis.auto_selection",
    "select_poses": "calib.analysis.pose_selection", "SelectionOptions": "calib.analysis.pose_selection",
    "PoseSelection": "calib.analysis.pose_selection", "candidate_pool": "calib.analysis.pose_pool",
    "find_outliers": "calib.analysis.outliers", "reject_outliers": "calib.analysis.outliers",
    "distance_stats": "calib.analysis.accuracy", "predicted_mean": "calib.analysis.accuracy",
    "predicted_distances": "calib.analysis.accuracy",
    # the two jobs of `calib run`, and their outputs
    "paper_study": "calib.runs.study", "StudyRun": "calib.runs.study", "StudyOptions": "calib.study.trials",
    "StudyFigures": "calib.study.figures",
    "calibrate_measurements": "calib.runs.calibration", "CalibrationRun": "calib.runs.calibration",
    "CalibrationOptions": "calib.runs.calibration",
    "study_outputs": "calib.report.outputs", "calibration_outputs": "calib.report.outputs",
    "write_outputs": "calib.report.outputs", "output_names": "calib.report.outputs",
    # viewer
    "show": "calib.viz.show", "write_html": "calib.viz.show",
    # errors
    "CalibError": "calib.errors", "InputError": "calib.errors", "NotMeasurable": "calib.errors",
    "IdentifiabilityError": "calib.errors",
}

__all__ = sorted(_EXPORTS)

if TYPE_CHECKING:  # the same names, for IDEs and type checkers; at run time they load on first use
    from calib.analysis.accuracy import distance_stats, predicted_distances, predicted_mean
    from calib.analysis.auto_selection import BaseSelection, load_calibration_rig, select_base
    from calib.analysis.identifiability import AnalysisOptions, IdentifiabilityReport, analyze, check_identifiable
    from calib.analysis.outliers import find_outliers, reject_outliers
    from calib.analysis.pose_pool import candidate_pool
    from calib.analysis.pose_selection import PoseSelection, SelectionOptions, select_poses
    from calib.errors import CalibError, IdentifiabilityError, InputError, NotMeasurable
    from calib.estimators import (METHODS, CalibrationResult, EKFOptions, GaussNewtonOptions, LMOptions, OnlineEKF,
                                  OnlineOptions, Prior, calibrate)
    from calib.measurements.dataset import MeasurementSet, read_measurements, write_measurements
    from calib.measurements.simulation import sample_poses, simulate
    from calib.model.bundled import mybot_urdf
    from calib.model.noise import NoiseModel
    from calib.model.rig import Rig, load_rig
    from calib.model.setup_file import load_setup
    from calib.model.urdf import load_robot
    from calib.model.urdf_writer import calibrated_urdf, write_calibrated_urdf
    from calib.report.outputs import calibration_outputs, output_names, study_outputs, write_outputs
    from calib.runs.calibration import CalibrationOptions, CalibrationRun, calibrate_measurements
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
