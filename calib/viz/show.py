"""See the rig and its measurements (of any kind: the arm, the screen, the beams and the spots; socket
points and centres; tracker points; frames; planes), in a browser.

:func:`show` starts a meshcat server on 127.0.0.1 and returns a
:class:`Viewer` with the page's URL; :func:`write_html` writes the same scene
as a standalone HTML file that needs no server. Both step through the poses
as a meshcat animation (open the viewer's controls, then *Animations*; the
time [s] is the pose index).

Example::

    import numpy as np
    from calib.measurements.simulation import simulate
    from calib.model.bundled import mybot_urdf
    from calib.model.rig import load_rig
    from calib.viz import show as viz

    rig = load_rig(mybot_urdf())
    data = simulate(rig, 8, np.random.default_rng(0)).measurements     # paper errors + noise
    viz.write_html(rig, "scene.html", measurements=data)
    with viz.show(rig, data) as viewer:        # live; the server ends with the block
        print(viewer.url)
        viewer.wait(60)

The colours are :class:`~calib.viz.scene.Palette`'s, listed in
docs/visualization.md.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Iterable

import numpy as np

from calib.files import atomic_write, check_writable
from calib.model.rig import Rig
from calib.viz.draw import draw
from calib.viz.meshcat_package import meshcat
from calib.viz.results import load_calibration, results_calibration, results_geometry, results_set_geometries
from calib.viz.scene import Palette, Scene, SceneOptions, build_scene
from calib.viz.server import MeshcatServer, SceneRecorder, ViewerError, static_html

log = logging.getLogger(__name__)


def record(scene: Scene) -> SceneRecorder:
    """Draw the scene into a recording of meshcat commands."""
    recorder = SceneRecorder()
    draw(meshcat.Visualizer(window=recorder), scene)
    return recorder


def title(scene: Scene) -> str:
    """A one-line caption: robot, poses, where they come from, kind and drawn model."""
    source = "simulated poses" if scene.simulated else f"poses of {Path(scene.source).name}"
    return f"calib: {scene.display.rig.robot.name}, {scene.n_poses} {source} ({scene.kind}, {scene.display.name})"


def summary(scene: Scene) -> list[str]:
    """What the scene shows, as lines for a terminal: data, errors, scale and colours (the kind's words)."""
    return list(scene.view.summary)


def scene_html(scene: Scene) -> str:
    """The scene as a standalone HTML page (meshcat's viewer and the scene inlined)."""
    return static_html(record(scene).messages, title(scene))


def write_html(rig: Rig, path: str | Path, *, measurements, dk: np.ndarray | None = None,
               calibrated: Rig | None = None, calibrated_urdf: str | None = None,
               options: SceneOptions | None = None, force: bool = False, inputs: Iterable[str | Path] = ()) -> Path:
    """Write the scene as a standalone HTML file that opens in any browser with no server.

    Args:
        rig: The nominal rig.
        path: The ``.html`` file to write (atomically).
        measurements: The poses and their measurements (a data set of any kind).
        dk: (p,) calibrated errors in ``rig.parameters`` order [m, rad], if known.
        calibrated: A rig of the calibrated robot, instead of ``dk``.
        calibrated_urdf: With ``dk``: the calibrated URDF text (:func:`calib.model.urdf_writer.calibrated_urdf`).
        options: Scene options (colours, sizes, error scale).
        force: Overwrite an existing file.
        inputs: Files that must never be overwritten.

    Returns:
        The path written.
    """
    inputs = tuple(inputs)
    check_writable(path, force=force, inputs=inputs)  # before any work
    scene = build_scene(rig, measurements, dk, calibrated=calibrated, calibrated_urdf=calibrated_urdf,
                        options=options)
    out = atomic_write(path, scene_html(scene), force=force, inputs=inputs)
    log.info("wrote %s (%d poses)", out, scene.n_poses)
    return out


class Viewer:
    """A live meshcat view of a scene; :meth:`close` ends its server.

    Use it as a context manager, or call :meth:`close`: the server is also
    ended when Python exits.

    Attributes:
        url: The page to open in a browser (http://127.0.0.1:<port>/static/).
        scene: What is shown.
        pid: The meshcat server's process id.
    """

    def __init__(self, scene: Scene, server: MeshcatServer, recorder: SceneRecorder) -> None:
        self.scene = scene
        self._server = server
        self._recorder = recorder
        self.url = server.web_url
        self.pid = server.pid

    @property
    def running(self) -> bool:
        return self._server.running

    def html(self) -> str:
        """The shown scene as a standalone HTML page."""
        return static_html(self._recorder.messages, title(self.scene))

    def wait(self, duration: float | None = None) -> None:
        """Serve for ``duration`` seconds, or until Ctrl-C when None.

        Raises:
            KeyboardInterrupt: on Ctrl-C (the server keeps running until :meth:`close`).
            ViewerError: the server died.
        """
        end = None if duration is None else time.monotonic() + duration
        while end is None or time.monotonic() < end:
            if not self._server.running:
                raise ViewerError("the meshcat server exited while serving.")
            time.sleep(0.1 if end is None else max(0.0, min(0.1, end - time.monotonic())))

    def close(self) -> None:
        """End the meshcat server; safe to call twice."""
        self._server.close()

    def __enter__(self) -> "Viewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<calib.viz.Viewer {self.url} ({'running' if self.running else 'closed'})>"


def show(rig: Rig, measurements, dk: np.ndarray | None = None, *, calibrated: Rig | None = None,
         calibrated_urdf: str | None = None, options: SceneOptions | None = None, timeout: float = 30.0) -> Viewer:
    """Start a meshcat server on 127.0.0.1 and show the scene in it.

    Nothing opens a browser: open ``viewer.url`` yourself (or, in a notebook,
    ``IPython.display.IFrame(viewer.url, 900, 600)``).

    Args:
        rig, measurements, dk, calibrated, calibrated_urdf, options: As for :func:`write_html`.
        timeout: Seconds to wait for the server to start and to answer.

    Returns:
        The running :class:`Viewer`; close it (or use ``with``) to end the server.

    Raises:
        ViewerError: the server did not start or did not answer.
    """
    scene = build_scene(rig, measurements, dk, calibrated=calibrated, calibrated_urdf=calibrated_urdf, options=options)
    return show_scene(scene, timeout=timeout)


def show_scene(scene: Scene, *, timeout: float = 30.0) -> Viewer:
    """Like :func:`show`, for a scene already built by :func:`~calib.viz.scene.build_scene`."""
    recorder = record(scene)
    server = MeshcatServer(timeout=timeout)
    try:
        server.send(recorder.messages)
    except BaseException:
        server.close()
        raise
    return Viewer(scene, server, recorder)


__all__ = ["show", "show_scene", "write_html", "scene_html", "record", "title", "summary", "Viewer", "Scene",
           "SceneOptions", "Palette", "build_scene", "results_calibration", "results_geometry",
           "results_set_geometries", "load_calibration",
           "ViewerError"]
