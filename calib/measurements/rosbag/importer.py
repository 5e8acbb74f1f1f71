"""A ROS bag to a measurement file of the setup's kind: what to read, and what was found.

The rig (URDF + setup) says which joints make the chain and which file the setup's kind reads;
the topics say where each column comes from:

* ``points``: ``(topic, child, marker)``: columns ``<marker>_x, _y, _z`` [m] (the ``points`` kind);
* ``poses``: a topic: columns ``x, y, z, qx, qy, qz, qw`` (the ``poses`` kind);
* ``labels``: ``(topic, column)``: a label column from ``std_msgs/String`` (``socket``, ``placement``, ``plane``);
* ``images``: a camera topic: the image of each posture and a ``poses.csv`` for ``calib spots``.

The rows are checked by the kind's own reader before anything is written, so the file written is a
valid measurement file of the setup's kind.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.errors import InputError
from calib.measurements.rosbag.bag import BagError, Request, Stream, read_messages, read_streams
from calib.measurements.rosbag.clock import AmbiguousOffset
from calib.measurements.rosbag.images import image_file, thumbnail
from calib.measurements.rosbag.postures import IMAGE_SPEED, Pairing, pair
from calib.measurements.rosbag.still import StillOptions
from calib.measurements.table_file import table_csv
from calib.model.rig import Rig

POSE_COLUMNS = ("x", "y", "z", "qx", "qy", "qz", "qw")


@dataclass(frozen=True)
class ImportSpec:
    """What to read from a bag.

    Attributes:
        joints: The ``sensor_msgs/JointState`` topic.
        points: ``(topic, child frame or None, marker)`` per marker.
        poses: ``(topic, child frame or None)``, or None.
        labels: ``(topic, column)`` per label column.
        images: The camera topic, or None.
        still: The still-window thresholds.
        image_speed: The images' still threshold [1/s].
        clock_offset: A known offset of every measuring stream's clock against the joints' [s], or None to estimate.
        stamps: ``"header"`` or ``"bag"`` (:func:`~calib.measurements.rosbag.bag.read_streams`).
    """

    joints: str
    points: tuple[tuple[str, str | None, str], ...] = ()
    poses: tuple[str, str | None] | None = None
    labels: tuple[tuple[str, str], ...] = ()
    images: str | None = None
    still: StillOptions = field(default_factory=StillOptions)
    image_speed: float = IMAGE_SPEED
    clock_offset: float | None = None
    stamps: str = "header"

    def requests(self) -> tuple[Request, ...]:
        out = [Request(self.joints, "joints")]
        out += [Request(topic, "points", child) for topic, child, _ in self.points]
        if self.poses is not None:
            out.append(Request(self.poses[0], "poses", self.poses[1]))
        out += [Request(topic, "labels") for topic, _ in self.labels]
        if self.images is not None:
            out.append(Request(self.images, "images"))
        return tuple(out)


@dataclass(frozen=True)
class BagImport:
    """The postures of a bag, as the files to write.

    Attributes:
        bag: The bag.
        pairing: Postures, dropped windows, clock offsets.
        streams: Every stream read.
        csv: The measurement file's text, or None when only images were asked for.
        images: Image file name -> bytes (empty without images).
        poses_csv: The image folder's ``poses.csv`` text, or None.
    """

    bag: Path
    pairing: Pairing
    streams: tuple[Stream, ...]
    csv: str | None
    images: dict[str, bytes]
    poses_csv: str | None


def import_bag(path: str | Path, rig: Rig, spec: ImportSpec) -> BagImport:
    """Find the static postures of a bag and turn them into the setup kind's measurement file.

    Raises:
        BagError: see :func:`~calib.measurements.rosbag.bag.read_streams`; also no posture found, a clock
            offset the still windows cannot tell, rows that the kind's reader refuses.
    """
    path = Path(path)
    _check_spec(spec)
    streams = read_streams(path, spec.requests(), rig.joint_names, spec.stamps,
                           thumbnail if spec.images is not None else None)
    by_role = {role: [s for s in streams if s.request.role == role] for role in ("joints", "points", "poses",
                                                                                 "labels", "images")}
    joints = by_role["joints"][0]
    measured = tuple(by_role["points"] + by_role["poses"])
    images = by_role["images"][0] if by_role["images"] else None
    offsets = {} if spec.clock_offset is None else {s.request.name: spec.clock_offset
                                                    for s in measured + ((images,) if images else ())}
    try:
        pairing = pair(joints, measured, spec.still, offsets, tuple(by_role["labels"]), images, spec.image_speed)
    except AmbiguousOffset as e:
        raise _offset_error(e, path, joints.request.name) from None
    if not pairing.postures:
        raise BagError(f"no static posture found: {_why_none(pairing)}", path=path, topic=spec.joints,
                       hint="The robot must hold each posture at least --still-time after trimming, every "
                            "measuring stream too; check --still-speed, --still-time and --clock-offset.")
    csv = _measurement_csv(path, rig, spec, pairing) if (spec.points or spec.poses or spec.labels) else None
    files, poses_csv = _image_files(path, rig, spec, pairing) if images is not None else ({}, None)
    return BagImport(path, pairing, streams, csv, files, poses_csv)


def _check_spec(spec: ImportSpec) -> None:
    if not (spec.points or spec.poses or spec.labels or spec.images):
        raise InputError("nothing to import besides the joints.", key="--points",
                         hint="Give --points TOPIC:MARKER, --poses TOPIC, --labels TOPIC:COLUMN or --images TOPIC.")
    markers = [m for _, _, m in spec.points]
    twice = sorted({m for m in markers if markers.count(m) > 1})
    if twice:
        raise InputError(f"marker {', '.join(twice)} is named twice.", key="--points")
    opts = spec.still
    for key, value in (("--still-speed", opts.speed), ("--still-time", opts.time), ("--still-window", opts.window),
                       ("--trim", opts.trim), ("--still-image", spec.image_speed)):
        if not (np.isfinite(value) and (value > 0 or (key == "--trim" and value == 0))):
            raise InputError(f"{key} must be a positive number, not {value}.", key=key)


def _offset_error(e: AmbiguousOffset, path: Path, joints: str) -> BagError:
    stream = getattr(e, "stream", "?")
    if e.rival is not None:
        why = (f"offsets of {e.seconds:+.3f} s and {e.rival:+.3f} s pair as many still windows "
               f"({e.agreeing}): the pairing would be a guess")
    else:
        why = (f"they differ by about {e.seconds:+.3f} s, more than half the spacing between postures "
               f"({e.limit:.3f} s): an offset of one posture more or less would pair the windows as well")
    return BagError(f"the clocks of {joints} and {stream} cannot be matched from the still windows: {why}.",
                    path=path, topic=stream, hint="If the offset is known, give it with --clock-offset SECONDS "
                                                  f"(the clock of {stream} minus that of {joints}).")


def _why_none(pairing: Pairing) -> str:
    reasons = {}
    for d in pairing.dropped:
        reasons[f"{d.stream}: {d.reason}"] = reasons.get(f"{d.stream}: {d.reason}", 0) + 1
    found = ", ".join(f"{n} still window{'s' if n != 1 else ''} in {name}" for name, n in pairing.windows.items())
    dropped = "; ".join(f"{n} x {r}" for r, n in reasons.items())
    return f"{found}" + (f"; dropped: {dropped}" if dropped else "") + "."


def _measurement_csv(path: Path, rig: Rig, spec: ImportSpec, pairing: Pairing) -> str:
    """The measurement file text, checked by the setup kind's reader."""
    from calib.errors import MeasurementFileError
    from calib.measurements.kinds import read_data

    ps = pairing.postures
    numeric: dict[str, np.ndarray] = {}
    for topic, child, marker in spec.points:
        name = Request(topic, "points", child).name
        for i, axis in enumerate("xyz"):
            numeric[f"{marker}_{axis}"] = np.array([p.values[name][i] for p in ps])
    if spec.poses is not None:
        name = Request(spec.poses[0], "poses", spec.poses[1]).name
        numeric.update({c: np.array([p.values[name][i] for p in ps]) for i, c in enumerate(POSE_COLUMNS)})
    labels = {column: np.array([p.labels[topic] for p in ps]) for topic, column in spec.labels}
    q = np.array([p.q for p in ps])
    body = table_csv(rig.joint_names, q, numeric, labels).splitlines()
    lines = [f"# imported by calib from ROS bag {path}: {len(ps)} static postures",
             f"# joints [rad or m] from {spec.joints} (mean over each posture); positions [m] in the measuring frame",
             *(f"# clock of {n} = clock of {pairing.joints_topic} {o.seconds:+.4f} s "
               f"({'given' if o.given else 'estimated'})" for n, o in pairing.offsets.items()),
             body[0]]
    for p, row in zip(ps, body[1:]):
        lines += [f"# {posture_comment(p)}", row]
    text = "\n".join(lines) + "\n"
    with tempfile.TemporaryDirectory() as tmp:  # the kind's reader is the one judge of a valid file
        check = Path(tmp) / "imported.csv"
        check.write_text(text, encoding="utf-8")
        try:
            read_data(check, rig)
        except MeasurementFileError as e:
            raise BagError(f"the postures do not make a valid measurement file for the setup's kind "
                           f"'{rig.kind}': {e.message}", path=path,
                           hint=f"{e.hint or ''} The columns come from --points TOPIC:MARKER, --poses TOPIC and "
                                f"--labels TOPIC:COLUMN.".strip()) from None
    return text


