"""Images of a simulated data set: what the setup's camera would see at each pose.

The spots drawn are those of the measurement set (the true spots plus the
simulated measurement noise), so the measurement CSV ``calib simulate`` writes
is the images' ground truth; beam directions come from the actual robot.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from calib.errors import SetupError
from calib.images.camera import CameraModel, camera_model
from calib.images.markers import MarkerLayout, marker_layout
from calib.images.poses import poses_csv
from calib.images.render import CameraPose, RenderOptions, encode, look_at, render_spots, screen_scene
from calib.measurements.kinds.laser_screen import laser_screen
from calib.measurements.simulation import Simulation
from calib.model.rig import Rig


def setup_camera(rig: Rig, *, for_rendering: bool = False) -> tuple[CameraModel, MarkerLayout, CameraPose | None]:
    """The camera, the markers and (for rendering) the camera pose of the rig's setup.

    Raises:
        SetupError: ``[camera]`` or ``[screen.markers]`` is missing, or (with
            ``for_rendering``) ``camera.position``/``look_at``; naming the key.
    """
    setup = rig.setup
    if setup.camera is None:
        raise SetupError("the setup has no [camera] section.", path=setup.path, key="camera",
                         hint="Describe the camera, see docs/camera.md.")
    if setup.markers is None:
        raise SetupError("the setup has no [screen.markers] section.", path=setup.path, key="screen.markers",
                         hint="Describe the screen's ArUco markers, see docs/camera.md.")
    camera, layout = camera_model(setup.camera), marker_layout(setup.markers, setup.path)
    if not for_rendering:
        return camera, layout, None
    if setup.camera.position is None:
        raise SetupError("rendering needs the camera's place: 'camera.position' and 'camera.look_at' [m].",
                         path=setup.path, key="camera.position")
    try:
        pose = look_at(setup.camera.position, setup.camera.look_at, setup.camera.up)
    except ValueError as e:
        raise SetupError(f"{e}.", path=setup.path, key="camera.up") from None
    return camera, layout, pose


def render_simulation(rig: Rig, sim: Simulation, rng: np.random.Generator, options: RenderOptions = RenderOptions(),
                      per_laser: bool = False, progress: Callable[[int], None] | None = None
                      ) -> Iterator[tuple[str, bytes]]:
    """Yield ``(file name, bytes)`` for every image, then ``("poses.csv", text)``.

    Args:
        rig: The rig; its setup has ``[camera]`` with a position and ``[screen.markers]``.
        sim: The simulation (its measurement set's spots are drawn).
        rng: Draws the sensor noise.
        options: Spot, light, noise and JPEG settings.
        per_laser: One image per laser (``image_<laser>`` columns) instead of one per pose.
        progress: Called with 1 after each pose.
    """
    camera, layout, pose = setup_camera(rig, for_rendering=True)
    scene = screen_scene(camera, pose, layout, options)
    data = sim.measurements
    origins, beams = laser_screen(rig).beams(data.q, sim.dk_true)
    ext = "png" if options.jpeg_quality is None else "jpg"
    names = []
    for i in range(len(data)):
        groups = [(f"{i:04d}_{l}.{ext}", [j]) for j, l in enumerate(data.laser_names)] if per_laser else \
            [(f"{i:04d}.{ext}", list(range(len(data.laser_names))))]
        for name, beams_in in groups:
            yield name, encode(render_spots(scene, data.spots[i, beams_in], beams[i, beams_in], rng,
                                            module_screen=origins[i, 0]), options.jpeg_quality)
        names.append(tuple(n for n, _ in groups))
        if progress:
            progress(1)
    comments = (f"rendered by calib simulate --images: {len(data)} poses, spot sigma {options.spot_sigma_px} px, "
                f"sensor noise {options.noise * 255:.2f}/255, " + (f"JPEG {options.jpeg_quality}" if ext == "jpg"
                                                                    else "PNG"),)
    yield "poses.csv", poses_csv(names, data.q, data.joint_names, data.laser_names if per_laser else None,
                                 comments).encode()


def write_rendered(folder: Path, files: Iterator[tuple[str, bytes]], *, force: bool = False) -> list[Path]:
    """Write rendered files into ``folder`` (created), each atomically, ``poses.csv`` last."""
    from calib.files import atomic_write

    folder.mkdir(parents=True, exist_ok=True)
    return [atomic_write(folder / name, data, force=force) for name, data in files]
