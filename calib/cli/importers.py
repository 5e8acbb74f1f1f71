"""The `calib import` commands: other tools' data layouts as calib measurement files."""

from __future__ import annotations

from pathlib import Path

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
    force: bool = FORCE_OPT,
) -> None:
    """Convert MUKCa's two-socket data (platonics-delft/kinematics_calibration) to a sockets file."""
    from calib.files import atomic_write
    from calib.measurements.mukca import read_mukca

    data = read_mukca(folder, tuple(j.strip() for j in joints.split(",") if j.strip()))
    comments = (f"imported by calib from MUKCa folder {folder}: {len(data)} poses, placements "
                f"{', '.join(data.placements)}", "joint values [rad]; placement and socket are labels")
    atomic_write(out, data.to_csv(comments), force=force, inputs=[folder])
    console.print(f"wrote {out} ({len(data)} poses, {len(data.placements)} placements)")
