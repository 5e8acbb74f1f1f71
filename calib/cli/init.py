"""The `calib init` command: a starter setup for any URDF (a thin layer over calib.measurements.starter)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from calib.cli.common import FORCE_OPT, SEED_OPT, app, console, guarded, say
from calib.errors import InputError


@app.command()
@guarded
def init(
    ctx: typer.Context,
    urdf: Path = typer.Option(..., "--urdf", help="Robot URDF."),
    kind: str = typer.Option("spots", "--kind", help="Measurement kind: spots (the laser module and a screen), "
                                                    "points, poses, sockets, plane or flush."),
    mount: Optional[str] = typer.Option(None, "--mount", help="Laser spots: the URDF link the module is fixed to "
                                                              "(e.g. the flange)."),
    link: Optional[str] = typer.Option(None, "--link", help="The other kinds: the URDF link measured (the marker's, "
                                                            "the ball's, the touching point's, the tool's)."),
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
    """Write a starter setup: for laser spots the default three-beam module on --mount and a screen the beams reach;
    for the other kinds the measured --link with the kind's keys; preset auto."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    from calib.analysis.auto_selection import select_base
    from calib.files import atomic_write, check_writable
    from calib.measurements.kinds import kind_named, starter_text
    from calib.measurements.starter import StarterOptions, starter_setup
    from calib.model.urdf import load_robot

    from calib.cli.common import refuse

    out = Path(f"{urdf.stem}.toml") if out is None else out
    try:
        module = kind_named(kind)
    except InputError as e:  # the setup's wording (measurement.kind) for the flag that gave it
        raise InputError(e.message.replace("'measurement.kind'", "--kind"), key="--kind") from None
    if getattr(module, "STARTER", None) is not None:  # a kind measured at a link: its keys, the link checked
        refuse(ctx, {"mount": "--mount", "axis": "--axis", "standoff": "--standoff"},
               f"to measurement kind {kind} (options of the laser module's placement); give --link")
        if link is None:
            raise InputError(f"--link is needed with --kind {kind}: the URDF link it measures.", key="--link")
        _write_kind_starter(urdf, module, link, base, out, force)
        return
    refuse(ctx, {"link": "--link"}, "to laser spots; give --mount, the link the module is fixed to")
    if mount is None:
        raise InputError("--mount is needed with laser spots: the URDF link the laser module is fixed to.",
                         key="--mount")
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
    say("\n".join(lines + [f"wrote {out}"]))


def _write_kind_starter(urdf: Path, module, link: str, base: Optional[str], out: Path, force: bool) -> None:
    """The starter setup of a kind measured at ``link`` (:func:`calib.measurements.kinds.starter_text`), loaded
    before it is written (an unknown link or base exits 2 naming it), and what its poses can determine."""
    from calib.files import atomic_write, check_writable
    from calib.measurements.kinds import starter_text
    from calib.model.rig import load_rig
    from calib.model.urdf import load_robot

    import tempfile

    check_writable(out, force=force, inputs=[urdf])
    text = starter_text(module, load_robot(urdf).name, link, base)
    with tempfile.TemporaryDirectory() as folder:  # checked as the user's file will be read, before it is written
        trial = Path(folder) / out.name
        trial.write_text(text, encoding="utf-8")
        try:
            rig = load_rig(urdf, trial)
        except InputError as e:  # an unknown link or base: named as the flag that gave it
            key = "--base" if base is not None and f"'{base}'" in e.message and f"'{link}'" not in e.message else \
                "--link"
            raise InputError(e.message.replace(str(trial), str(out)), key=key, hint=e.hint) from None
    atomic_write(out, text, force=force, inputs=[urdf])
    console.print("\n".join([f"measurement kind {module.NAME} at {link}, chain from {rig.base} "
                              f"({len(rig.joints)} movable joints, {len(rig.parameters)} candidate errors; `calib "
                              "analyze` says which the poses determine)",
                              f"wrote {out}: edit its noise and instrument keys, then calib simulate / analyze / poses "
                              "(docs/measurements.md)"]), markup=False, highlight=False, soft_wrap=True)
