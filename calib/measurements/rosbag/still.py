"""Still windows: the stretches of one stream where the robot, or the marker, stands still.

Each stream is judged on its own clock and its own samples. The speed at a sample is the
displacement across a centred window of :attr:`StillOptions.window` seconds divided by its
length, so that a tracker's sample noise (0.1 mm at 120 Hz is 17 mm/s sample to sample) does not
hide a hold: over 0.2 s it is below 1 mm/s. A sample is still when every speed is below
:attr:`StillOptions.speed` (the largest joint rate [rad/s]; a point's speed [m/s]; a pose's
position [m/s] and rotation [rad/s]). A run of still samples, cut where the stream has a gap, is
trimmed by :attr:`StillOptions.trim` at each end and kept when it then lasts at least
:attr:`StillOptions.time`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GAP_FACTOR = 5.0
"""A gap of more than this many median sample periods ends a window (a dropped stream is not a hold)."""


@dataclass(frozen=True)
class StillOptions:
    """Thresholds of the still-window search.

    Attributes:
        speed: Largest speed of a still sample [rad/s for joints and rotations, m/s for positions].
        time: Shortest still window kept, after trimming [s].
        trim: Cut from each end of a still run [s]: the end of a move is slow but not yet at the posture.
        window: Span of the centred difference that measures the speed [s].
    """

    speed: float = 0.005
    time: float = 1.0
    trim: float = 0.25
    window: float = 0.2


@dataclass(frozen=True)
class Window:
    """A still window of one stream, on that stream's clock.

    Attributes:
        start: First time [s].
        end: Last time [s].
    """

    start: float
    end: float

    @property
    def duration(self) -> float:
        return self.end - self.start

    @property
    def middle(self) -> float:
        return 0.5 * (self.start + self.end)


@dataclass(frozen=True)
class StillWindows:
    """What the search found in one stream.

    Attributes:
        kept: The windows at least ``time`` long after trimming, in time order.
        short: The still runs dropped as too short (after trimming; may have zero or negative length).
    """

    kept: tuple[Window, ...]
    short: tuple[Window, ...]


def speeds(t: np.ndarray, x: np.ndarray, window: float) -> np.ndarray:
    """(n, d) the centred-difference speed of every coordinate [unit/s].

    Args:
        t: (n,) sample times, increasing [s].
        x: (n, d) samples.
        window: Span of the difference [s]; near the ends of the stream it is one-sided and shorter.
    """
    lo = np.searchsorted(t, t - 0.5 * window, side="left")
    hi = np.searchsorted(t, t + 0.5 * window, side="right") - 1
    dt = t[hi] - t[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.abs(x[hi] - x[lo]) / dt[:, None]
    v[dt <= 0] = np.inf  # a lone sample says nothing about its speed
    return v


def still_windows(t: np.ndarray, still: np.ndarray, options: StillOptions) -> StillWindows:
    """The still windows of a stream whose samples at ``t`` (n,) [s] are ``still`` (n,) bool."""
    if len(t) == 0:
        return StillWindows((), ())
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    gap = np.zeros(len(t), dtype=bool)
    gap[1:] = np.diff(t) > GAP_FACTOR * period
    starts = still & (np.r_[True, ~still[:-1]] | gap)
    ends = still & (np.r_[~still[1:], True] | np.r_[gap[1:], False])
    kept, short = [], []
    for a, b in zip(np.flatnonzero(starts), np.flatnonzero(ends)):
        w = Window(float(t[a]) + options.trim, float(t[b]) - options.trim)
        (kept if w.duration >= options.time else short).append(w)
    return StillWindows(tuple(kept), tuple(short))
