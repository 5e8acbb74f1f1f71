"""The 3-D view of laser spots (:func:`calib.measurements.kinds.spots.view`): the screen, the beams, the measured and
predicted spots with their error lines, the legend and the camera's framing, as marks of
:mod:`calib.measurements.kinds.marks` in the screen frame {0}.

Its own module, imported when something is drawn: the marks' classes cost a command that draws nothing (``calib
analyze``) about 15 ms of start-up.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from calib.errors import InputError
from calib.measurements.dataset import MeasurementSet
from calib.measurements.kinds.laser_screen import LaserScreen, laser_screen
from calib.measurements.kinds.marks import (Box, Camera, Legend, Marker, Model, Outline, Patch, Rings, SceneOptions,
                                            Segments, View, auto_error_scale, mark_points, node_label)
from calib.measurements.screen import intersect
from calib.model.rig import Rig, module_is_in_setup
from calib.model.transforms import inverse


@dataclass(frozen=True, eq=False)
class Prediction:
    """One model's beams and spots for every pose, in the screen frame {0}.

    Attributes:
        name: ``"nominal"`` or ``"calibrated"``.
        rig: The rig of the model (its parameter selection is the layout of ``dk``).
        dk: (p,) errors applied to the rig [m, rad]; zeros for the nominal model.
        sources: (n, L, 3) laser origins [m].
        spots: (n, L, 2) spots (y, z) [m].
        modules: (n, 4, 4) screen_M_module, or None when the URDF draws the module.
        urdf: URDF text of this model's robot, for its visual geometry.
    """

    name: str
    rig: Rig
    dk: np.ndarray
    sources: np.ndarray
    spots: np.ndarray
    modules: np.ndarray | None
    urdf: str

    @property
    def beam_ends(self) -> np.ndarray:
        """(n, L, 3) the spots as 3-D points (0, y, z) [m]."""
        return _on_screen(self.spots)


@dataclass(frozen=True, eq=False)
class SpotsDetails:
    """The arrays behind a spots view.

    Attributes:
        measured: (n, L, 2) measured (or simulated) spots (y, z) [m].
        predictions: The nominal model's, then the calibrated one's when known.
        laser_names: Laser order of the spot arrays.
    """

    measured: np.ndarray
    predictions: tuple[Prediction, ...]
    laser_names: tuple[str, ...]

    @property
    def nominal(self) -> Prediction:
        return self.predictions[0]

    @property
    def calibrated(self) -> Prediction | None:
        return self.predictions[1] if len(self.predictions) > 1 else None

    @property
    def display(self) -> Prediction:
        """The model whose robot and beams are drawn: calibrated if known, else nominal."""
        return self.predictions[-1]

    def errors(self, prediction: Prediction) -> np.ndarray:
        """(n, L, 2) measured minus predicted spots [m]."""
        return self.measured - prediction.spots

    def rms_error(self, prediction: Prediction) -> float:
        """RMS distance between predicted and measured spots [m]."""
        return float(np.sqrt(np.mean(np.sum(self.errors(prediction) ** 2, axis=-1))))


def predict(model: Model, q: np.ndarray) -> Prediction:
    """Beams, spots and (when the setup attaches it) the module placement of a model at the poses ``q``."""
    rig, dk = model.rig, np.asarray(model.dk, dtype=float)
    instrument = laser_screen(rig)
    sources, directions = instrument.beams(q, dk)
    spots = intersect(sources, directions)[1]  # as spots(check=False), without a second forward pass
    return Prediction(model.name, rig, dk, sources, spots, _module_poses(instrument, q, dk), model.urdf)


def _module_poses(instrument: LaserScreen, q: np.ndarray, dk: np.ndarray) -> np.ndarray | None:
    """(n, 4, 4) screen_M_module when the setup (not the URDF) places the module, else None."""
    rig = instrument.rig
    if not module_is_in_setup(rig):
        return None
    model = instrument.pinocchio_model(dk)
    data = model.createData()
    name, module_M_laser = rig.tool_frames[0]
    frame = model.getFrameId(name)
    laser_M_module = inverse(module_M_laser)
    out = np.empty((len(q), 4, 4))
    for i, qi in enumerate(np.atleast_2d(q)):
        pin.forwardKinematics(model, data, qi)
        out[i] = pin.updateFramePlacement(model, data, frame).homogeneous @ laser_M_module
    return out


def _check_measurements(data: MeasurementSet, rig: Rig) -> None:
    if tuple(data.joint_names) != rig.joint_names or tuple(data.laser_names) != rig.frame_names:
        raise InputError("the measurements do not belong to this rig: joints "
                         f"{', '.join(data.joint_names)} and lasers {', '.join(data.laser_names)}, "
                         f"where the rig has {', '.join(rig.joint_names)} and {', '.join(rig.frame_names)}.",
                         path=data.source)


def view(models: tuple[Model, ...], data: MeasurementSet, options: SceneOptions, fitted=None,
         simulated_seed: int | None = None) -> View:
    """The screen, the display model's beams (and module box), the measured spots as rings, each model's
    predicted spots as balls with error lines towards the measured ones, and the legend; screen frame {0}.

    Args:
        models: The nominal model, then the calibrated one when known; the last is drawn.
        data: The poses and their measured (or simulated) spots.
        options: Sizes, colours, error scale.
        fitted: Unused (laser spots have no nuisance geometry).
        simulated_seed: The seed when ``data`` were simulated (the paper's errors and the setup's noise).

    Raises:
        InputError: measurements that do not belong to a model's rig.
    """
    for model in models:
        _check_measurements(data, model.rig)
    q, measured = np.asarray(data.q, dtype=float), np.asarray(data.spots, dtype=float)
    screen = laser_screen(models[0].rig).screen
    details = SpotsDetails(measured, tuple(predict(m, q) for m in models), models[0].rig.frame_names)
    scales = {p.name: options.error_scale or auto_error_scale(measured - p.spots, screen.size)
              for p in details.predictions}
    size = options.spot_size * float(np.max(screen.size))
    marks = [*_screen_marks(screen, options), *_beam_marks(details, options, screen)]
    marks += _spot_marks(details, options, size, scales, screen)
    if details.display.modules is not None:
        marks.append(Box("module", details.display.modules, (0.06, 0.06, 0.03), options.palette.module))
    source = "simulated" if simulated_seed is not None else str(data.source or "measurements")
    legend = _legend(details, options, screen, scales, source, simulated_seed, len(q)) if options.legend else None
    marks += [legend] if legend is not None else []
    rms = {p.name: details.rms_error(p) for p in details.predictions}
    summary = _summary(details, options, scales, rms, source, simulated_seed, len(q))
    return View(tuple(marks), inverse(screen.root_M_screen), _camera(details, screen, legend), tuple(summary), rms,
                scales, None, details)


def _on_screen(yz: np.ndarray) -> np.ndarray:
    """(..., 3) points (0, y, z) from (..., 2) spots [m]."""
    return np.concatenate([np.zeros(yz.shape[:-1] + (1,)), yz], axis=-1)


def _screen_rotation() -> np.ndarray:
    """(3, 3) rotation taking a flat geometry (xy plane, normal z) into the screen (y, z, normal x)."""
    return np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def _screen_marks(screen, options: SceneOptions) -> list:
    """The measurable area: a translucent rectangle in the plane x = 0, with its outline."""
    (y0, y1), (z0, z1) = screen.bounds
    T = np.eye(4)
    T[:3, :3] = _screen_rotation()
    T[:3, 3] = [0.0, (y0 + y1) / 2, (z0 + z1) / 2]
    pal = options.palette
    corners = np.array([[0, y0, z0], [0, y1, z0], [0, y1, z1], [0, y0, z1]], dtype=float)
    return [Patch("screen", T, y1 - y0, z1 - z0, pal.screen, pal.screen_opacity),
            Outline("screen_outline", corners, pal.border)]


def _beam_marks(details: SpotsDetails, options: SceneOptions, screen) -> list:
    """One cylinder per laser, from the display model's laser origin to its spot."""
    shown, width = details.display, options.beam_width * float(np.max(screen.size))
    return [Segments(f"beams/{node_label(laser)}", shown.sources[:, l], shown.beam_ends[:, l], width,
                     options.palette.beam) for l, laser in enumerate(details.laser_names)]


