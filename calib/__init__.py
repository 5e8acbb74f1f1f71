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
    "load_rig": "calib.rig", "Rig": "calib.rig", "load_robot": "calib.robot", "load_setup": "calib.setup",
    "mybot_urdf": "calib.data", "example_robot_data_dir": "calib.data",
    "read_measurements": "calib.measurements", "write_measurements": "calib.measurements",
    "MeasurementSet": "calib.measurements",
    "simulate": "calib.simulation", "sample_poses": "calib.simulation", "NoiseModel": "calib.noise",
    "calibrate": "calib.estimators", "CalibrationResult": "calib.estimators", "Prior": "calib.estimators",
    "LMOptions": "calib.estimators", "GaussNewtonOptions": "calib.estimators", "EKFOptions": "calib.estimators",
    "OnlineOptions": "calib.estimators", "OnlineEKF": "calib.estimators",
    "distance_stats": "calib.accuracy", "predicted_mean": "calib.accuracy", "predicted_distances": "calib.accuracy",
    "calibrated_urdf": "calib.urdf_out", "write_calibrated_urdf": "calib.urdf_out",
    "paper_study": "calib.workflow", "calibrate_measurements": "calib.workflow", "write_outputs": "calib.workflow",
    "CalibrationOptions": "calib.workflow", "StudyOptions": "calib.study",
    "show": "calib.viz", "write_html": "calib.viz",
    "CalibError": "calib.errors", "InputError": "calib.errors", "NotMeasurable": "calib.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'calib' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
