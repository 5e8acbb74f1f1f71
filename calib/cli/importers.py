"""The `calib import` commands: other tools' data layouts as calib measurement files."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from calib.cli.common import FORCE_OPT, SETUP_OPT, URDF_OPT, app, console, guarded, resolve_rig_paths, say

import_app = typer.Typer(help="Convert another tool's data into a calib measurement file.", no_args_is_help=True)
app.add_typer(import_app, name="import")


@import_app.command("mukca")
@guarded
def mukca(
    folder: Path = typer.Argument(..., help="MUKCa data folder: one sub-folder per placement, each with "
                                            "hole_0.csv and hole_1.csv (joint angles [rad], no header)."),
    out: Path = typer.Option(..., "--out", help="Sockets measurement CSV to write (<joints>,placement,socket)."),
    joints: str = typer.Option(",".join(f"panda_joint{i}" for i in range(1, 8)), "--joints",
                               help="Comma-separated joint names of the columns, as in the URDF."),
    placements: Optional[str] = typer.Option(None, "--placements", help="Comma-separated placements to keep "
                                                                        "(e.g. one held-out placement for --test)."),
    exclude: Optional[str] = typer.Option(None, "--exclude", help="Comma-separated placements to leave out (e.g. "
                                                                  "the held-out one, for the training file)."),
    force: bool = FORCE_OPT,
) -> None:
    """Convert MUKCa's two-socket data (platonics-delft/kinematics_calibration) to a sockets file.

    ``--placements`` / ``--exclude`` write one part of it: a training file and a held-out file for
    ``calib run --measurements TRAIN --test TEST``.
    """
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    from calib.errors import InputError
    from calib.files import atomic_write, check_writable
    from calib.measurements.mukca import mukca_files, read_mukca

    inputs = [path for holes in mukca_files(folder).values() for path in holes.values()]
    check_writable(out, force=force, inputs=inputs)
    data = read_mukca(folder, _labels(joints))
    for key, labels in (("--placements", _labels(placements)), ("--exclude", _labels(exclude))):
        unknown = [label for label in labels if label not in data.placements]
        if unknown:
            raise InputError(f"no placement {', '.join(repr(u) for u in unknown)} in {folder}.", key=key,
                             hint=f"Placements: {', '.join(data.placements)}.")
    if placements is not None:
        data = data.of_placements(_labels(placements))
    if exclude is not None:
        data = data.of_placements([p for p in data.placements if p not in _labels(exclude)])
    if len(data) == 0:
        raise InputError("no pose is left after --placements and --exclude.", key="--exclude")
    comments = (f"imported by calib from MUKCa folder {folder}: {len(data)} poses, placements "
                f"{', '.join(data.placements)}", "joint values [rad]; placement and socket are labels")
    atomic_write(out, data.to_csv(comments), force=force, inputs=inputs)
    n = len(data.placements)
    console.print(f"wrote {out} ({len(data)} poses, {n} placement{'s' * (n != 1)}: {', '.join(data.placements)})")


def _labels(text: str | None) -> tuple[str, ...]:
    """The comma-separated labels of an option, stripped; () for None."""
    return () if text is None else tuple(t.strip() for t in text.split(",") if t.strip())


@import_app.command("figaroh")
@guarded
def figaroh(
    file: Path = typer.Argument(..., help="FIGAROH CSV: a mocap-point file (x1,y1,z1,... then the joints) or a "
                                          "table-contact file (5 leading fields, then the joints)."),
    out: Path = typer.Option(..., "--out", help="calib measurement CSV to write (points or flush layout)."),
    urdf: Optional[Path] = typer.Option(None, "--urdf", help="The robot's URDF: its joint names pick the joint "
                                                             "columns. Default: the columns named *_joint."),
    markers: Optional[str] = typer.Option(None, "--markers", help="Mocap: comma-separated names of the first "
                                                                  "markers, in file order; the others are left "
                                                                  "out. Default: all, m1, m2, ..."),
    force: bool = FORCE_OPT,
) -> None:
    """Convert a FIGAROH calibration file (thanhndv212/figaroh-examples) and print a starter setup."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    from calib.files import atomic_write
    from calib.measurements.figaroh import read_figaroh, starter_setup
    from calib.model.urdf import load_robot

    joints = frozenset(load_robot(urdf).joints) if urdf is not None else None
    table = read_figaroh(file, joints, _labels(markers) or None)
    what = (f"markers {', '.join(table.markers)}" if table.layout == "points"
            else f"planes {', '.join(dict.fromkeys(table.plane.tolist()))}")
    comments = (f"imported by calib from FIGAROH file {file.name}: {len(table.q)} poses, {what}",
                "joint values [rad or m]" + ("; marker positions [m] in the tracker frame" if table.layout == "points"
                                             else "; plane is a label"))
    atomic_write(out, table.to_csv(comments), force=force, inputs=[file])
    skipped = f"; columns left out: {', '.join(table.skipped)}" if table.skipped else ""
    say(f"wrote {out} ({table.layout} layout: {len(table.q)} poses, {len(table.joint_names)} joints, "
        f"{what}{skipped})")
    say(f"starter setup (kind = \"{table.layout}\"; fill in the links):\n\n{starter_setup(table)}")


