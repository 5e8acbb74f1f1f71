"""Which spot is which beam: assign the whole pattern against the nominal prediction.

The arm's errors move all spots of a pose together, far more than they deform
the pattern. So each assignment (a permutation of the detected spots) is
scored by the RMS distance between detected and predicted spots *after
removing their mean shift*, and the best one wins only when the second best is
clearly worse. Otherwise the image is rejected: a wrong label is worse than a
missing pose.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

MAX_BEAMS = 8
"""Largest pattern assigned by exhaustive search (8! = 40320 permutations)."""


@dataclass(frozen=True)
class Assignment:
    """The best labelling of a pattern.

    Attributes:
        order: ``order[beam]`` is the detected spot of that beam.
        residual_m: RMS distance after removing the common shift, best assignment [m].
        second_m: The same for the second-best assignment [m] (inf for a single beam).
        shift_m: (2,) mean shift of the detected spots from the prediction, best assignment [m].
        ambiguous: The two are too close to call.
    """

    order: tuple[int, ...]
    residual_m: float
    second_m: float
    shift_m: np.ndarray
    ambiguous: bool


def assign(detected: np.ndarray, predicted: np.ndarray, *, ratio: float = 2.0, min_gap: float = 0.01) -> Assignment:
    """Assign detected spots to beams as a whole pattern.

    Args:
        detected: (L, 2) spots found in the image, screen (y, z) [m].
        predicted: (L, 2) nominal spots of the pose, beam order [m].
        ratio: The second-best residual must exceed the best one this many times...
        min_gap: ...and by this much [m]; otherwise the assignment is ambiguous.

    Raises:
        ValueError: the counts differ, or there are more than :data:`MAX_BEAMS` beams.
    """
    detected, predicted = np.asarray(detected, float), np.asarray(predicted, float)
    n = len(predicted)
    if len(detected) != n or n > MAX_BEAMS:
        raise ValueError(f"need 1 to {MAX_BEAMS} detected spots for {n} beams, not {len(detected)}")
    scored = []
    for order in itertools.permutations(range(n)):
        diff = detected[list(order)] - predicted
        shift = diff.mean(axis=0)
        scored.append((float(np.sqrt(np.mean(np.sum((diff - shift) ** 2, axis=1)))), order, shift))
    scored.sort(key=lambda s: s[0])
    best, order, shift = scored[0]
    second = scored[1][0] if len(scored) > 1 else np.inf
    return Assignment(tuple(order), best, second, shift, bool(second < max(ratio * best, best + min_gap)))
