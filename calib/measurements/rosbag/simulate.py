"""Synthetic ROS 2 bags with known static postures, written with ``rosbags`` itself (tests, studies, benchmarks).

The robot holds each posture for ``hold`` seconds and moves to the next in ``move`` seconds along a
minimum-jerk profile (zero speed and acceleration at both ends). The joints are published on the
robot's clock; the measuring device samples the true tool pose at its own rate and stamps it on its
own clock, ``clock_offset`` seconds ahead; the bag receives every message ``latency`` seconds after
the true time. Noise is Gaussian, from the one generator given.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

EPOCH_NS = 1_700_000_000_000_000_000
"""The true time 0 of a synthetic bag [ns since 1970]."""


@dataclass(frozen=True)
class BagScenario:
    """How a synthetic bag is recorded.

    Attributes:
        joint_rate: JointState rate [Hz].
        marker_rate: Measuring device rate [Hz].
        move: Duration of each move [s].
        hold: Duration of each hold [s].
        marker_noise: Position noise per coordinate [m].
        joint_noise: Joint noise [rad].
        clock_offset: The device's clock minus the robot's [s].
        latency: Receive time minus true time [s].
        message: ``"point"``, ``"pose"``, ``"transform"`` or ``"tf"``: the measuring topic's message type.
        storage: ``"sqlite3"`` or ``"mcap"`` (a ROS 2 bag folder), or ``"ros1"`` (a ROS 1 ``.bag`` file).
        extra_joints: Joints outside the chain that the JointState messages also carry (before the chain's).
        reverse_joints: Publish the joints in reverse order (they are matched by name).
        image_rate: Rate of a camera topic ``/camera/image_raw`` [Hz], 0 for none.
        holds: Per-posture hold durations [s] overriding ``hold`` (a short hold, for tests).
        moving_marker: Postures during whose hold the marker sways (5 mm at 1 Hz: a loose mount).
    """

    joint_rate: float = 100.0
    marker_rate: float = 120.0
    move: float = 2.0
    hold: float = 3.0
    marker_noise: float = 1e-4
    joint_noise: float = 1e-5
    clock_offset: float = 0.7
    latency: float = 0.002
    message: str = "point"
    storage: str = "sqlite3"
    extra_joints: tuple[str, ...] = ("gripper_finger_joint",)
    reverse_joints: bool = True
    image_rate: float = 0.0
    holds: tuple[float, ...] = ()
    moving_marker: tuple[int, ...] = ()

    def hold_durations(self, n: int) -> np.ndarray:
        """(n,) the hold of every posture [s]."""
        return np.asarray(self.holds, dtype=float) if self.holds else np.full(n, self.hold)


TOPICS = {"point": ("/tracker/point", "geometry_msgs/msg/PointStamped"),
          "pose": ("/tracker/pose", "geometry_msgs/msg/PoseStamped"),
          "transform": ("/tracker/transform", "geometry_msgs/msg/TransformStamped"),
          "tf": ("/tf", "tf2_msgs/msg/TFMessage")}
"""The measuring topic of each message kind."""
TF_CHILD = "marker_1"
"""The ``child_frame_id`` of the marker's transforms on ``/tf``."""
IMAGES_TOPIC = "/camera/image_raw"


def hold_spans(holds: np.ndarray, move: float) -> np.ndarray:
    """(n, 2) the true start and end of every hold [s], for the hold durations ``holds`` (n,) [s]."""
    start = np.r_[0.0, np.cumsum(holds[:-1] + move)]
    return np.column_stack([start, start + holds])


def trajectory(q_postures: np.ndarray, t: np.ndarray, move: float, holds: np.ndarray) -> np.ndarray:
    """(m, n_joints) the joint values at true times ``t`` (m,) [s]: holds (n,) [s] joined by minimum-jerk moves."""
    spans = hold_spans(holds, move)
    k = np.clip(np.searchsorted(spans[:, 0], t, side="right") - 1, 0, len(q_postures) - 1)
    s = np.clip((t - spans[k, 1]) / move, 0.0, 1.0)
    s[k == len(q_postures) - 1] = 0.0
    blend = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    nxt = np.minimum(k + 1, len(q_postures) - 1)
    return q_postures[k] + blend[:, None] * (q_postures[nxt] - q_postures[k])


def write_bag(path: str | Path, joint_names: tuple[str, ...], q_postures: np.ndarray,
              measure: Callable[[np.ndarray], np.ndarray], scenario: BagScenario, rng: np.random.Generator,
              labels: dict[str, tuple[str, ...]] | None = None,
              image: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
    """Write a bag of the postures ``q_postures`` (n, n_joints).

    Args:
        path: The bag folder to create (must not exist).
        joint_names: The chain's joints, in the order of ``q_postures``.
        q_postures: (n, n_joints) the held postures [rad or m].
        measure: ``q (m, n_joints) -> (m, 7)`` the measured frame's pose (x, y, z, qx, qy, qz, qw) in the
            measuring frame, noise-free [m].
        scenario: How it is recorded.
        rng: The only source of randomness.
        labels: Topic -> one ``std_msgs/String`` label per posture, published during the move into it.
        image: ``q (n_joints,) -> (h, w) uint8`` the camera's view, for ``scenario.image_rate > 0``.
    """
    from rosbags.rosbag1 import Writer as Writer1  # loaded only to write bags
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ros1 = scenario.storage == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    serialize = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    sc = scenario
    holds = sc.hold_durations(len(q_postures))
    spans = hold_spans(holds, sc.move)
    duration = spans[-1, 1]
    t_joints = np.arange(0.0, duration, 1.0 / sc.joint_rate)
    t_marker = np.arange(0.0, duration, 1.0 / sc.marker_rate)
    q = trajectory(q_postures, t_joints, sc.move, holds) + rng.normal(0, sc.joint_noise, (len(t_joints),
                                                                                           len(joint_names)))
    poses = measure(trajectory(q_postures, t_marker, sc.move, holds))
    poses[:, :3] += rng.normal(0, sc.marker_noise, (len(t_marker), 3))
    for k in sc.moving_marker:
        sway = (t_marker >= spans[k, 0]) & (t_marker <= spans[k, 1])
        poses[sway, 0] += 0.005 * np.sin(2 * np.pi * (t_marker[sway] - spans[k, 0]))
    names = list(sc.extra_joints) + list(joint_names[::-1] if sc.reverse_joints else joint_names)
    order = [joint_names.index(n) for n in names if n in joint_names]
    events = [(t, 0, i) for i, t in enumerate(t_joints)] + [(t, 1, i) for i, t in enumerate(t_marker)]
    labels = labels or {}
    events += [(max(0.0, s - 0.5 * sc.move), 2, (topic, k)) for topic in labels for k, (s, _) in enumerate(spans)]
    t_images = np.arange(0.0, duration, 1.0 / sc.image_rate) if sc.image_rate else np.zeros(0)
    q_images = trajectory(q_postures, t_images, sc.move, holds) if len(t_images) else None
    events += [(t, 3, i) for i, t in enumerate(t_images)]
    events.sort(key=lambda e: (e[0], e[1]))
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]

    def header(t: float, frame: str):
        ns = EPOCH_NS + int(round(t * 1e9))
        stamp = Time(ns // 1_000_000_000, ns % 1_000_000_000)
        return Header(0, stamp, frame) if ros1 else Header(stamp, frame)

    topic, msgtype = TOPICS[sc.message]
    plugin = StoragePlugin.MCAP if sc.storage == "mcap" else StoragePlugin.SQLITE3
    with (Writer1(Path(path)) if ros1 else Writer(Path(path), version=9, storage_plugin=plugin)) as w:
        c_joints = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        c_marker = w.add_connection(topic, msgtype, typestore=ts)
        c_labels = {topic: w.add_connection(topic, "std_msgs/msg/String", typestore=ts) for topic in labels}
        c_image = w.add_connection(IMAGES_TOPIC, "sensor_msgs/msg/Image", typestore=ts) if sc.image_rate else None
        extra = np.zeros(len(sc.extra_joints))
        empty = np.zeros(0)
        for t, which, i in events:
            received = EPOCH_NS + int(round((t + sc.latency) * 1e9))
            if which == 0:
                msg = T["sensor_msgs/msg/JointState"](header(t, ""), names, np.r_[extra, q[i, order]], empty, empty)
                w.write(c_joints, received, serialize(msg, "sensor_msgs/msg/JointState"))
            elif which == 1:
                msg = _measured(T, header(t + sc.clock_offset, "tracker"), sc.message, poses[i])
                w.write(c_marker, received, serialize(msg, msgtype))
            elif which == 2:
                msg = T["std_msgs/msg/String"](labels[i[0]][i[1]])
                w.write(c_labels[i[0]], received, serialize(msg, "std_msgs/msg/String"))
            else:
                pixels = image(q_images[i])
                msg = T["sensor_msgs/msg/Image"](header(t, "camera"), pixels.shape[0], pixels.shape[1], "mono8", 0,
                                                 pixels.shape[1], pixels.ravel())
                w.write(c_image, received, serialize(msg, "sensor_msgs/msg/Image"))


def _measured(T, header, message: str, pose: np.ndarray):
    """The measuring device's message for one pose (x, y, z, qx, qy, qz, qw)."""
    p = T["geometry_msgs/msg/Point"](*pose[:3])
    o = T["geometry_msgs/msg/Quaternion"](*pose[3:])
    if message == "point":
        return T["geometry_msgs/msg/PointStamped"](header, p)
    if message == "pose":
        return T["geometry_msgs/msg/PoseStamped"](header, T["geometry_msgs/msg/Pose"](p, o))
    tf = T["geometry_msgs/msg/TransformStamped"](header, TF_CHILD, T["geometry_msgs/msg/Transform"](
        T["geometry_msgs/msg/Vector3"](*pose[:3]), o))
    if message == "transform":
        return tf
    other = T["geometry_msgs/msg/TransformStamped"](header, "other_marker", tf.transform)
    return T["tf2_msgs/msg/TFMessage"]([other, tf])


def tool_measure(rig, dk: np.ndarray, root_M_tracker: np.ndarray, link_M_marker: np.ndarray
                 ) -> Callable[[np.ndarray], np.ndarray]:
    """``q (m, n_joints) -> (m, 7)``: the pose of a frame fixed to the rig's tool link, seen by a tracker.

    Args:
        rig: The rig (its setup's link carries the marker).
        dk: (p,) the actual robot's errors [m, rad].
        root_M_tracker: (4, 4) the tracker's frame in the root frame.
        link_M_marker: (4, 4) the marker frame in the tool link.
    """
    import pinocchio as pin

    tracker_M_root = np.linalg.inv(root_M_tracker)

    def measure(q: np.ndarray) -> np.ndarray:
        M = tracker_M_root @ rig.model.tool_placements(q, dk)[:, 0] @ link_M_marker
        quats = np.array([pin.Quaternion(R).coeffs() for R in M[:, :3, :3]])  # x, y, z, w
        return np.column_stack([M[:, :3, 3], quats])

    return measure
