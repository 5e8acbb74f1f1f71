"""The `calib init` command: a starter setup for any URDF (a thin layer over calib.measurements.starter)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from calib.cli.common import FORCE_OPT, SEED_OPT, app, console, guarded


@app.command()
@guarded
def init(
    urdf: Path = typer.Option(..., "--urdf", help="Robot URDF."),
    mount: str = typer.Option(..., "--mount", help="URDF link the laser module is fixed to (e.g. the flange)."),
    axis: Optional[str] = typer.Option(None, "--axis", help="Approach axis of the mount link: x, -x, y, -y, z or -z. "
                                                            "Default: detected from the links beyond the mount (a "
                                                            "tool frame, a gripper), else from the last joint's axis."),
    out: Optional[Path] = typer.Option(None, "--out", help="Setup TOML to write. Default: <urdf stem>.toml in the "
                                                            "current folder."),
    standoff: float = typer.Option(0.25, "--standoff", min=0.01, help="Screen distance beyond the sampled "
                                                                       "workspace [m]."),
    base: Optional[str] = typer.Option(None, "--base", help="Link the chain starts from ([chain] base). Default: "
                                                            "the URDF root."),
    seed: int = SEED_OPT,
    force: bool = FORCE_OPT,
) -> None:
    """Write a starter setup: the default three-beam module on MOUNT, a screen the beams reach, preset auto."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    from calib.analysis.auto_selection import select_base
    from calib.files import atomic_write, check_writable
    from calib.measurements.starter import StarterOptions, starter_setup
    from calib.model.urdf import load_robot

    out = Path(f"{urdf.stem}.toml") if out is None else out
    options = StarterOptions(axis=axis, standoff=standoff, seed=seed, base=base)
    check_writable(out, force=force, inputs=[urdf])
    robot = load_robot(urdf)
    starter = starter_setup(robot, mount, options, path=out)
    selection = select_base(starter.rig)
    sc = starter.setup.screen
    lines = [f"module on {mount}, beams along its {starter.axis} axis ({starter.axis_how})",
             f"screen at {[round(float(v), 3) for v in sc.xyz]} m, rpy {[round(float(v), 3) for v in sc.rpy]} rad, "
             f"area {sc.size[0]:.2f} m x {sc.size[1]:.2f} m",
             f"measurable: {starter.measurable_fraction:.1%} of uniformly drawn poses; {starter.coverage:.0%} of the "
             "poses whose beams face the screen land inside its area",
             f"identifiable: {len(selection.base)} of {selection.n_full} parameters (preset auto; "
             f"{len(selection.dropped)} redundant)"]
    atomic_write(out, starter.text, force=force, inputs=[urdf])
    console.print("\n".join(lines + [f"wrote {out}"]), markup=False, highlight=False, soft_wrap=True)
