"""What the viewer draws, as plain arrays: poses, beams, spots and errors.

Nothing here talks to meshcat; :mod:`calib.viz.draw` turns a :class:`Scene`
into meshcat commands. Every point is in the screen frame {0}, whose plane
x = 0 is the screen; a spot (y, z) is the 3-D point (0, y, z).

The caller passes what it has: the measurements (measured or simulated: the
viewer neither simulates nor writes URDFs) and, for a calibration given as
``dk``, the calibrated URDF text, whose visual geometry is drawn.

Two models predict spots: the *nominal* one (the URDF and setup as given) and,
when a calibration is known, the *calibrated* one. The robot and its beams are
drawn with the *display* model: the calibrated one when there is one (the best
knowledge of the real arm), else the nominal one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from calib.errors import InputError
from calib.measurements.dataset import MeasurementSet
from calib.model.rig import Rig, module_is_in_setup
from calib.model.screen import Screen, intersect
from calib.model.transforms import inverse

@dataclass(frozen=True)
class Palette:
    """Colours of the scene, ``0xRRGGBB`` (listed in docs/visualization.md).

    The calib objects are unlit (meshcat ``MeshBasicMaterial``), so a pixel
    shows the colour exactly; the screen is blended with the background at
    ``screen_opacity``.
    """

    background: int = 0xFFFFFF  # flat white
    screen: int = 0x2E8B57  # sea green, translucent
    screen_opacity: float = 0.35
    border: int = 0x1B4D3E  # screen outline
    beam: int = 0xFF0000  # laser red
    measured: int = 0xE6007E  # magenta
    nominal: int = 0xFF8C00  # orange
    calibrated: int = 0x00BFFF  # deep sky blue
    error: int = 0x000000  # black error lines
    module: int = 0x262626  # laser module box (setups that attach the module)

    def screen_on_background(self) -> tuple[int, int, int]:
        """(r, g, b) 0-255 of the translucent screen seen over the background."""
        a = self.screen_opacity
        return tuple(int(round(a * s + (1 - a) * b)) for s, b in zip(rgb(self.screen), rgb(self.background)))


def rgb(color: int) -> tuple[int, int, int]:
    """``0xRRGGBB`` as (r, g, b) 0-255."""
    return (color >> 16) & 0xFF, (color >> 8) & 0xFF, color & 0xFF


@dataclass(frozen=True)
class SceneOptions:
    """How the scene is built and drawn.

    Attributes:
        error_scale: Error lines are this many times the error; None picks,
            for each model, the largest of 1, 2, 5, 10, 20, ... that keeps its
            longest line within 15 % of the screen's smaller side.
        spot_size: Outer radius of a measured-spot ring, as a fraction of the
            screen's larger side [-]; predicted spots are balls of 0.45 times it.
        beam_width: Radius of a beam, as a fraction of the screen's larger side [-].
        error_width: Radius of an error line, as a fraction of the screen's larger side [-].
        legend: Draw the legend (colours and error scale) beside the screen.
        palette: The colours.
        all_links: Draw every link of the URDF; by default only those that move with the calibrated
            chain and the base they stand on (:func:`calib.viz.robot.drawn_links`).
    """

    error_scale: float | None = None
    spot_size: float = 0.012
    beam_width: float = 0.0018
    error_width: float = 0.0012
    legend: bool = True
    palette: Palette = field(default_factory=Palette)
    all_links: bool = False

    def __post_init__(self) -> None:
        if self.error_scale is not None and not (np.isfinite(self.error_scale) and self.error_scale > 0):
            raise InputError(f"the error scale must be a positive number, not {self.error_scale}.",
                             key="--error-scale")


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
        return np.concatenate([np.zeros(self.spots.shape[:-1] + (1,)), self.spots], axis=-1)

    def urdf_text(self) -> str:
        """URDF text of this model's robot, for its visual geometry."""
        return self.urdf


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything the viewer draws.

    Attributes:
        q: (n, n_joints) joint values of the poses [rad or m].
        joint_names: Names of the columns of ``q`` (URDF joints).
        laser_names: Laser order of the spot arrays.
        measured: (n, L, 2) measured spots (y, z) [m].
        nominal: The nominal model's prediction.
        calibrated: The calibrated model's prediction, or None.
        screen: The rig's screen (placement, centre and size [m]).
        error_scales: ``{model name: factor}``: its error lines are this many times the error.
        simulated: True when ``measured`` was simulated (no measurement file).
        source: Where the measurements came from, for captions.
        options: The options the scene was built with.
        seed: The simulation's seed when ``simulated``, else None.
    """

    q: np.ndarray
    joint_names: tuple[str, ...]
    laser_names: tuple[str, ...]
    measured: np.ndarray
    nominal: Prediction
    calibrated: Prediction | None
    screen: Screen
    error_scales: dict[str, float]
    simulated: bool
    source: str
    options: SceneOptions
    seed: int | None = None

    @property
    def n_poses(self) -> int:
        return len(self.q)

    @property
    def display(self) -> Prediction:
        """The model whose robot and beams are drawn: calibrated if known, else nominal."""
        return self.calibrated if self.calibrated is not None else self.nominal

    @property
    def predictions(self) -> tuple[Prediction, ...]:
        return (self.nominal,) if self.calibrated is None else (self.nominal, self.calibrated)

    def size(self, fraction: float) -> float:
        """``fraction`` of the screen's larger side [m]: marker sizes follow the screen."""
        return fraction * float(np.max(self.screen.size))

    def errors(self, prediction: Prediction) -> np.ndarray:
        """(n, L, 2) measured minus predicted spots [m]."""
        return self.measured - prediction.spots

    def rms_error(self, prediction: Prediction) -> float:
        """RMS distance between predicted and measured spots [m]."""
        return float(np.sqrt(np.mean(np.sum(self.errors(prediction) ** 2, axis=-1))))


