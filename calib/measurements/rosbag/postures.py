"""Static postures: the joints' still windows paired with the still windows of every measuring stream.

Each stream's still windows are found on its own (:mod:`~calib.measurements.rosbag.still`); each
measuring stream's clock offset against the joints is estimated from the windows
(:mod:`~calib.measurements.rosbag.clock`) or given. A posture is a joint window intersected with
the overlapping still window of every measuring stream, mapped onto the joints' clock; it is kept
when that intersection still lasts ``StillOptions.time``. Its row is the mean of each stream's
samples inside it; its spread is reported. Every window that does not become a posture is listed
with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.measurements.rosbag.clock import ClockOffset, estimate_offset
from calib.measurements.rosbag.still import StillOptions, StillWindows, Window, speeds, still_windows
from calib.measurements.rosbag.bag import Stream

IMAGE_SPEED = 0.05
"""Default still threshold of an image stream: the largest change of a thumbnail cell [grey fraction/s]."""


@dataclass(frozen=True)
class Posture:
    """One static posture.

    Attributes:
        window: The posture's time span on the joints' clock [s].
        q: (n_joints,) mean joint values [rad or m].
        q_spread: (n_joints,) standard deviation of each joint over the window [rad or m].
        values: Stream name -> (d,) mean of its values (a position [m], or a pose with a unit quaternion).
        spreads: Stream name -> RMS distance of its positions from their mean [m].
        samples: Stream name (the joints' topic too) -> number of samples averaged.
        labels: Label stream name -> the last label received before the posture's middle.
        image: Message number of the image nearest the posture's middle, or None.
    """

    window: Window
    q: np.ndarray
    q_spread: np.ndarray
    values: dict[str, np.ndarray]
    spreads: dict[str, float]
    samples: dict[str, int]
    labels: dict[str, str]
    image: int | None = None


@dataclass(frozen=True)
class Dropped:
    """A still window that did not become a posture.

    Attributes:
        stream: The stream whose window it is.
        window: Its span on that stream's clock [s].
        reason: Why (too short, no partner, moving marker, no label yet).
    """

    stream: str
    window: Window
    reason: str


@dataclass(frozen=True)
class Pairing:
    """What was found in the bag.

    Attributes:
        postures: The postures, in time order.
        dropped: Every still window not used, with its reason.
        offsets: Measuring stream name -> its clock offset against the joints.
        windows: Stream name -> number of still windows found (before pairing).
        joints_topic: The joints' stream name.
    """

    postures: tuple[Posture, ...]
    dropped: tuple[Dropped, ...]
    offsets: dict[str, ClockOffset]
    windows: dict[str, int]
    joints_topic: str


def stream_speed(stream: Stream, window: float) -> np.ndarray:
    """(n,) the largest speed of a stream's samples: joint rate [rad/s or m/s], point speed [m/s],
    a pose's position [m/s] or rotation [rad/s] speed, or an image thumbnail's largest change [1/s]."""
    role = stream.request.role
    if role == "joints":
        return speeds(stream.t, stream.values, window).max(axis=1)
    if role == "images":
        flat = stream.extra.reshape(len(stream.t), -1)
        return speeds(stream.t, flat, window).max(axis=1)
    v = np.linalg.norm(speeds(stream.t, stream.values[:, :3], window), axis=1)
    if role == "poses":
        dq = speeds(stream.t, _aligned(stream.values[:, 3:]), window)
        v = np.maximum(v, 2.0 * np.linalg.norm(dq, axis=1))  # |dq| ~ angle / 2 for small rotations
    return v


def _aligned(quats: np.ndarray) -> np.ndarray:
    """(n, 4) unit quaternions with signs made continuous (q and -q are one rotation)."""
    q = quats / np.linalg.norm(quats, axis=1, keepdims=True)
    signs = np.ones(len(q))
    if len(q) > 1:
        flips = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0
        signs[1:] = np.where(np.cumsum(flips) % 2, -1.0, 1.0)
    return q * signs[:, None]


def find_windows(stream: Stream, options: StillOptions, speed: float | None = None) -> StillWindows:
    """The still windows of ``stream`` with threshold ``speed`` (default ``options.speed``)."""
    v = stream_speed(stream, options.window)
    return still_windows(stream.t, v < (options.speed if speed is None else speed), options)


def pair(joints: Stream, measured: tuple[Stream, ...], options: StillOptions, offsets: dict[str, float] | None = None,
         labels: tuple[Stream, ...] = (), images: Stream | None = None, image_speed: float = IMAGE_SPEED) -> Pairing:
    """The static postures of the bag.

    Args:
        joints: The joints' stream.
        measured: The measuring streams (points, poses), each needed still in every posture.
        options: The still-window thresholds.
        offsets: Stream name -> a known clock offset [s] (its clock minus the joints'); the others are estimated.
        labels: Label streams: each posture takes the last label received before its middle (bag receive time).
        images: An image stream: each posture takes the image nearest its middle, inside a still window of the images.
        image_speed: The images' still threshold [1/s].

    Raises:
        AmbiguousOffset: (from :func:`~calib.measurements.rosbag.clock.estimate_offset`, its ``stream`` attribute set)
            the still windows cannot tell a stream's clock offset.
    """
    offsets = offsets or {}
    found = {joints.request.name: find_windows(joints, options)}
    cameras = (images,) if images is not None else ()
    for s in measured + cameras:
        found[s.request.name] = find_windows(s, options, image_speed if s is images else None)
    dropped = [Dropped(name, w, "too short") for name, f in found.items() for w in f.short]
    clock: dict[str, ClockOffset] = {}
    for s in measured + cameras:
        name = s.request.name
        if name in offsets:
            clock[name] = ClockOffset(offsets[name], 0, np.inf, given=True)
        elif not found[name].kept or not found[joints.request.name].kept:
            clock[name] = ClockOffset(0.0, 0, np.inf)
        else:
            try:
                clock[name] = estimate_offset(found[joints.request.name].kept, found[name].kept)
            except ValueError as e:
                e.stream = name
                raise
    postures, used = [], {name: set() for name in found}
    for w in found[joints.request.name].kept:
        span, reason = w, None
        for s in measured + cameras:
            span, reason = _overlap(span, s, found[s.request.name], clock[s.request.name].seconds, used, options)
            if reason:
                break
        if reason is None and span.duration < options.time:
            reason = f"too short once paired ({span.duration:.2f} s in every stream)"
        posture, reason = (None, reason) if reason else _posture(span, joints, measured, clock, labels, images)
        if reason:
            dropped.append(Dropped(joints.request.name, w, reason))
        else:
            postures.append(posture)
    for s in measured + cameras:
        name = s.request.name
        dropped += [Dropped(name, w, "no partner in the joints' still windows")
                    for i, w in enumerate(found[name].kept) if i not in used[name]]
    return Pairing(tuple(postures), tuple(sorted(dropped, key=lambda d: (d.stream, d.window.start))), clock,
                   {name: len(f.kept) + len(f.short) for name, f in found.items()}, joints.request.name)


def _overlap(span: Window, stream: Stream, found: StillWindows, offset: float, used: dict[str, set],
             options: StillOptions) -> tuple[Window, str | None]:
    """``span`` cut to the stream's best-overlapping still window (joints' clock), or the reason there is none."""
    name = stream.request.name
    best, best_i = None, None
    for i, w in enumerate(found.kept):
        a, b = max(span.start, w.start - offset), min(span.end, w.end - offset)
        if b > a and (best is None or b - a > best.duration):
            best, best_i = Window(a, b), i
    if best is None:
        inside = np.count_nonzero((stream.t >= span.start + offset) & (stream.t <= span.end + offset))
        return span, (f"moving {name}" if inside else f"no partner: no {name} sample")
    used[name].add(best_i)
    return best, None


def _posture(span: Window, joints: Stream, measured: tuple[Stream, ...], clock: dict[str, ClockOffset],
             labels: tuple[Stream, ...], images: Stream | None) -> tuple[Posture | None, str | None]:
    """The posture over ``span`` (joints' clock), or None and the reason (no label yet, no image inside)."""
    inside = (joints.t >= span.start) & (joints.t <= span.end)
    q = joints.values[inside]
    values, spreads, samples = {}, {}, {joints.request.name: int(q.shape[0])}
    for s in measured:
        name = s.request.name
        shift = clock[name].seconds
        x = s.values[(s.t >= span.start + shift) & (s.t <= span.end + shift)]
        mean = x.mean(axis=0)
        if s.request.role == "poses":
            quats = _aligned(x[:, 3:])
            quats *= np.sign(quats @ quats[0])[:, None]
            mean[3:] = quats.mean(axis=0) / np.linalg.norm(quats.mean(axis=0))
        values[name] = mean
        spreads[name] = float(np.sqrt(np.mean(np.sum((x[:, :3] - mean[:3]) ** 2, axis=1))))
        samples[name] = int(len(x))
    middle_received = float(np.interp(span.middle, joints.t, joints.received))
    texts = {}
    for s in labels:
        before = np.flatnonzero(s.received <= middle_received)
        if not before.size:
            return None, f"no label yet on {s.request.name}"
        texts[s.request.name] = s.texts[before[-1]]
    image = None
    if images is not None:
        shift = clock[images.request.name].seconds
        inside_images = np.flatnonzero((images.t >= span.start + shift) & (images.t <= span.end + shift))
        if not inside_images.size:
            return None, f"no image of {images.request.name} inside"
        nearest = inside_images[np.argmin(np.abs(images.t[inside_images] - span.middle - shift))]
        image, samples[images.request.name] = int(images.index[nearest]), int(len(inside_images))
    return Posture(span, q.mean(axis=0), q.std(axis=0), values, spreads, samples, texts, image), None
