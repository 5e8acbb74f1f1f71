"""The two jobs of ``calib run`` as library functions returning typed run objects.

* :mod:`calib.runs.study`: the paper's simulated study, :class:`~calib.runs.study.StudyRun`;
* :mod:`calib.runs.calibration`: calibration from a measurement file,
  :class:`~calib.runs.calibration.CalibrationRun`.

They compute; :mod:`calib.report` writes the tables, plots, JSON and Markdown from their results.
"""