def posture_comment(p) -> str:
    """One line on a posture: its time span, samples and spreads."""
    parts = [f"t {p.window.start:.3f}-{p.window.end:.3f} s", f"joint spread {np.max(p.q_spread):.2e} rad",
             *(f"{n} spread {s * 1e3:.4f} mm" for n, s in p.spreads.items()),
             "samples " + ", ".join(f"{n} {k}" for n, k in p.samples.items())]
    return "; ".join(parts)


def _image_files(path: Path, rig: Rig, spec: ImportSpec, pairing: Pairing) -> tuple[dict[str, bytes], str]:
    """Image file name -> bytes, and the ``poses.csv`` of the folder (header ``image,<joints>``)."""
    numbers = [p.image for p in pairing.postures]
    messages = read_messages(path, spec.images, set(numbers))
    files, rows = {}, []
    for k, (p, number) in enumerate(zip(pairing.postures, numbers), start=1):
        try:
            ext, data = image_file(messages[number])
        except ValueError as e:
            raise BagError(f"message {number}: {e}.", path=path, topic=spec.images) from None
        name = f"posture_{k:03d}{ext}"
        files[name] = data
        rows.append(",".join([name, *(repr(float(v)) for v in p.q)]))
    header = ",".join(("image", *rig.joint_names))
    comments = [f"# imported by calib from ROS bag {path}: {len(rows)} static postures, images from {spec.images}"]
    return files, "\n".join(comments + [header] + rows) + "\n"