def _spot_marks(details: SpotsDetails, options: SceneOptions, size: float, scales: dict[str, float], screen) -> list:
    """Measured spots as rings in the screen plane, predictions as smaller balls (a ball in its ring is a hit),
    and from each predicted spot towards its measured one, ``scales[model]`` times the error."""
    pal, marks = options.palette, []
    for l, laser in enumerate(details.laser_names):
        T = np.tile(np.eye(4), (len(details.measured), 1, 1))
        T[:, :3, :3], T[:, :3, 3] = _screen_rotation(), _on_screen(details.measured[:, l])
        marks.append(Rings(f"spots/measured/{node_label(laser)}", T, 0.6 * size, size, pal.measured))
    for p in details.predictions:
        marks += [Marker(f"spots/{p.name}/{node_label(laser)}", _on_screen(p.spots[:, l]), 0.45 * size,
                         getattr(pal, p.name)) for l, laser in enumerate(details.laser_names)]
    width = options.error_width * float(np.max(screen.size))
    for p in details.predictions:
        tips = p.spots + scales[p.name] * details.errors(p)
        marks += [Segments(f"errors/{p.name}/{node_label(laser)}", _on_screen(p.spots[:, l]), _on_screen(tips[:, l]),
                           width, pal.error) for l, laser in enumerate(details.laser_names)]
    return marks