# ---------------------------------------------------------------- building
def build_scene(rig: Rig, measurements: MeasurementSet, dk: np.ndarray | None = None, *,
                calibrated: Rig | None = None, calibrated_urdf: str | None = None,
                options: SceneOptions | None = None, simulated_seed: int | None = None) -> Scene:
    """Predict every spot the viewer shows.

    Args:
        rig: The nominal rig.
        measurements: The poses and their measured (or simulated) spots.
        dk: (p,) calibrated errors in ``rig.parameters`` order [m, rad].
        calibrated: A rig of the calibrated robot (from a calibrated URDF),
            instead of ``dk``.
        calibrated_urdf: With ``dk``: the calibrated URDF text
            (:func:`calib.model.urdf_writer.calibrated_urdf`), whose visual
            geometry is drawn.
        options: Scene options.
        simulated_seed: The seed, when ``measurements`` were simulated (the
            paper's errors and the setup's noise); captions say so.

    Raises:
        InputError: both ``dk`` and ``calibrated`` are given, ``dk`` without
            ``calibrated_urdf``, or measurements that do not belong to the rig.
    """
    options = options or SceneOptions()
    if dk is not None and calibrated is not None:
        raise InputError("give the calibration either as dk (results) or as a calibrated robot, not both.")
    if dk is not None and calibrated_urdf is None:
        raise InputError("a calibration given as dk needs its URDF text, for the robot's visual geometry.",
                         hint="Pass calibrated_urdf=calib.calibrated_urdf(rig, dk), or calibrated=<the calibrated "
                              "URDF's rig> instead of dk.")
    _check_measurements(measurements, rig)
    nominal = predict("nominal", rig, measurements.q)
    cal = None
    if dk is not None:
        cal = predict("calibrated", rig, measurements.q, dk, urdf=calibrated_urdf)
    elif calibrated is not None:
        _check_measurements(measurements, calibrated)
        cal = predict("calibrated", calibrated, measurements.q)
    preds = (nominal,) if cal is None else (nominal, cal)
    scales = {p.name: options.error_scale or auto_error_scale(measurements.spots - p.spots, rig.screen.size)
              for p in preds}
    simulated = simulated_seed is not None
    source = "simulated" if simulated else str(measurements.source or "measurements")
    return Scene(np.asarray(measurements.q, dtype=float), rig.joint_names, rig.laser_names,
                 np.asarray(measurements.spots, dtype=float), nominal, cal, rig.screen, scales, simulated,
                 source, options, simulated_seed)


def predict(name: str, rig: Rig, q: np.ndarray, dk: np.ndarray | None = None, urdf: str | None = None) -> Prediction:
    """Beams, spots and (when the setup attaches it) the module placement of a model.

    Args:
        name: ``"nominal"`` or ``"calibrated"``.
        rig: The model's rig.
        q: (n, n_joints) joint values.
        dk: (p,) errors applied to the rig [m, rad]; None = zeros.
        urdf: URDF text of the model's robot; None = the rig's URDF file, which must then hold the model.
    """
    dk = np.zeros(len(rig.parameters)) if dk is None else np.asarray(dk, dtype=float)
    if urdf is None:
        if np.any(dk):
            raise InputError("a model with non-zero errors needs its URDF text.", hint="Pass urdf=<calibrated URDF>.")
        urdf = Path(rig.robot.path).read_text(encoding="utf-8")
    sources, directions = rig.beams(q, dk)
    spots = intersect(sources, directions)[1]  # as rig.spots(check=False), without a second forward pass
    return Prediction(name, rig, dk, sources, spots, _module_poses(rig, q, dk), urdf)


def _module_poses(rig: Rig, q: np.ndarray, dk: np.ndarray) -> np.ndarray | None:
    """(n, 4, 4) screen_M_module when the setup (not the URDF) places the module, else None."""
    if not module_is_in_setup(rig):
        return None
    model = rig.pinocchio_model(dk)
    data = model.createData()
    name, module_M_laser = rig.lasers[0]
    frame = model.getFrameId(name)
    laser_M_module = inverse(module_M_laser)
    out = np.empty((len(q), 4, 4))
    for i, qi in enumerate(np.atleast_2d(q)):
        pin.forwardKinematics(model, data, qi)
        out[i] = pin.updateFramePlacement(model, data, frame).homogeneous @ laser_M_module
    return out


def _check_measurements(measurements: MeasurementSet, rig: Rig) -> None:
    if tuple(measurements.joint_names) != rig.joint_names or tuple(measurements.laser_names) != rig.laser_names:
        raise InputError("the measurements do not belong to this rig: joints "
                         f"{', '.join(measurements.joint_names)} and lasers {', '.join(measurements.laser_names)}, "
                         f"where the rig has {', '.join(rig.joint_names)} and {', '.join(rig.laser_names)}.",
                         path=measurements.source)


def auto_error_scale(errors: np.ndarray, screen_size: np.ndarray, fraction: float = 0.15) -> float:
    """The largest of 1, 2, 5, 10, 20, ... that keeps every error line within ``fraction`` of the screen.

    Args:
        errors: (..., 2) spot errors [m].
        screen_size: (2,) width and height of the screen [m].
        fraction: Longest line, as a fraction of the screen's smaller side.
    """
    longest = float(np.max(np.linalg.norm(errors, axis=-1), initial=0.0))
    if longest <= 0:
        return 1.0
    limit = fraction * float(np.min(screen_size)) / longest
    scale = 1.0
    for decade in 10.0 ** np.arange(0, 7):
        for step in (1.0, 2.0, 5.0):
            if step * decade <= limit:
                scale = step * decade
    return scale
