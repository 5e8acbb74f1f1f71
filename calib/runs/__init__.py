"""The two jobs of ``calib run`` as library functions returning typed run objects.

* :mod:`calib.runs.study`: the paper's simulated study, :class:`~calib.runs.study.StudyRun`;
* :mod:`calib.runs.run`: a calibration from one measurement set or several, of any kind (laser spots, sockets,
  points, poses, planes, flush contacts), :class:`~calib.runs.run.Run` (the fit of every set at once in
  :mod:`calib.runs.fit`, the steps per set in :mod:`calib.runs.kinds`).

They compute; :mod:`calib.report` writes the tables, plots, JSON and Markdown from their results.
"""