@import_app.command("rosbag")
@guarded
def rosbag(
    bag: Path = typer.Argument(..., help="ROS 2 bag folder (sqlite3 or mcap) or ROS 1 .bag file."),
    joints: str = typer.Option(..., "--joints", help="The sensor_msgs/JointState topic, e.g. /joint_states."),
    out: Optional[Path] = typer.Option(None, "--out", help="Measurement CSV to write, of the setup's kind."),
    points: list[str] = typer.Option([], "--points", help="TOPIC:MARKER (PointStamped, PoseStamped, "
                                     "TransformStamped) or /tf:CHILD_FRAME:MARKER; repeat per marker."),
    poses: Optional[str] = typer.Option(None, "--poses", help="TOPIC (PoseStamped, TransformStamped) or "
                                        "/tf:CHILD_FRAME: the measured frame's pose (kind poses)."),
    labels: list[str] = typer.Option([], "--labels", help="TOPIC:COLUMN: a std_msgs/String topic as a label column "
                                     "(socket, placement, plane); each posture takes the last label before it."),
    images: Optional[str] = typer.Option(None, "--images", help="A sensor_msgs/Image or CompressedImage topic: "
                                         "one image per posture."),
    images_out: Optional[Path] = typer.Option(None, "--images-out", help="Folder to create for the images and "
                                              "their poses.csv (for `calib spots`)."),
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    still_speed: float = typer.Option(0.005, "--still-speed", help="Largest speed of a still sample: joint rates "
                                      "and rotations [rad/s], positions [m/s]."),
    still_time: float = typer.Option(1.0, "--still-time", help="Shortest posture kept, after trimming [s]."),
    trim: float = typer.Option(0.25, "--trim", help="Cut from each end of a still window [s]."),
    still_window: float = typer.Option(0.2, "--still-window", help="Span of the difference that measures "
                                       "the speed [s]."),
    still_image: float = typer.Option(0.05, "--still-image", help="Image still threshold: largest change of a "
                                      "64-px-wide grey thumbnail cell [1/s, grey fraction]."),
    clock_offset: Optional[float] = typer.Option(None, "--clock-offset", help="Known offset of the measuring "
                                                 "streams' clock minus the joints' [s]; default: estimated."),
    stamps: str = typer.Option("header", "--stamps", help="header: the messages' header.stamp (each device's "
                               "clock); bag: the bag's receive times."),
    report: Optional[Path] = typer.Option(None, "--report", help="Write the full report (one line per posture)."),
    force: bool = FORCE_OPT,
) -> None:
    """Find the static postures of a ROS bag and write them as a measurement file of the setup's kind.

    The setup (--urdf/--setup) names the chain's joints and the kind, whose reader checks the rows
    before anything is written. Still windows are found in each stream on its own; the clock offset
    of each measuring stream is estimated from their pattern and printed; one row per posture (the
    means; spreads in the report and in a comment above each row). See docs/measurements.md.
    """
    from calib.errors import InputError
    from calib.files import atomic_write_all, check_writable
    from calib.measurements.rosbag import ImportSpec, StillOptions, import_bag
    from calib.measurements.rosbag.report import report_text, summary_lines
    from calib.model.rig import load_rig

    if out is None and images is None:
        raise InputError("give --out FILE (or --images TOPIC with --images-out DIR).", key="--out")
    if (images is None) != (images_out is None):
        raise InputError("--images and --images-out go together.", key="--images-out" if images else "--images")
    if stamps not in ("header", "bag"):
        raise InputError(f"--stamps is 'header' or 'bag', not '{stamps}'.", key="--stamps")
    outputs = [p for p in (out, report) if p is not None]
    for path in outputs:
        check_writable(path, force=force, inputs=[bag])
    if images_out is not None and images_out.exists():
        raise InputError("the images folder exists.", path=images_out, key="--images-out",
                         hint="Give a new folder; it is created with the images and poses.csv.")
    spec = ImportSpec(joints, tuple(_point_spec(p) for p in points), _pose_spec(poses),
                      tuple(_label_spec(x) for x in labels), images, StillOptions(still_speed, still_time, trim,
                                                                                  still_window),
                      still_image, clock_offset, stamps)
    rig = load_rig(*resolve_rig_paths(urdf, setup))
    result = import_bag(bag, rig, spec)
    say("\n".join(summary_lines(result)))
    files = {}
    if out is not None and result.csv is not None:
        files[out] = result.csv
    if report is not None:
        files[report] = report_text(result)
    if images_out is not None:
        _write_folder(images_out, result.images, result.poses_csv)
    try:
        atomic_write_all(files, force=force, inputs=[bag])
    except BaseException:
        if images_out is not None:  # all outputs or none
            import shutil

            shutil.rmtree(images_out, ignore_errors=True)
        raise
    for path in files:
        console.print(f"wrote {path}")
    if images_out is not None:
        console.print(f"wrote {images_out}/ ({len(result.images)} images and poses.csv)")


