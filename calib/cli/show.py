"""The `calib show` command (registered on :data:`calib.cli.common.app`); a thin layer over calib.viz.show."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from calib.cli.common import (FORCE_OPT, SEED_OPT, SETUP_OPT, URDF_OPT, app, guarded, refuse,
                              resolve_rig_paths, say)
from calib.errors import InputError

@app.command()
@guarded
def show(
    ctx: typer.Context,
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    measurements: Optional[List[str]] = typer.Option(None, "--measurements", help="Measurement CSV to show (with "
                                                     "several measurement sets, NAME=FILE once per set). Default: "
                                                     "simulate --poses poses with the paper's errors and noise."),
    results: Optional[Path] = typer.Option(None, "--results", help="results.json of `calib run`: also show the "
                                           "calibrated model's spots (and draw the calibrated robot)."),
    calibrated_urdf: Optional[Path] = typer.Option(None, "--calibrated-urdf", help="A calibrated URDF, instead of "
                                                   "--results; its setup is the .toml beside it, else --setup."),
    poses: int = typer.Option(8, "--poses", min=1, help="Number of simulated poses (without --measurements)."),
    seed: int = SEED_OPT,
    error_scale: Optional[float] = typer.Option(None, "--error-scale", help="Draw error lines this many times the "
                                                "error. Default: the largest of 1, 2, 5, 10, ... that fits."),
    html: Optional[Path] = typer.Option(None, "--html", help="Write the scene as a standalone HTML file (no server "
                                        "needed) and exit; add --serve to also serve it live."),
    serve: bool = typer.Option(False, "--serve", help="With --html: also start the live viewer."),
    all_links: bool = typer.Option(False, "--all-links", help="Draw every link of the URDF. Default: the links "
                                   "that move with the calibrated chain and the base they stand on."),
    duration: Optional[float] = typer.Option(None, "--duration", min=0.0, help="Serve for this many seconds, then "
                                             "exit. Default: until Ctrl-C."),
    force: bool = FORCE_OPT,
) -> None:
    """Show the arm and its measurements (any kind) in a browser (meshcat on 127.0.0.1), or write them as HTML.

    Nothing opens a browser: open the printed URL. The poses are a meshcat
    animation: Open Controls > Animations > time, in seconds = pose index.
    """
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    import signal

    from calib.viz import show as viz
    from calib.files import atomic_write, check_writable
    from calib.analysis.auto_selection import load_calibration_rig

    if measurements is not None:
        refuse(ctx, {"poses": "--poses", "seed": "--seed"}, "with --measurements (they set up simulated poses)")
    if results is not None and calibrated_urdf is not None:
        raise InputError("give either --results or --calibrated-urdf, not both.", key="--results")
    if html is None:
        refuse(ctx, {"serve": "--serve"}, "without --html (the live viewer is the default)")
    elif not serve:
        refuse(ctx, {"duration": "--duration"}, "to --html alone (add --serve to serve for that long)")
    urdf, setup = resolve_rig_paths(urdf, setup)
    from calib.cli.sets import set_files, setup_set_names

    names = setup_set_names(urdf, setup)
    files = set_files(measurements, names, "--measurements", required=len(names) > 1 and bool(measurements))
    inputs = [p for p in (urdf, setup, *files.values(), results, calibrated_urdf, urdf.with_suffix(".toml"))
              if p is not None]  # the last: the setup beside the URDF, read when --setup is not given
    if html is not None:
        check_writable(html, force=force, inputs=inputs)
    options = viz.SceneOptions(error_scale=error_scale, all_links=all_links)
    scene = _scene(urdf, setup, files, results, calibrated_urdf, options, poses, seed)
    for line in viz.summary(scene):
        say(line)
    if html is not None:
        atomic_write(html, viz.scene_html(scene), force=force, inputs=inputs)
        say(f"wrote {html}")
        if not serve:
            return
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        with viz.show_scene(scene) as viewer:
            say(f"meshcat viewer (server pid {viewer.pid}): {viewer.url}")
            say("open it in a browser; " + (f"serving for {duration:g} s." if duration is not None
                                            else "press Ctrl-C to stop."))
            try:
                viewer.wait(duration)
            except KeyboardInterrupt:
                pass
        say("meshcat server stopped.")
    finally:
        signal.signal(signal.SIGTERM, previous)


def _scene(urdf, setup, files, results, calibrated_urdf, options, poses, seed):
    """The scene of every measurement set of the setup (one set: its own scene; several: merged,
    :func:`calib.viz.scene.build_scene`): their files (``{set name: file}``) or ``poses`` simulated poses of each
    (the paper's errors, the setup's noise, ``seed``), with the calibration of a ``results.json`` or a calibrated
    URDF (one set only) if given."""
    # imported when the command runs, so that `calib --help` and flag errors load no numpy/scipy/pinocchio
    import numpy as np

    from calib.cli.sets import load_stack, sets_phrase
    from calib.measurements.kinds import read_data
    from calib.measurements.simulated import simulate_data
    from calib.measurements.stack import SetsData, stacked_urdf
    from calib.viz import show as viz

    stack, _ = load_stack(urdf, setup)  # preset auto: the base set, as calib run estimated it
    if calibrated_urdf is not None and len(stack.names) > 1:
        raise InputError(f"--calibrated-urdf gives one rig; this setup has {sets_phrase(stack.names)}.",
                         key="--calibrated-urdf", hint="Give --results results.json of `calib run` on these sets.")
    if files:
        data = SetsData({name: read_data(files[name], rig) for name, rig in stack.rigs.items()})
    else:
        data = simulate_data(stack, poses, np.random.default_rng(seed), errors="paper").data
    dk = urdf_text = calibrated = None
    geometry = {}
    if results is not None:
        stack, dk = viz.results_calibration(results, stack)
        geometry = _results_geometry(results, stack.names)
        urdf_text = stacked_urdf(stack, dk)
    elif calibrated_urdf is not None:
        rig = stack.rigs[stack.names[0]]
        calibrated = viz.load_calibration(rig, calibrated_urdf=calibrated_urdf, setup=setup)[2]
    return viz.build_scene(stack, data, dk, calibrated=calibrated, calibrated_urdf=urdf_text,
                           geometry_given=geometry, options=options, simulated_seed=None if files else seed)


def _results_geometry(results, names: tuple[str, ...]) -> dict:
    """``{set name: estimated geometry}`` of a ``results.json`` (``sets.NAME.geometry``; a file of one set may
    give it at the top level only)."""
    from calib.viz import show as viz

    geometry = viz.results_set_geometries(results, names)
    if not geometry and len(names) == 1:
        one = viz.results_geometry(results)
        return {} if one is None else {names[0]: one}
    return geometry


def _interrupt(signum, frame) -> None:
    """SIGTERM ends `calib show` like Ctrl-C: the server is shut down on the way out."""
    raise KeyboardInterrupt
# --- end show ---
