"""A starter setup for any URDF: a three-beam module on a mount link and a screen the beams reach.

:func:`starter_setup` is what ``calib init`` writes:

* **The module** is fixed to the mount link, :attr:`StarterOptions.offset`
  along the link's approach axis, its z axis along that axis, with MyBot's
  three beams (``rot(x, -30°)``, ``rot(y, -30°)``, ``rot(x, +30°)`` in the
  module frame). The approach axis is what the URDF says beyond the mount:
  the principal axis of the mount frame along which the farthest link below
  it lies (a tool frame, a gripper's fingertips); without such links, the
  principal axis closest to the last movable joint's axis, pointing away from
  the arm (:func:`approach_axis`); or the one given.
* **The screen** is a plane in front of the sampled workspace. Poses are drawn
  uniformly within the joint ranges; for each of 36 candidate normals
  (azimuth every 30°, elevation −30°, 0°, +30° in the root frame), the plane
  sits :attr:`StarterOptions.standoff` beyond the farthest laser origin along
  the normal, and the candidate is scored by the poses whose every beam meets
  it within the incidence limit (less a 5° margin). The best one is kept, and
  its area is the box holding the central 96 % of those poses' spots along
  each axis (at most :attr:`StarterOptions.max_size`).
* ``[parameters] preset = "auto"``, the paper's camera noise (uniform ±2 mm).

Poses drawn uniformly point the flange everywhere, so only a part of them can
face any one plane: :attr:`StarterSetup.measurable_fraction` is the share of
uniform draws that are measurable, :attr:`StarterSetup.coverage` the share of
the poses facing the screen whose spots all land inside its area.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.errors import InputError
from calib.measurements.kinds.laser_screen import LaserScreen, laser_screen, screen_of
from calib.model.rig import Rig, build_rig
from calib.model.setup_file import ChainSpec, ModuleSpec, Setup, ScreenSpec, parse_setup_text
from calib.model.transforms import matrix_rpy
from calib.model.urdf import Robot

AXES = {"x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
        "z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0)}
"""The ``--axis`` choices: a principal axis of the mount link's frame."""
_MODULE_RPY = {"x": (0.0, math.pi / 2, 0.0), "-x": (0.0, -math.pi / 2, 0.0), "y": (-math.pi / 2, 0.0, 0.0),
               "-y": (math.pi / 2, 0.0, 0.0), "z": (0.0, 0.0, 0.0), "-z": (math.pi, 0.0, 0.0)}
"""Module orientation (URDF rpy) that turns the module's z axis onto each approach axis."""
LASER_RPY = ((-math.pi / 6, 0.0, 0.0), (0.0, -math.pi / 6, 0.0), (math.pi / 6, 0.0, 0.0))
"""MyBot's three beams (eq. 4): rot(x, -30°), rot(y, -30°), rot(x, +30°)."""


@dataclass(frozen=True)
class StarterOptions:
    """How :func:`starter_setup` places the module and the screen.

    Attributes:
        axis: Approach axis of the mount link (``x``, ``-x``, ``y``, ``-y``, ``z``, ``-z``); None = detected.
        offset: Module origin along the approach axis from the mount frame [m].
        standoff: Distance from the farthest sampled laser origin to the screen plane [m].
        max_incidence_deg: The screen's incidence limit [deg].
        max_size: Largest side of the measurable area [m].
        samples: Uniform pose draws of the workspace.
        seed: Seed of those draws.
        base: The link the chain starts from (``[chain] base``); None = the URDF root.
    """

    axis: str | None = None
    offset: float = 0.05
    standoff: float = 0.25
    max_incidence_deg: float = 60.0
    max_size: float = 4.0
    samples: int = 2000
    seed: int = 0
    base: str | None = None

    def __post_init__(self) -> None:
        if self.axis is not None and self.axis not in AXES:
            raise InputError(f"--axis must be one of {', '.join(AXES)}, not '{self.axis}'.", key="--axis")
        if not (self.standoff > 0 and self.max_size > 0 and self.samples >= 50 and 0 < self.max_incidence_deg < 90):
            raise InputError("standoff and max_size must be positive, samples at least 50 and the incidence limit "
                             "between 0 and 90 degrees.")


