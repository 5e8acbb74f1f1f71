"""The two jobs of ``calib run`` as library functions returning typed run objects.

* :mod:`calib.runs.study`: the paper's simulated study, :class:`~calib.runs.study.StudyRun`;
* :mod:`calib.runs.kinds`: a calibration from measurements of any kind (laser spots, sockets, points, poses,
  planes, flush contacts), :class:`~calib.runs.kinds.KindRun`.

They compute; :mod:`calib.report` writes the tables, plots, JSON and Markdown from their results.
"""
