"""calib: kinematic calibration of serial robot arms with a laser module and a screen.

The public API (each name is documented in docs/api.md)::

    rig = calib.load_rig("robot.urdf", "robot.toml")
    data = calib.read_measurements("data.csv", rig)
    result = calib.calibrate(rig, data)                  # damped least squares
    calib.write_calibrated_urdf("calibrated.urdf", rig, result.estimate)

Names are imported on first use, so ``import calib`` stays cheap and does nothing else.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "load_rig": "calib.model.rig", "Rig": "calib.model.rig", "load_robot": "calib.model.urdf", "load_setup": "calib.model.setup_file",
    "mybot_urdf": "calib.model.bundled", "example_robot_data_dir": "calib.model.bundled",
    "read_measurements": "calib.measurements.dataset", "write_measurements": "calib.measurements.dataset",
    "MeasurementSet": "calib.measurements.dataset",
    "simulate": "calib.measurements.simulation", "sample_poses": "calib.measurements.simulation", "NoiseModel": "calib.model.noise",
    "calibrate": "calib.estimators", "CalibrationResult": "calib.estimators", "Prior": "calib.estimators",
    "LMOptions": "calib.estimators", "GaussNewtonOptions": "calib.estimators", "EKFOptions": "calib.estimators",
    "OnlineOptions": "calib.estimators", "OnlineEKF": "calib.estimators",
    "distance_stats": "calib.analysis.accuracy", "predicted_mean": "calib.analysis.accuracy", "predicted_distances": "calib.analysis.accuracy",
    "calibrated_urdf": "calib.model.urdf_writer", "write_calibrated_urdf": "calib.model.urdf_writer",
    "paper_study": "calib.report.workflow", "calibrate_measurements": "calib.report.workflow", "write_outputs": "calib.report.workflow",
    "CalibrationOptions": "calib.report.workflow", "StudyOptions": "calib.study.trials",
    "show": "calib.viz.show", "write_html": "calib.viz.show",
    "CalibError": "calib.errors", "InputError": "calib.errors", "NotMeasurable": "calib.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'calib' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