@dataclass(frozen=True)
class StarterSetup:
    """A starter setup and what it achieves.

    Attributes:
        text: The commented TOML.
        setup: It, parsed.
        rig: The rig it gives (``preset = "auto"``: the full model until resolved).
        axis: The approach axis used.
        axis_detected: True when detected, False when given.
        axis_how: How the axis was chosen, for messages (``"detected from the links beyond the mount"``,
            ``"detected from the last joint's axis"``, ``"given with --axis"``, ...).
        measurable_fraction: Share of uniform pose draws that are measurable (0 to 1).
        coverage: Share of the draws whose beams all face the screen that land inside its area.
    """

    text: str
    setup: Setup
    rig: Rig
    axis: str
    axis_detected: bool
    measurable_fraction: float
    coverage: float
    axis_how: str = ""


BEYOND_MIN_DISTANCE = 0.01
"""[m] The farthest link below the mount must be at least this far from it to give the approach axis."""
BEYOND_MIN_ALIGNMENT = 0.7
"""Share of that link's distance that must lie along one principal axis (cos 45.6°)."""


def approach_axis(robot: Robot, mount: str) -> str:
    """The mount frame's approach axis: where the tool is, as the URDF says (:func:`detect_axis`)."""
    return detect_axis(robot, mount)[0]


def detect_axis(robot: Robot, mount: str) -> tuple[str, str]:
    """The mount frame's approach axis and how it was found.

    First what the URDF says beyond the mount: the links below it (a tool
    frame, a force sensor, a gripper and its fingertips), placed at the zero
    configuration. The farthest of them, if at least
    :data:`BEYOND_MIN_DISTANCE` away and mostly (:data:`BEYOND_MIN_ALIGNMENT`)
    along one principal axis, gives that axis, signed towards it (TALOS's
    gripper hangs along ``-z`` of ``arm_left_7_link``). Otherwise the mount
    frame's principal axis along the last movable joint's axis, pointing away
    from the arm; ``z`` when that axis is not a principal one.

    Returns:
        ``(axis, how)``: one of :data:`AXES`, and a phrase for messages.

    Raises:
        FrameNotFound: ``mount`` is not a link or joint of the URDF.
    """
    chain = robot.chain(mount, key="--mount")
    beyond = _beyond_axis(robot, chain[-1].child if chain else robot.root)
    if beyond is not None:
        return beyond, "detected from the links beyond the mount"
    return _last_joint_axis(chain), "detected from the last joint's axis"


def _beyond_axis(robot: Robot, mount_link: str) -> str | None:
    """The signed principal axis towards the farthest link below ``mount_link``, or None."""
    children: dict[str, list] = {}
    for joint in robot.joints.values():
        children.setdefault(joint.parent, []).append(joint)
    far, stack = np.zeros(3), [(mount_link, np.eye(4))]
    while stack:  # every link below the mount, at the zero configuration
        link, M = stack.pop()
        for joint in children.get(link, ()):
            child_M = M @ joint.origin
            if np.linalg.norm(child_M[:3, 3]) > np.linalg.norm(far):
                far = child_M[:3, 3]
            stack.append((joint.child, child_M))
    k = int(np.argmax(np.abs(far)))
    if np.linalg.norm(far) < BEYOND_MIN_DISTANCE or abs(far[k]) < BEYOND_MIN_ALIGNMENT * np.linalg.norm(far):
        return None
    return ("" if far[k] > 0 else "-") + "xyz"[k]


