"""The `calib import` commands: other tools' data layouts as calib measurement files."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from calib.cli.common import FORCE_OPT, app, console, guarded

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
    from calib.files import atomic_write
    from calib.measurements.mukca import read_mukca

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
    atomic_write(out, data.to_csv(comments), force=force, inputs=[folder])
    console.print(f"wrote {out} ({len(data)} poses, {len(data.placements)} placements: {', '.join(data.placements)})")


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
    console.print(f"wrote {out} ({table.layout} layout: {len(table.q)} poses, {len(table.joint_names)} joints, "
                  f"{what}{skipped})", markup=False, highlight=False, soft_wrap=True)
    console.print(f"starter setup (kind = \"{table.layout}\"; fill in the links):\n\n{starter_setup(table)}",
                  markup=False, highlight=False, soft_wrap=True)
