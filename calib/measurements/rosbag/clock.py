"""The offset between two streams' clocks, from the pattern of their still windows.

Both streams see the same holds, each on its own clock. For an offset ``d`` (the stream's clock
minus the joints' clock), a joint window and a stream window agree when their middles differ by
``d`` within a tolerance. The estimate is the offset that makes the most windows agree (every
pairwise difference of middles is a candidate), refined as the median of the agreeing
differences.

A hold pattern repeats every posture, so an offset and the same offset plus one posture period
pair the windows almost equally well. The estimate is therefore refused when it is larger than
half the median spacing between postures (:data:`HALF_PERIOD`), or when another offset at least
a tolerance away pairs as many windows: the pairing would be a guess. A known offset can be given
instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.measurements.rosbag.still import Window

HALF_PERIOD = 0.5
"""The largest offset estimated from the pattern, as a fraction of the median spacing of the joint windows."""
TOLERANCE = 0.25
"""Two windows agree when their middles differ from the offset by less than this fraction of the shortest
median window duration of the two streams [s/s], at most :data:`MAX_TOLERANCE`."""
MAX_TOLERANCE = 0.5
"""[s]"""


@dataclass(frozen=True)
class ClockOffset:
    """The estimated offset of one stream's clock against the joints' clock.

    Attributes:
        seconds: The stream's clock minus the joints' clock [s].
        agreeing: Number of joint windows paired at this offset.
        limit: The largest offset the pattern can tell apart from one posture more or less [s] (inf for one window).
        given: True when the user gave the offset rather than the pattern.
    """

    seconds: float
    agreeing: int
    limit: float
    given: bool = False


class AmbiguousOffset(ValueError):
    """The still windows cannot tell the clock offset.

    Attributes:
        seconds: The best offset found [s].
        limit: The largest offset that the pattern can tell [s].
        rival: Another offset that pairs as many windows, or None.
        agreeing: Windows paired at ``seconds``.
    """

    def __init__(self, seconds: float, limit: float, rival: float | None, agreeing: int) -> None:
        self.seconds, self.limit, self.rival, self.agreeing = seconds, limit, rival, agreeing
        super().__init__(f"offset {seconds:.3f} s, limit {limit:.3f} s, rival {rival}")


def middles(windows: tuple[Window, ...]) -> np.ndarray:
    """(n,) the middle of every window [s]."""
    return np.array([w.middle for w in windows], dtype=float)


def estimate_offset(joints: tuple[Window, ...], stream: tuple[Window, ...]) -> ClockOffset:
    """The offset of ``stream``'s clock against the joints' clock from the two sets of still windows.

    Raises:
        AmbiguousOffset: the best offset is beyond the limit, or another one pairs as many windows.
        ValueError: a stream has no window.
    """
    if not joints or not stream:
        raise ValueError("no still window to pair")
    a, b = middles(joints), middles(stream)
    tol = min(MAX_TOLERANCE, TOLERANCE * min(np.median([w.duration for w in joints]),
                                             np.median([w.duration for w in stream])))
    diffs = np.sort((b[None, :] - a[:, None]).ravel())
    counts = np.searchsorted(diffs, diffs + tol, side="right") - np.searchsorted(diffs, diffs - tol, side="left")
    best = int(np.argmax(counts))
    agreeing = np.abs(diffs - diffs[best]) < tol
    seconds = float(np.median(diffs[agreeing]))
    limit = HALF_PERIOD * float(np.median(np.diff(a))) if len(a) > 1 else np.inf
    far = np.abs(diffs - seconds) >= 2 * tol
    rival = float(diffs[far][np.argmax(counts[far])]) if far.any() and counts[far].max() >= counts[best] else None
    n = _paired(a, b, seconds, tol)
    if abs(seconds) > limit or rival is not None:
        raise AmbiguousOffset(seconds, limit, rival, n)
    return ClockOffset(seconds, n, limit)


def _paired(a: np.ndarray, b: np.ndarray, offset: float, tol: float) -> int:
    """Joint windows whose middle has a stream window's middle within ``tol`` at ``offset``."""
    return int(sum(np.any(np.abs(b - offset - x) < tol) for x in a))
