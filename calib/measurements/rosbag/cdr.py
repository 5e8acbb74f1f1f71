"""Batch decoding of the common fixed-layout ROS 2 messages straight from their CDR bytes, with numpy.

A recording's ``JointState`` messages all name the same joints and its ``PointStamped`` messages
the same frame, so they have one length and one layout: only the stamp and the numbers change.
Messages of one topic are grouped by length; the first of a group is walked field by field (CDR,
little-endian, alignment counted from the end of the 4-byte encapsulation header) to find where
the stamp and the numbers lie; every message of the group whose other bytes (frame and joint
names, counts) equal the first one's is then read as one strided array. A message that does not
fit (another layout, big-endian, another joint set) is left to ``rosbags``' own deserializer:
the fast path changes the speed, never the values (tests/test_rosbag.py compares both).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

CDR_LE = (b"\x00\x01", b"\x00\x03")
"""Encapsulation ids of little-endian plain CDR (ROS 2's default), and of XCDR2 little-endian."""
_HEADER = 4


@dataclass(frozen=True)
class Layout:
    """Where the numbers of one message lie.

    Attributes:
        fixed_end: Bytes from 12 (past the stamp) to here must equal the group's first message.
        doubles: Byte offset of each float64 read, in the order of the values.
        names: The strings of the message that are not numbers (JointState names; '' otherwise).
        frame: ``header.frame_id``.
    """

    fixed_end: int
    doubles: tuple[int, ...]
    names: tuple[str, ...]
    frame: str


def _align(pos: int, n: int) -> int:
    rel = pos - _HEADER
    return pos + (-rel) % n


def _string(raw: bytes, pos: int) -> tuple[str, int]:
    pos = _align(pos, 4)
    (n,) = struct.unpack_from("<I", raw, pos)
    return raw[pos + 4: pos + 4 + n].rstrip(b"\x00").decode("utf-8"), pos + 4 + n


def _count(raw: bytes, pos: int) -> tuple[int, int]:
    pos = _align(pos, 4)
    return struct.unpack_from("<I", raw, pos)[0], pos + 4


def layout(msgtype: str, raw: bytes) -> Layout | None:
    """The layout of one message of a type this module knows, or None (unknown type, not little-endian CDR)."""
    if raw[:2] not in CDR_LE or msgtype not in _WALKERS:
        return None
    try:
        frame, pos = _string(raw, 12)
        return _WALKERS[msgtype](raw, pos, frame)
    except (struct.error, UnicodeDecodeError, IndexError):
        return None


def _doubles_at(pos: int, n: int) -> tuple[tuple[int, ...], int]:
    pos = _align(pos, 8)
    return tuple(pos + 8 * i for i in range(n)), pos + 8 * n


def _point(raw: bytes, pos: int, frame: str) -> Layout:
    start = _align(pos, 8)
    doubles, end = _doubles_at(pos, 3)
    return _checked(raw, Layout(start, doubles, (), frame), end)


def _pose(raw: bytes, pos: int, frame: str) -> Layout:
    start = _align(pos, 8)
    doubles, end = _doubles_at(pos, 7)
    return _checked(raw, Layout(start, doubles, (), frame), end)


def _transform(raw: bytes, pos: int, frame: str) -> Layout:
    child, pos = _string(raw, pos)
    start = _align(pos, 8)
    doubles, end = _doubles_at(pos, 7)
    return _checked(raw, Layout(start, doubles, (child,), frame), end)


def _joints(raw: bytes, pos: int, frame: str) -> Layout | None:
    n, pos = _count(raw, pos)
    names = []
    for _ in range(n):
        name, pos = _string(raw, pos)
        names.append(name)
    m, pos = _count(raw, pos)
    if m != n:
        return None
    start = pos
    doubles, end = _doubles_at(pos, n)
    return Layout(start if n == 0 else _align(start, 8), doubles, tuple(names), frame) if end <= len(raw) else None


def _checked(raw: bytes, lay: Layout, end: int) -> Layout | None:
    """``lay`` when the message ends where the layout says (nothing after the numbers, up to padding)."""
    return lay if len(raw) - 4 < end <= len(raw) else None


_WALKERS = {"geometry_msgs/msg/PointStamped": _point, "geometry_msgs/msg/PoseStamped": _pose,
            "geometry_msgs/msg/TransformStamped": _transform, "sensor_msgs/msg/JointState": _joints}
"""The layout walker of each message type decoded here."""
DECODED = tuple(_WALKERS)
"""The message types decoded here."""


def decode(msgtype: str, raws: list[bytes]) -> tuple[np.ndarray, np.ndarray, dict[int, Layout], np.ndarray]:
    """Decode the messages that fit a known layout.

    Args:
        msgtype: Their type.
        raws: (n) raw CDR messages.

    Returns:
        ``ok`` (n,) bool: decoded here; ``stamps`` (n,) int64 [ns] (0 where not ok); ``layouts``: group id ->
        layout; ``group`` (n,) the group id of each message (-1 where not ok). The values are read with
        :func:`values`.
    """
    n = len(raws)
    ok = np.zeros(n, dtype=bool)
    stamps = np.zeros(n, dtype=np.int64)
    group = np.full(n, -1)
    layouts: dict[int, Layout] = {}
    lengths = np.fromiter((len(r) for r in raws), dtype=np.int64, count=n)
    for length in np.unique(lengths):
        idx = np.flatnonzero(lengths == length)
        first = bytes(raws[idx[0]])
        lay = layout(msgtype, first)
        if lay is None:
            continue
        block = np.frombuffer(b"".join(raws[i] for i in idx), dtype=np.uint8).reshape(len(idx), int(length))
        same = np.all(block[:, 12: lay.fixed_end] == block[0, 12: lay.fixed_end], axis=1)
        same &= np.all(block[:, :4] == block[0, :4], axis=1)
        rows = idx[same]
        gid = len(layouts)
        layouts[gid] = lay
        ok[rows], group[rows] = True, gid
        sec = block[same, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
        nsec = block[same, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
        stamps[rows] = sec * 1_000_000_000 + nsec
    return ok, stamps, layouts, group


def values(raws: list[bytes], rows: np.ndarray, lay: Layout) -> np.ndarray:
    """(len(rows), len(lay.doubles)) the float64 numbers of the messages ``rows`` of one group."""
    length = len(raws[rows[0]])
    block = np.frombuffer(b"".join(raws[i] for i in rows), dtype=np.uint8).reshape(len(rows), length)
    cols = np.array(lay.doubles, dtype=int)[:, None] + np.arange(8)[None, :]
    return np.ascontiguousarray(block[:, cols.ravel()]).view("<f8").reshape(len(rows), len(lay.doubles))
