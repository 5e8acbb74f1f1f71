"""The `calib show` command (registered on :data:`calib.cli.common.app`); a thin layer over calib.viz.show."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from calib.cli.common import FORCE_OPT, SEED_OPT, SETUP_OPT, URDF_OPT, app, console, guarded, resolve_rig_paths, spots_only

@app.command()
@guarded
def show(
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    measurements: Optional[Path] = typer.Option(None, "--measurements", help="Measurement CSV to show. Default: "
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
    duration: Optional[float] = typer.Option(None, "--duration", min=0.0, help="Serve for this many seconds, then "
                                             "exit. Default: until Ctrl-C."),
    force: bool = FORCE_OPT,
) -> None:
    """Show the arm, the screen and the beams in a browser (meshcat on 127.0.0.1), or write them as HTML.

    Nothing opens a browser: open the printed URL. The poses are a meshcat
    animation: Open Controls > Animations > time, in seconds = pose index.
    """
    import signal

    from calib.viz import show as viz
    from calib.files import atomic_write, check_writable
    from calib.measurements.dataset import read_measurements
    from calib.model.rig import load_rig

    urdf, setup = resolve_rig_paths(urdf, setup)
    inputs = [p for p in (urdf, setup, measurements, results, calibrated_urdf) if p is not None]
    if html is not None:
        check_writable(html, force=force, inputs=inputs)
    rig = load_rig(urdf, setup)
    spots_only(rig, "show")
    data = read_measurements(measurements, rig) if measurements is not None else None
    cal_rig, dk, calibrated = viz.load_calibration(rig, results=results, calibrated_urdf=calibrated_urdf, setup=setup)
    options = viz.SceneOptions(poses=poses, seed=seed, error_scale=error_scale)
    scene = viz.build_scene(cal_rig, data, dk, calibrated=calibrated, options=options)
    for line in viz.summary(scene):
        _say(line)
    if html is not None:
        atomic_write(html, viz.scene_html(scene), force=force, inputs=inputs)
        _say(f"wrote {html}")
        if not serve:
            return
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        with viz.show_scene(scene) as viewer:
            _say(f"meshcat viewer (server pid {viewer.pid}): {viewer.url}")
            _say("open it in a browser; " + (f"serving for {duration:g} s." if duration is not None
                                             else "press Ctrl-C to stop."))
            try:
                viewer.wait(duration)
            except KeyboardInterrupt:
                pass
        _say("meshcat server stopped.")
    finally:
        signal.signal(signal.SIGTERM, previous)


def _say(text: str) -> None:
    """One line on stdout, verbatim (no markup, no wrapping: URLs stay whole)."""
    console.print(text, markup=False, highlight=False, soft_wrap=True)


def _interrupt(signum, frame) -> None:
    """SIGTERM ends `calib show` like Ctrl-C: the server is shut down on the way out."""
    raise KeyboardInterrupt
# --- end show ---