def _last_joint_axis(chain) -> str:
    """The mount frame's principal axis along the last movable joint's axis, pointing away from the arm."""
    placements, M = [], np.eye(4)
    for joint in chain:  # the zero configuration: every motion is the identity
        M = M @ joint.origin
        placements.append(M)
    movable = [i for i, j in enumerate(chain) if j.movable]
    if not movable:
        return "z"
    mount_M = placements[-1]
    last = movable[-1]
    axis_m = mount_M[:3, :3].T @ placements[last][:3, :3] @ chain[last].axis
    k = int(np.argmax(np.abs(axis_m)))
    if abs(axis_m[k]) < 0.99:
        return "z"
    for i in reversed(movable):
        away = mount_M[:3, :3].T @ (mount_M[:3, 3] - placements[i][:3, 3])
        if abs(away[k]) > 1e-4:
            return ("" if away[k] > 0 else "-") + "xyz"[k]
    return "xyz"[k]


def starter_setup(robot: Robot, mount: str, options: StarterOptions = StarterOptions(),
                  path: Path | None = None) -> StarterSetup:
    """A setup with the default module on ``mount`` and a screen fitted in front of the workspace.

    Args:
        robot: The parsed URDF.
        mount: The link the module is fixed to.
        options: Placement options.
        path: Where the setup will be written (for messages of the parsed setup).

    Raises:
        InputError: ``mount`` is unknown or not on a chain with a movable joint.
    """
    detected = options.axis is None
    axis, how = detect_axis(robot, mount) if detected else (options.axis, "given with --axis")
    module = ModuleSpec(frame=None, mount=mount, lasers=("l1", "l2", "l3"),
                        xyz=options.offset * np.array(AXES[axis]), rpy=np.array(_MODULE_RPY[axis]),
                        laser_rpy=np.array(LASER_RPY))
    provisional = Setup(path=path, module=module, preset="auto", chain=ChainSpec(base=options.base),
                        screen=ScreenSpec(np.zeros(3), np.zeros(3), np.zeros(2), np.ones(2), options.max_incidence_deg))
    workspace = build_rig(robot, provisional)
    rng = np.random.default_rng(options.seed)
    ranges = workspace.sampling_ranges
    q = rng.uniform(ranges[:, 0], ranges[:, 1], (options.samples, len(ranges)))
    p_root, z_root = LaserScreen(workspace, screen_of(workspace)).beams(q)  # the provisional screen: the root frame
    screen = _fit_screen(p_root, z_root, options)
    text = _toml(robot, module, axis, how, screen, options)
    setup = parse_setup_text(text, path)
    rig = build_rig(robot, setup)
    instrument = laser_screen(rig)  # checks that the fitted screen is reachable
    q_check = rng.uniform(ranges[:, 0], ranges[:, 1], (options.samples, len(ranges)))
    measurable = instrument.measurable(q_check)
    p, z = instrument.beams(q_check)
    facing = np.all(np.abs(z[..., 0]) >= math.cos(math.radians(options.max_incidence_deg)), axis=1) & \
        np.all(-p[..., 0] / np.where(z[..., 0] == 0, 1e-12, z[..., 0]) > 0, axis=1)
    coverage = float(measurable.sum() / max(facing.sum(), 1))
    return StarterSetup(text=text, setup=setup, rig=rig, axis=axis, axis_detected=detected,
                        measurable_fraction=float(measurable.mean()), coverage=coverage, axis_how=how)