def _write_folder(folder: Path, images: dict[str, bytes], poses_csv: str) -> None:
    """Create ``folder`` with the images and ``poses.csv``, or nothing (a temporary folder renamed in place)."""
    import os
    import shutil
    import tempfile

    from calib.files import OutputError

    if not folder.parent.is_dir():
        raise OutputError("the folder that should hold the images folder does not exist.", path=folder.parent)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        for name, data in images.items():
            (tmp / name).write_bytes(data)
        (tmp / "poses.csv").write_text(poses_csv, encoding="utf-8")
        os.rename(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _split(text: str, key: str, parts: tuple[int, ...], form: str) -> list[str]:
    cells = text.split(":")
    if len(cells) not in parts or not all(c.strip() for c in cells):
        from calib.errors import InputError

        raise InputError(f"'{text}' is not {form}.", key=key)
    return [c.strip() for c in cells]


def _point_spec(text: str) -> tuple[str, str | None, str]:
    cells = _split(text, "--points", (2, 3), "TOPIC:MARKER or TOPIC:CHILD_FRAME:MARKER")
    return (cells[0], None, cells[1]) if len(cells) == 2 else (cells[0], cells[1], cells[2])


def _pose_spec(text: str | None) -> tuple[str, str | None] | None:
    if text is None:
        return None
    cells = _split(text, "--poses", (1, 2), "TOPIC or TOPIC:CHILD_FRAME")
    return (cells[0], cells[1] if len(cells) == 2 else None)


def _label_spec(text: str) -> tuple[str, str]:
    cells = _split(text, "--labels", (2,), "TOPIC:COLUMN")
    return cells[0], cells[1]
