"""Reading the topics of a ROS bag into arrays, on ``rosbags`` (no ROS installation).

``rosbags`` reads ROS 2 bags (sqlite3 and mcap storage; the bag is the folder with
``metadata.yaml``) and ROS 1 ``.bag`` files. Every topic asked for is read in one pass;
its messages are checked against the types that the topic's role accepts, and turned into
times and values. A message's time is its ``header.stamp`` (the clock of the device that
measured it), or the bag's receive time with ``stamps="bag"``; ``std_msgs/String`` has no
header and always takes the receive time. Times are seconds from the bag's first receive time.

Every problem raises :class:`BagError`, naming the bag and the topic.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from calib.errors import InputError
from calib.measurements.rosbag import cdr
from calib.measurements.rosbag.images import ImageMessageError

JOINT_TYPES = ("sensor_msgs/msg/JointState",)
TF_TYPE = "tf2_msgs/msg/TFMessage"
POSITION_TYPES = ("geometry_msgs/msg/PointStamped", "geometry_msgs/msg/PoseStamped",
                  "geometry_msgs/msg/TransformStamped", "geometry_msgs/msg/PoseWithCovarianceStamped", TF_TYPE)
POSE_TYPES = POSITION_TYPES[1:]
LABEL_TYPES = ("std_msgs/msg/String",)
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
ROLES = {"joints": JOINT_TYPES, "points": POSITION_TYPES, "poses": POSE_TYPES, "labels": LABEL_TYPES,
         "images": IMAGE_TYPES}
"""The message types each role of a topic accepts (ROS 2 names; ROS 1 bags are read with the same names)."""


class BagError(InputError):
    """A bag, or one of its topics, that cannot be used (exit code 2 on the command line).

    Attributes:
        topic: The topic at fault, or None for the bag itself.
    """

    def __init__(self, message: str, *, path: str | Path, topic: str | None = None, hint: str | None = None) -> None:
        self.topic = topic
        super().__init__(f"topic {topic}: {message}" if topic else message, path=path, hint=hint)


@dataclass(frozen=True)
class Request:
    """One stream to read.

    Attributes:
        topic: The topic, as ROS names it (``/joint_states``).
        role: A key of :data:`ROLES`.
        child: For ``tf2_msgs/TFMessage`` topics (``/tf``), the ``child_frame_id`` to keep.
    """

    topic: str
    role: str
    child: str | None = None

    @property
    def name(self) -> str:
        """``topic`` or ``topic:child``: how reports name the stream."""
        return f"{self.topic}:{self.child}" if self.child else self.topic


@dataclass(frozen=True)
class Stream:
    """The messages of one stream, in time order.

    Attributes:
        request: What was asked for.
        msgtype: The topic's message type.
        t: (n,) message times [s], from the bag's first receive time, on the stream's clock.
        received: (n,) the bag's receive times [s], same origin.
        values: (n, d) joints [rad or m] in the chain's order; positions (x, y, z) [m]; poses
            (x, y, z, qx, qy, qz, qw) [m, unit quaternion]; for labels and images, (n, 0).
        texts: (n,) label strings (labels only).
        index: (n,) message number on the topic (images: to fetch the chosen ones in a second pass).
        frame: The ``header.frame_id`` of the first message ('' if none).
        skipped: Messages read but not used, and why.
        extra: Role-specific arrays (images: (n, h, w) grey thumbnails in [0, 1]).
    """

    request: Request
    msgtype: str
    t: np.ndarray
    received: np.ndarray
    values: np.ndarray
    texts: tuple[str, ...] = ()
    index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    frame: str = ""
    skipped: dict[str, int] = field(default_factory=dict)
    extra: np.ndarray | None = None


def _stamp_ns(msg) -> int:
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def _position(msg) -> tuple[float, ...]:
    p = msg.point if hasattr(msg, "point") else _pose(msg)[0]
    return (p.x, p.y, p.z)


def _pose(msg):
    """(position, orientation) objects of a PoseStamped, PoseWithCovarianceStamped or TransformStamped."""
    if hasattr(msg, "transform"):
        return msg.transform.translation, msg.transform.rotation
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    return pose.position, pose.orientation


def _pose_values(msg) -> tuple[float, ...]:
    p, q = _pose(msg)
    return (p.x, p.y, p.z, q.x, q.y, q.z, q.w)


class _Collector:
    """Times and values of one request as messages come."""

    def __init__(self, request: Request, msgtype: str, joint_names: tuple[str, ...], stamps: str,
                 thumbnail: Callable | None) -> None:
        self.request, self.msgtype, self.joint_names, self.stamps = request, msgtype, joint_names, stamps
        self.thumbnail = thumbnail
        self.t: list[int] = []
        self.received: list[int] = []
        self.values: list = []
        self.texts: list[str] = []
        self.index: list[int] = []
        self.extra: list = []
        self.chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self.frame = ""
        self.skipped: dict[str, int] = {}
        self.count = 0
        self.names_seen: set[str] = set()
        self._columns: dict[tuple[str, ...], np.ndarray | None] = {}

    def add(self, msg, received_ns: int) -> None:
        number, self.count = self.count, self.count + 1
        if self.msgtype == TF_TYPE:
            for tf in msg.transforms:
                if tf.child_frame_id.lstrip("/") == self.request.child.lstrip("/"):
                    self._keep(tf, received_ns, number)
            return
        self._keep(msg, received_ns, number)

    def add_batch(self, lay, stamp_ns: np.ndarray, received_ns: np.ndarray, numbers: np.ndarray,
                  rows: np.ndarray) -> None:
        """Messages of one layout decoded from their bytes (:mod:`.cdr`): ``numbers`` (m, k) in field order."""
        role = self.request.role
        if role == "joints":
            columns = self._joint_columns(lay.names)
            if columns is None:
                self._skip("without every joint of the chain", len(rows))
                return
            numbers = numbers[:, columns]
        else:
            numbers = numbers[:, :3] if role == "points" else numbers
        self.frame = self.frame or lay.frame
        self.chunks.append((stamp_ns if self.stamps == "header" else received_ns, received_ns, numbers, rows))

    def _keep(self, msg, received_ns: int, number: int) -> None:
        role = self.request.role
        if role == "joints":
            columns = self._joint_columns(tuple(msg.name))
            if columns is None:
                self._skip("without every joint of the chain")
                return
            position = np.asarray(msg.position, dtype=float)
            if len(position) != len(msg.name):
                self._skip("with fewer positions than names")
                return
            self.values.append(position[columns])
        elif role == "points":
            self.values.append(_position(msg))
        elif role == "poses":
            self.values.append(_pose_values(msg))
        elif role == "labels":
            self.texts.append(str(msg.data))
        elif role == "images":
            self.extra.append(self.thumbnail(msg))
        has_header = hasattr(msg, "header")
        if has_header and not self.frame:
            self.frame = msg.header.frame_id
        self.t.append(_stamp_ns(msg) if has_header and self.stamps == "header" else received_ns)
        self.received.append(received_ns)
        self.index.append(number)

    def _skip(self, why: str, n: int = 1) -> None:
        self.skipped[why] = self.skipped.get(why, 0) + n

    def _joint_columns(self, names: tuple[str, ...]) -> np.ndarray | None:
        if names not in self._columns:
            self.names_seen.update(names)
            where = {n: i for i, n in enumerate(names)}
            self._columns[names] = (np.array([where[j] for j in self.joint_names])
                                    if all(j in where for j in self.joint_names) else None)
        return self._columns[names]

    def stream(self, origin_ns: int) -> Stream:
        width = {"joints": len(self.joint_names), "points": 3, "poses": 7}.get(self.request.role, 0)
        t = np.concatenate([np.array(self.t, dtype=np.int64)] + [c[0] for c in self.chunks])
        received = np.concatenate([np.array(self.received, dtype=np.int64)] + [c[1] for c in self.chunks])
        values = (np.vstack([np.array(self.values, dtype=float).reshape(len(self.values), width)]
                            + [c[2] for c in self.chunks]) if width else np.zeros((len(t), 0)))
        index = np.concatenate([np.array(self.index, dtype=int)] + [c[3] for c in self.chunks])
        order = np.argsort(t, kind="stable")
        extra = np.array(self.extra)[order] if self.extra else None
        return Stream(self.request, self.msgtype, (t[order] - origin_ns) * 1e-9, (received[order] - origin_ns) * 1e-9,
                      values[order], tuple(self.texts[i] for i in order) if self.texts else (), index[order],
                      self.frame, dict(self.skipped), extra)


def read_streams(path: str | Path, requests: tuple[Request, ...], joint_names: tuple[str, ...],
                 stamps: str = "header", thumbnail: Callable | None = None) -> tuple[Stream, ...]:
    """Read every requested stream of the bag at ``path`` in one pass.

    Args:
        path: A ROS 2 bag folder (sqlite3 or mcap) or a ROS 1 ``.bag`` file.
        requests: The streams, one per role and topic (``/tf`` once per child frame).
        joint_names: The chain's joints, for ``joints`` streams.
        stamps: ``"header"`` (the measuring device's clock) or ``"bag"`` (the receive time).
        thumbnail: ``msg -> (h, w) array`` for image streams.

    Raises:
        BagError: a missing, empty or corrupted bag; an unknown topic; a topic of the wrong type; a stream
            with no usable message; joints of the chain that no message names.
    """
    from rosbags.highlevel import AnyReader  # loaded only when a bag is read
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if not path.exists():
        raise BagError("no such bag (a ROS 2 bag folder or a ROS 1 .bag file).", path=path)
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as e:  # rosbags and its storage plugins (sqlite, mcap, lz4, zstd) raise many types
        raise _damaged(e, path, None) from e
    try:
        collectors = _collectors(reader, path, requests, joint_names, stamps, thumbnail)
        origin = reader.start_time
        fast = {c.topic for c in reader.connections if c.topic in collectors and reader.is2 and
                getattr(c.ext, "serialization_format", "cdr") == "cdr" and c.msgtype in cdr.DECODED}
        batches: dict[str, tuple[list[bytes], list[int]]] = {t: ([], []) for t in fast}
        messages = reader.messages(connections=[c for c in reader.connections if c.topic in collectors])
        topic = None  # the topic of the message in hand, for the message of a failure
        try:
            for connection, received_ns, raw in messages:
                topic = connection.topic
                batch = batches.get(topic)
                if batch is not None:  # decoded in one batch below
                    batch[0].append(raw)
                    batch[1].append(received_ns)
                else:
                    _add(reader.deserialize(raw, connection.msgtype), received_ns, collectors[topic], path)
                topic = None
        except BagError:
            raise
        except Exception as e:  # as above: a damaged file or message
            raise _damaged(e, path, topic or ", ".join(collectors)) from e
        for topic, (raws, received) in batches.items():
            _add_batch(reader, path, topic, raws, np.array(received, dtype=np.int64), collectors[topic])
    finally:
        reader.close()
    streams = tuple(c.stream(origin) for cs in collectors.values() for c in cs)
    for stream, collector in zip(streams, [c for cs in collectors.values() for c in cs]):
        _check_stream(stream, collector, path, joint_names)
    return streams


def _add(msg, received_ns: int, collectors: list["_Collector"], path: Path) -> None:
    """One deserialized message to every collector of its topic."""
    for collector in collectors:
        try:
            collector.add(msg, received_ns)
        except ImageMessageError as e:
            raise BagError(f"message {collector.count - 1}: {e}.", path=path, topic=collector.request.topic) from None


def _add_batch(reader, path: Path, topic: str, raws: list[bytes], received: np.ndarray,
               collectors: list["_Collector"]) -> None:
    """Decode one topic's messages with :mod:`.cdr` where they fit a known layout, with rosbags elsewhere."""
    msgtype = collectors[0].msgtype
    ok, stamp_ns, layouts, group = cdr.decode(msgtype, raws)
    for gid, lay in layouts.items():
        rows = np.flatnonzero(group == gid)
        numbers = cdr.values(raws, rows, lay)
        for collector in collectors:
            collector.add_batch(lay, stamp_ns[rows], received[rows], numbers, rows)
    for i in np.flatnonzero(~ok):
        try:
            msg = reader.deserialize(raws[i], msgtype)
        except Exception as e:  # as in read_streams
            raise _damaged(e, path, topic) from e
        for collector in collectors:
            collector.count = int(i)
            collector.add(msg, int(received[i]))
    for collector in collectors:
        collector.count = len(raws)


def _damaged(e: Exception, path: Path, topic: str | None) -> BagError:
    """The error for a bag that cannot be read: what rosbags said, and the topic being read."""
    said = str(e).strip().rstrip(".") or type(e).__name__
    where = f" while reading {'topics' if ', ' in topic else 'topic'} {topic}" if topic else ""
    return BagError(f"the bag cannot be read{where}: {said} ({type(e).__name__}).", path=path,
                    hint="A ROS 2 bag is a folder with metadata.yaml and its .db3 or .mcap files; a ROS 1 bag is one "
                         ".bag file. Is the file complete and undamaged?")


def _collectors(reader, path: Path, requests, joint_names, stamps, thumbnail) -> dict[str, list[_Collector]]:
    if reader.message_count == 0:
        raise BagError("the bag holds no message.", path=path)
    types = {c.topic: c.msgtype for c in reader.connections}
    out: dict[str, list[_Collector]] = {}
    for r in requests:
        if r.topic not in types:
            raise BagError("no such topic in the bag.", path=path, topic=r.topic,
                           hint=f"Topics: {', '.join(f'{t} ({m})' for t, m in sorted(types.items()))}.")
        msgtype = types[r.topic]
        if msgtype not in ROLES[r.role]:
            raise BagError(f"its messages are {msgtype}; --{r.role} reads {' or '.join(ROLES[r.role])}.",
                           path=path, topic=r.topic)
        if (msgtype == TF_TYPE) != (r.child is not None):
            hint = (f"Name the child frame: --{r.role} {r.topic}:CHILD_FRAME..." if r.child is None else
                    "A child frame is given only for tf2_msgs/TFMessage topics such as /tf.")
            raise BagError("a child frame is needed for a tf topic, and only for one." , path=path, topic=r.topic,
                           hint=hint)
        out.setdefault(r.topic, []).append(_Collector(r, msgtype, joint_names, stamps, thumbnail))
    return out


def _check_stream(stream: Stream, collector: _Collector, path: Path, joint_names: tuple[str, ...]) -> None:
    r = stream.request
    if r.role == "joints" and len(stream.t) == 0:
        missing = [j for j in joint_names if j not in collector.names_seen]
        if collector.count == 0:
            raise BagError("the topic holds no message.", path=path, topic=r.topic)
        raise BagError(f"no message names every joint of the chain: missing {', '.join(missing)}.", path=path,
                       topic=r.topic, hint=f"The messages name {', '.join(sorted(collector.names_seen))}; the chain's "
                                           f"joints are {', '.join(joint_names)}.")
    if len(stream.t) == 0:
        what = f"no transform with child frame '{r.child}'" if r.child else "no message"
        raise BagError(f"the topic holds {what}.", path=path, topic=r.topic)
    if not np.all(np.isfinite(stream.values)):
        raise BagError("a message holds a value that is not finite.", path=path, topic=r.name)


def read_messages(path: str | Path, topic: str, numbers: set[int]) -> dict[int, object]:
    """The messages of ``topic`` with the given message numbers (0-based, in bag order), deserialized.

    Raises:
        BagError: the bag cannot be read.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = {}
    try:
        with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            connections = [c for c in reader.connections if c.topic == topic]
            for number, (connection, _, raw) in enumerate(reader.messages(connections=connections)):
                if number in numbers:
                    out[number] = reader.deserialize(raw, connection.msgtype)
    except Exception as e:  # as in read_streams
        raise _damaged(e, Path(path), topic) from e
    return out