def _fit_screen(p: np.ndarray, z: np.ndarray, options: StarterOptions) -> ScreenSpec:
    """The best candidate plane for beams (n, L, 3) from origins (n, L, 3), root frame (module docstring)."""
    cos_limit = math.cos(math.radians(max(options.max_incidence_deg - 5.0, 1.0)))
    best = None
    for elevation in np.deg2rad([0.0, 30.0, -30.0]):
        for azimuth in np.deg2rad(np.arange(0.0, 360.0, 30.0)):
            n = np.array([math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth),
                          math.sin(elevation)])
            facing = np.all(z @ n >= cos_limit, axis=1)
            if best is None or facing.sum() > best[1].sum():
                best = (n, facing)
    n, facing = best
    offset = float(np.max(p @ n)) + options.standoff
    x_s = -n  # the screen's normal points back at the robot
    up = np.array([0.0, 0.0, 1.0])
    z_s = up - (up @ x_s) * x_s
    z_s /= np.linalg.norm(z_s)
    R = np.column_stack([x_s, np.cross(z_s, x_s), z_s])
    origin = offset * n
    if facing.sum() < 10:
        return ScreenSpec(origin, matrix_rpy(R), np.zeros(2), np.full(2, options.max_size), options.max_incidence_deg)
    pf, zf = p[facing], z[facing]
    k = (offset - pf @ n) / (zf @ n)
    spots = (pf + k[..., None] * zf - origin) @ R  # (m, L, 3) in the screen frame; x = 0
    yz = spots[..., 1:].reshape(-1, 2)
    lo, hi = np.percentile(yz, 2.0, axis=0), np.percentile(yz, 98.0, axis=0)
    size = np.clip(hi - lo, 0.2, options.max_size)
    return ScreenSpec(origin, matrix_rpy(R), (lo + hi) / 2, size, options.max_incidence_deg)


def _floats(values, digits: int | None = None) -> str:
    """A TOML list; full precision by default (an exact pi/2 stays exact), round-off below 1e-12 written as 0."""
    out = []
    for v in values:
        v = 0.0 if abs(v) < 1e-12 else float(v)
        out.append(repr(round(v, digits) if digits is not None else v))
    return "[" + ", ".join(out) + "]"


def _line(key: str, value: str, comment: str) -> str:
    """``key = value`` with its comment in column 46."""
    return f"{f'{key} = {value}':<45} # {comment}"


def _toml(robot: Robot, module: ModuleSpec, axis: str, how: str, screen: ScreenSpec,
          options: StarterOptions) -> str:
    """The commented setup TOML (every key is documented in docs/setup.md)."""
    lasers = ",\n             ".join(_floats(r) for r in module.laser_rpy)
    lines = [
        f"# Starter setup written by `calib init` for {robot.path.name if robot.path else robot.name}.",
        "# Every key is documented in docs/setup.md. Units: m and rad unless a key says otherwise.",
        "# Measure the real module and screen placements and put them here before calibrating a real robot.",
        f'description = "{robot.name}: three-beam laser module on {module.mount}, screen fitted in front of the '
        'workspace"', "", "[module]",
        _line("mount", f'"{module.mount}"', "the link the module is fixed to"),
        _line("xyz", _floats(module.xyz), f"[m] {options.offset:g} m along the approach axis {axis} ({how})"),
        _line("rpy", _floats(module.rpy), f"[rad] turns the module's z axis onto {axis}"),
        _line("lasers", '["l1", "l2", "l3"]', "the beams are the z axes of their frames"),
        f"laser_rpy = [{lasers}]   # [rad] rot(x, -30 deg), rot(y, -30 deg), rot(x, +30 deg)", "", "[screen]",
        _line("xyz", _floats(screen.xyz, 4), f"[m] in the {'URDF root' if options.base is None else options.base} frame, {options.standoff:g} m beyond the workspace"),
        _line("rpy", _floats(screen.rpy), "[rad] the screen is the plane x = 0; x points back at the robot"),
        _line("center", _floats(screen.center, 4), "[m] (y, z) centre of the area the camera sees"),
        _line("size", _floats(screen.size, 4), "[m] width (y) and height (z) of that area"),
        _line("max_incidence_deg", f"{screen.max_incidence_deg:g}", "[deg] steeper beams are not measured"), "",
        "[parameters]",
        _line("preset", '"auto"', "identifiable base set of the full, gimbal-free model (docs/setup.md)"), "",
        "[noise]",
        _line("model", '"uniform"', "camera noise per spot coordinate, as in the paper"),
        _line("half_width", "0.002", "[m]"),
    ]
    if options.base is not None:
        lines += ["", "[chain]", _line("base", f'"{options.base}"', "the chain starts here; every frame is this link's")]
    return "\n".join(lines) + "\n"


__all__ = ["AXES", "StarterOptions", "StarterSetup", "approach_axis", "detect_axis", "starter_setup"]
