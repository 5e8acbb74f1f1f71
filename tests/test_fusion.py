"""The fusion target: MyBot laser spots plus a tracker marker on the laser module, calibrated together
(``scripts/fusion_study.py``, docs/fusion.md)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "fusion_study.py"
TRIALS = 20
"""Monte Carlo trials: over 20, the RMS of the error is within about ±25 % of its limit (measured over 60)."""


def _study():
    spec = importlib.util.spec_from_file_location("fusion_study", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_spots_plus_tracker_beat_spots_alone_within_the_cramer_rao_prediction():
    """20 spot poses (±2 mm) plus a 0.1 mm tracker marker on the laser module at 20 other poses, one truth per
    trial: the fused laser frames (plain FK at 40 fresh poses, against the true robot) are closer to the truth than
    those of the spots alone on the same 20 poses, and their RMS error is within 1.2x of the Cramér-Rao prediction
    from the fused covariance (and not far below it: the prediction is not inflated). 20 trials, about 4 s: the
    prediction is a statement about the spread over noise, which one trial cannot check."""
    study = _study()
    results = study.fusion_trials(TRIALS)
    fused, alone = study.rms([t.fused for t in results]), study.rms([t.spots for t in results])
    predicted = study.rms([t.fused_predicted for t in results])
    assert fused < 0.8 * alone
    assert 0.6 * predicted < fused < 1.2 * predicted
    assert np.mean([t.fused < t.spots for t in results]) >= 0.8
