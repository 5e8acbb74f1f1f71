"""The `calib spots` and `calib camera` commands, and the image steps of `calib simulate` and `calib run`.

A thin layer over :mod:`calib.images`: parse the options, call the library, print.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable, Optional

import typer

from calib.cli.common import FORCE_OPT, SETUP_OPT, URDF_OPT, app, console, guarded, progress, resolve_rig_paths
from calib.errors import InputError

IMAGES_RUN_OPT = typer.Option(None, "--images", help="Folder of images with its poses.csv (docs/camera.md): "
                                                     "extract the spots, then calibrate.")
IMAGES_SIM_OPT = typer.Option(None, "--images", help="Also render what the setup's camera sees at each pose into "
                                                     "this folder, with its poses.csv (docs/camera.md).")
RENDER_OPT = typer.Option("", "--render", help="With --images: comma-separated KEY=VALUE render settings: "
                                               "spot_sigma_px (4), spot_peak (0.4), noise (2/255 = 0.00784, full "
                                               "scale), jpeg_quality (none = PNG), ambient (0.6), gradient (0.2), "
                                               "per_laser (0/1: one image per laser); the room: "
                                               "board (y0:z0:y1:z1 [m]), wall (0.3), lamp (y:z:radius [m]), "
                                               "vignetting (0), arm (albedo, none), spot_bgr (b:g:r, colour).")
JOBS_OPT = typer.Option(1, "--jobs", min=1, help="Worker processes for the images.")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
"""The image files the image commands read."""
"""Files `calib run --images` adds to its output folder."""


def _options_from(text: str):
    """(RenderOptions, per_laser) from ``--render`` text."""
    from calib.images.render import RenderOptions

    fields = {f.name: f.type for f in dataclasses.fields(RenderOptions)}
    values, per_laser = {}, False
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, _, value = item.partition("=")
        key = key.strip()
        if key == "per_laser":
            per_laser = value.strip() in ("1", "true", "yes")
            continue
        if key not in fields or not value:
            raise InputError(f"unknown render setting '{item}'.", key="--render",
                             hint=f"Known: {', '.join([*fields, 'per_laser'])}, as KEY=VALUE.")
        try:
            if value.strip() == "none" and "None" in str(fields[key]):
                values[key] = None
            elif key == "jpeg_quality":
                values[key] = int(value)
            elif key == "supersample":
                values[key] = int(value)
            elif "tuple" in str(fields[key]):  # y0:z0:y1:z1 and the like
                values[key] = tuple(float(v) for v in value.split(":"))
                n = len(getattr(RenderOptions(), key) or ()) or {"board": 4, "lamp": 3, "spot_bgr": 3}[key]
                if len(values[key]) != n:
                    raise InputError(f"render setting '{key}' takes {n} numbers separated by ':'.", key="--render")
            else:
                values[key] = float(value)
        except ValueError:
            raise InputError(f"'{value}' is not a number for render setting '{key}'.", key="--render") from None
    q = values.get("jpeg_quality")
    if q is not None and not 1 <= q <= 100:
        raise InputError("jpeg_quality must be between 1 and 100.", key="--render")
    return RenderOptions(**values), per_laser


def image_renderer(rig, folder: Optional[Path], render: str, seed: int, force: bool
                   ) -> Optional[Callable[[object], None]]:
    """For `calib simulate --images`: check everything now, return the function that renders a simulation."""
    if folder is None:
        return None
    import numpy as np

    from calib.images.simulation import render_simulation, setup_camera, write_rendered

    options, per_laser = _options_from(render)
    setup_camera(rig, for_rendering=True)  # a missing or bad [camera] fails before any work
    if folder.exists() and not folder.is_dir():
        raise InputError("--images must be a folder.", path=folder, key="--images")
    if folder.is_dir() and any(folder.iterdir()) and not force:
        raise InputError("the image folder is not empty.", path=folder, key="--images",
                         hint="Pass --force to overwrite its images, or give a new folder.")

    def render(sim) -> None:
        n = len(sim.measurements)
        with progress("rendering images", n) as advance:
            files = render_simulation(rig, sim, np.random.default_rng([seed, 1]), options, per_laser, advance)
            written = write_rendered(folder, files, force=force)
        console.print(f"wrote {len(written) - 1} images and poses.csv to {folder}/")

    return render


def extract_images(rig, folder: Path, jobs: int = 1, report: Path | None = None):
    """The folder's spots (:class:`calib.images.folder.FolderResult`), with a progress bar.

    The per-image report is written to ``report`` (default ``<folder>/spots_report.csv``) before anything else
    happens, so it is there even when no image is accepted.
    """
    from calib.files import atomic_write
    from calib.images.extract import ExtractionOptions
    from calib.images.folder import extract_folder
    from calib.images.poses import read_pose_images
    from calib.images.search import ScreenArea
    from calib.images.simulation import setup_camera
    from calib.measurements.kinds.laser_screen import laser_screen

    camera, layout, _ = setup_camera(rig)
    poses = read_pose_images(folder, rig.joint_names, rig.frame_names)
    predicted = laser_screen(rig).spots(poses.q, check=False)
    screen = rig.setup.screen
    area = ScreenArea.from_center(screen.center, screen.size) if screen is not None else None
    options = ExtractionOptions.from_spec(rig.setup.spots)
    with progress("extracting spots", len(poses)) as advance:
        result = extract_folder(poses, camera, layout, predicted, options, jobs=jobs, progress=advance, area=area)
    report = folder / "spots_report.csv" if report is None else report
    report.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(report, result.report_csv(), force=True)  # the caller checked the path (check_writable)
    console.print(result.summary())
    if not result.accepted.any():
        raise InputError(f"no image was accepted; see the reasons in the report {report}.", path=poses.path)
    return result


def image_inputs(folder: Path) -> list[Path]:
    """The files an image folder gives: its poses.csv and its images (never overwritten)."""
    if not Path(folder).is_dir():
        return []
    return [folder / "poses.csv", *(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)]


@app.command()
@guarded
def spots(
    urdf: Optional[Path] = URDF_OPT,
    setup: Optional[Path] = SETUP_OPT,
    images: Path = typer.Option(..., "--images", help="Folder of images with its poses.csv (docs/camera.md)."),
    out: Path = typer.Option(..., "--out", help="Measurement CSV to write (read by calib run --measurements)."),
    report: Optional[Path] = typer.Option(None, "--report", help="Per-image report CSV. Default: "
                                                                  "<images>/spots_report.csv."),
    jobs: int = JOBS_OPT,
    force: bool = FORCE_OPT,
) -> None:
    """Turn images of the screen into the measurement CSV, with a per-image report."""
    from calib.files import atomic_write_all, check_writable
    from calib.model.rig import default_setup_path, load_rig

    urdf, setup = resolve_rig_paths(urdf, setup)
    report = images / "spots_report.csv" if report is None else report
    inputs = [urdf, setup if setup is not None else default_setup_path(urdf), *image_inputs(images)]
    check_writable(out, force=force, inputs=inputs)
    check_writable(report, force=force, inputs=inputs)
    rig = load_rig(urdf, setup)
    result = extract_images(rig, images, jobs, report)
    atomic_write_all({out: result.measurements_csv((f"spots extracted by calib spots from {images}",
                                                    "joint values [rad or m]; spots (y, z) [m] in the screen frame"))},
                     force=force, inputs=inputs)
    console.print(f"wrote {out} ({int(result.accepted.sum())} poses) and {report}")


@app.command()
@guarded
def camera(
    images: Path = typer.Option(..., "--images", help="Folder of chessboard images (PNG or JPEG)."),
    board: str = typer.Option(..., "--board", help="Inner corners COLSxROWS, e.g. 9x6."),
    square: float = typer.Option(..., "--square", help="Side of a square [m]."),
    out: Path = typer.Option(..., "--out", help="Camera TOML to write (setup: [camera] calibration = \"...\")."),
    force: bool = FORCE_OPT,
) -> None:
    """Calibrate the camera (matrix and distortion) from chessboard images."""
    from calib.files import atomic_write, check_writable
    from calib.images.chessboard import Board, calibrate_camera, parse_board
    from calib.images.extract import read_gray

    try:
        cols, rows = parse_board(board)
    except ValueError as e:
        raise InputError(f"{e}.", key="--board") from None
    if not square > 0:
        raise InputError("--square must be a positive side length [m].", key="--square")
    if not images.is_dir():
        raise InputError("the image folder does not exist.", path=images, key="--images")
    files = sorted(p for p in images.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    check_writable(out, force=force, inputs=files)
    if not files:
        raise InputError("the folder holds no PNG or JPEG image.", path=images, key="--images")
    spec = Board(cols, rows, square)
    result = calibrate_camera([(p.name, read_gray(p)) for p in files], spec)
    for name, rms in result.per_view_rms_px.items():
        console.print(f"{name}: RMS reprojection error {rms:.3f} px")
    for name in result.not_found:
        console.print(f"{name}: board not found, not used")
    k = result.camera.matrix
    console.print(f"overall RMS {result.rms_px:.3f} px from {len(result.per_view_rms_px)} views; fx {k[0, 0]:.2f}, "
                  f"fy {k[1, 1]:.2f}, cx {k[0, 2]:.2f}, cy {k[1, 2]:.2f} px; distortion "
                  f"{', '.join(f'{v:.5f}' for v in result.camera.distortion)}")
    atomic_write(out, result.to_toml(spec), force=force, inputs=files)
    console.print(f"wrote {out}")