LEGEND_ASPECT = 1.9
"""Width / height of the legend (its picture and its rectangle in the scene)."""


def _legend(details: SpotsDetails, options: SceneOptions, screen, scales: dict[str, float], source: str,
            seed: int | None, n: int) -> Legend:
    """Above the screen, centred, in its plane, facing the lasers' side: the colours, RMS errors and scales."""
    pal = options.palette
    (y0, y1), (z0, z1) = screen.bounds
    height = 0.38 * (z1 - z0)
    width = height * LEGEND_ASPECT
    s = -1.0 if np.mean(details.display.sources[..., 0]) < 0 else 1.0  # the side the lasers shine from
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0, s, 0], [0, 0, 1], [s, 0, 0]])  # text right, up, normal to the viewer
    T[:3, 3] = [0.0, (y0 + y1) / 2, z1 + 0.03 * (z1 - z0) + height / 2]
    w, h = screen.size
    measured = "measured spots" + (" (simulated: paper errors + camera noise)" if seed is not None else "")
    rows = [("patch", pal.screen, f"screen, {w:g} m x {h:g} m (plane x = 0 of frame {{0}})"),
            ("line", pal.beam, f"beams of the {details.display.name} model"),
            ("ring", pal.measured, measured)]
    for p in details.predictions:
        rows.append(("dot", getattr(pal, p.name),
                     f"{p.name} prediction, RMS error {1e3 * details.rms_error(p):.2f} mm"))
    rows.append(("line", pal.error, "error lines, predicted to measured: "
                 + ", ".join(f"{name} x {f:g}" for name, f in scales.items())))
    where = f"simulated, seed {seed}" if seed is not None else Path(source).name
    title = f"{details.display.rig.robot.name}: {n} poses ({where})"
    return Legend("legend", T, width, height, title,
                  "Open Controls > Animations > time: the time [s] is the pose index", tuple(rows),
                  pal.screen_opacity)


def _camera(details: SpotsDetails, screen, legend: Legend | None) -> Camera:
    """From the lasers' side, to one side and above, framing the screen, the legend, the laser sources and the
    robot's base."""
    (y0, y1), (z0, z1) = screen.bounds
    pts = [np.array([[0, y, z] for y in (y0, y1) for z in (z0, z1)], dtype=float)]
    if legend is not None:
        pts.append(mark_points(legend))
    pts += [details.display.sources.reshape(-1, 3), inverse(screen.root_M_screen)[None, :3, 3]]
    s = -1.0 if np.mean(details.display.sources[..., 0]) < 0 else 1.0
    return Camera(np.concatenate(pts), np.array([s * 1.2, -s * 1.0, 0.7]))


def _summary(details: SpotsDetails, options: SceneOptions, scales: dict[str, float], rms: dict[str, float],
             source: str, seed: int | None, n: int) -> list[str]:
    """What the view shows, as lines for a terminal: data, errors, scale and colours."""
    pal, rig = options.palette, details.nominal.rig
    if seed is not None:
        data = (f"{n} simulated poses (no measurement file): seed {seed}, the paper's errors (10 mm / 1 deg on "
                f"every parameter), camera noise {rig.setup.noise.label()}")
    else:
        data = f"{n} poses of {source}"
    lines = [f"{rig.robot.name}: {data}"]
    for p in details.predictions:
        f = scales[p.name]
        lines.append(f"{p.name} model: RMS spot error {1e3 * rms[p.name]:.2f} mm; its error lines are drawn "
                     f"{f:g} times the error (1 mm = {f:g} mm)")
    colours = [("screen", pal.screen), ("beams", pal.beam), ("measured", pal.measured), ("nominal", pal.nominal)]
    colours += [("calibrated", pal.calibrated)] if details.calibrated is not None else []
    colours += [("error lines", pal.error)]
    lines.append("colours: " + ", ".join(f"{name} #{c:06x}" for name, c in colours))
    return lines
