"""The calibration rig: a URDF chain, its tool frames and the selected error parameters (the robot and its
errors), ready to compute the tool frames' placements and their Jacobians.

The instruments are not on the rig: each belongs to its measurement kind (:mod:`calib.measurements.kinds`).
The laser module and the screen of laser spots are :class:`calib.measurements.kinds.laser_screen.LaserScreen`
(the lasers are the rig's tool frames); a tracker's pose, the sockets and the planes are the nuisance
parameters of the kind's observation.

:func:`load_rig` is the one entry point from files. A :class:`Rig` never
changes; :meth:`Rig.with_parameters` returns a new one with another selection.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from calib.errors import FrameNotFound, SetupError, UrdfError, suggest
from calib.model.bundled import mybot_urdf
from calib.model.chain import KinematicModel, Origin, actual_placement, origin_of
from calib.model.parameters import ParameterSet, from_names, select
from calib.model.urdf import Joint, Robot, check_chain, load_robot
from calib.model.setup_file import Setup, load_setup
from calib.model.transforms import ORIGIN_KINDS, rpy_matrix, xyz_rpy_matrix

MODULE_JOINT = "module"
"""Name of the laser module's joint when the setup attaches the module."""
TOOL_JOINT = "tool"
"""Name of the identity fixed origin appended when a measured link hangs from a movable joint (its parameters
``tool.x`` ... ``tool.theta``), and of the fixed link that carries its placement in a written URDF (the calibrated and
the truth URDF, :func:`calib.model.urdf_writer.tool_frame_links`)."""


@dataclass(frozen=True, eq=False)
class Rig:
    """The robot, its chain and its errors: everything needed to place the tool frames of a pose.

    Attributes:
        robot: The parsed URDF.
        setup: The parsed setup.
        chain: URDF joints from the chain's base to its last link (the laser module's own fixed joint last when
            the module is in the URDF; the measured link's otherwise).
        origins: The parameterised joint origins, root first; the last is the fixed joint the tool frames hang
            from (the laser module's, or the measured link's).
        tool_frames: ``(name, last_M_frame)`` per tool frame, (4, 4) each, in the frame of the last origin: the
            lasers of a laser module, or the measured link itself (one identity frame) for the other kinds.
        parameters: The selected error parameters: the layout of ``dk``.
            For ``preset = "auto"`` this is the full six-per-origin model
            until :func:`calib.analysis.auto_selection.resolve_parameters`
            replaces it by its base set (the model layer cannot compute it).
        joints: The actuated joints, in measurement-file column order.
        preset: The setup's preset after defaults: ``"paper"``, ``"full"``,
            ``"custom"`` or ``"auto"``.
    """

    robot: Robot
    setup: Setup
    chain: tuple[Joint, ...]
    origins: tuple[Origin, ...]
    tool_frames: tuple[tuple[str, np.ndarray], ...]
    parameters: ParameterSet
    joints: tuple[Joint, ...]
    _labels: tuple[str, ...] = field(repr=False)
    preset: str = "paper"

    # ------------------------------------------------------------ structure
    @cached_property
    def model(self) -> KinematicModel:
        """The error-augmented model of the selected parameters (nominal placements; universe = the root frame)."""
        return self.model_in(np.eye(4))

    def model_in(self, world_M_root: np.ndarray) -> KinematicModel:
        """A new error-augmented model of the selected parameters whose universe is another frame.

        Args:
            world_M_root: (4, 4) the URDF root in that frame (an instrument's, such as the screen's).
        """
        return KinematicModel(self.origins, self.tool_frames, world_M_root, self.parameters)

    @property
    def base(self) -> str:
        """The link the chain starts from (``[chain] base``, default the URDF root): the frame of every result."""
        return base_link(self.robot, self.setup)

    @property
    def kind(self) -> str:
        """The measurement kind of the setup (``"spots"``, ``"sockets"``, ...)."""
        return self.setup.measurement.kind

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def frame_names(self) -> tuple[str, ...]:
        """The tool frames' names: the lasers, or the measured link."""
        return tuple(name for name, _ in self.tool_frames)

    @property
    def lower(self) -> np.ndarray:
        """(n_joints,) URDF lower limits [rad or m]."""
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        """(n_joints,) URDF upper limits [rad or m]."""
        return np.array([j.upper for j in self.joints])

    @property
    def sampling_ranges(self) -> np.ndarray:
        """(n_joints, 2) sampling range of each joint [rad or m], margin applied."""
        ranges = []
        for j in self.joints:
            lo, hi = self.setup.ranges.get(j.name, (j.lower, j.upper))
            if not (np.isfinite(lo) and np.isfinite(hi)):
                if j.type == "revolute":
                    lo, hi = max(lo, -np.pi), min(hi, np.pi)
                else:
                    raise SetupError(f"joint '{j.name}' has no limits; give its sampling range.",
                                     path=self.setup.path, key=f"sampling.ranges.{j.name}")
            margin = self.setup.min_limit_margin
            if not lo + margin < hi - margin:
                raise SetupError(f"'sampling.min_limit_margin' = {margin:g} leaves nothing of the range "
                                 f"[{lo:g}, {hi:g}] of joint '{j.name}'.", path=self.setup.path,
                                 key="sampling.min_limit_margin",
                                 hint=f"Use a margin below {(hi - lo) / 2:g}, or widen 'sampling.ranges.{j.name}'.")
            ranges.append((lo + margin, hi - margin))
        return np.array(ranges)

    @property
    def is_paper_model(self) -> bool:
        """True for the paper's rig and model: MyBot, lasers l1-l3, the 34 parameters of Table I's errors.

        Only then are the paper's printed figures shown beside ours.
        """
        return (self.robot.name == "mybot" and self.frame_names == ("l1", "l2", "l3") and self.preset == "paper"
                and len(self.parameters) == 34 and all(p.paper_index is not None for p in self.parameters))

    @property
    def origin_joints(self) -> tuple[str, ...]:
        return tuple(o.joint for o in self.origins)

    def with_parameters(self, parameters: ParameterSet) -> "Rig":
        """The same rig with another parameter selection."""
        return Rig(self.robot, self.setup, self.chain, self.origins, self.tool_frames, parameters,
                   self.joints, self._labels, self.preset)

    def selecting(self, parameters: ParameterSet) -> "Rig":
        """:meth:`with_parameters` for a selection among this rig's, its model made from this rig's
        (:meth:`~calib.model.chain.KinematicModel.selecting`: no second Pinocchio model, and the nominal kinematics
        computed here serve it too). A base set's rig from its candidates'."""
        rig = self.with_parameters(parameters)
        rig.__dict__["model"] = self.model.selecting(parameters)  # the cached property, set once here
        return rig

    def parameter_set(self, preset: str, names: tuple[str, ...] = (), error_model: str | None = None) -> ParameterSet:
        """A selection on this chain: ``"paper"``, ``"full"`` (also what ``"auto"`` starts from) or
        ``"custom"`` with ``names``; ``error_model`` None = the preset's default (:func:`error_model_of`). The
        presets leave out the setup's ``[parameters] keep_nominal``."""
        return _preset(preset, names, self.origins, self._labels, self.setup.path,
                       error_model_of(preset, error_model, self.setup.path),
                       self.setup.keep_nominal if preset != "custom" else ())

    # ------------------------------------------------------------ numerics
    def as_dk(self, dk: np.ndarray | None) -> np.ndarray:
        """(p,) ``dk`` as floats, checked against the selection; None = zeros (the nominal robot)."""
        if dk is None:
            return np.zeros(len(self.parameters))
        dk = np.asarray(dk, dtype=float)
        if dk.shape != (len(self.parameters),):
            raise ValueError(f"dk must have shape ({len(self.parameters)},), not {dk.shape}")
        return dk

    def as_q(self, q: np.ndarray) -> np.ndarray:
        """(n, n_joints) joint values as floats, one pose promoted to one row; the shape checked."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if q.ndim != 2 or q.shape[1] != len(self.joints):
            raise ValueError(f"q must have shape (n, {len(self.joints)}), not {np.shape(q)}")
        return q

    # ------------------------------------------------------------ perturbed robot
    def actual_origins(self, dk: np.ndarray | None = None) -> np.ndarray:
        """(n_origins, 6) nominal plus error of every origin parameter [m, rad] (the ``"euler"`` reading)."""
        return np.array([o.nominal for o in self.origins]) + self.parameters.offsets(self.as_dk(dk))

    def actual_placements(self, dk: np.ndarray | None = None) -> np.ndarray:
        """(n_origins, 4, 4) every origin of the actual robot, in the selection's error model."""
        offsets = self.parameters.offsets(self.as_dk(dk))
        return np.array([actual_placement(o, off, self.parameters.error_model)
                         for o, off in zip(self.origins, offsets)])

    def perturbed_model(self, dk: np.ndarray | None = None, world_M_root: np.ndarray | None = None
                        ) -> KinematicModel:
        """A model of the actual robot, with ``dk`` folded into its placements.

        The nominal model is not touched: this builds a new one, with no
        virtual joints, whose configuration is the joint values alone.

        Args:
            dk: (p,) errors of the selected parameters [m, rad]; None = nominal.
            world_M_root: (4, 4) the URDF root in the model's universe; None = the root itself.
        """
        empty = ParameterSet((), len(self.origins), self.parameters.error_model)
        world_M_root = np.eye(4) if world_M_root is None else world_M_root
        return KinematicModel(self.origins, self.tool_frames, world_M_root, empty,
                              offsets=self.parameters.offsets(self.as_dk(dk)))

    def pinocchio_model(self, dk: np.ndarray | None = None) -> pin.Model:
        """The plain ``pin.Model`` of the actual robot (universe = the URDF root frame)."""
        return self.perturbed_model(dk).model


# ---------------------------------------------------------------- building
def default_setup_path(urdf: str | Path) -> Path:
    """The setup beside a URDF: same stem, ``.toml``."""
    return Path(urdf).with_suffix(".toml")


def load_rig(urdf: str | Path, setup: str | Path | Setup | None = None) -> Rig:
    """Build a :class:`Rig` from a URDF and its setup file.

    Args:
        urdf: The URDF file.
        setup: A setup file, an already parsed :class:`Setup`, or None for the
            ``.toml`` beside the URDF with the same stem.

    Raises:
        InputError: (a subclass) for any problem with either file.
    """
    robot = load_robot(urdf)
    if setup is None:
        setup = default_setup_path(urdf)
    if not isinstance(setup, Setup):
        setup = load_setup(setup)
    return build_rig(robot, setup)


def build_rig(robot: Robot, setup: Setup) -> Rig:
    """Combine a parsed URDF and a parsed setup; check that they fit together.

    Whether the laser spots' screen is reachable is the instrument's check
    (:func:`calib.measurements.kinds.laser_screen.laser_screen`).

    Raises:
        SetupError: the setup names several measurement sets (build one rig per set with
            :meth:`~calib.model.setup_file.Setup.for_set`, or :func:`calib.measurements.stack.build_stack`).
        InputError: (a subclass) a frame the setup names is missing or not on a
            path from the root, or a joint on the chain is refused.
    """
    if len(setup.set_names) > 1:
        raise SetupError(f"this needs one measurement set; the setup names {len(setup.set_names)} "
                         f"({', '.join(setup.set_names)}).", path=setup.path, key="measurement",
                         hint="calib run, simulate and analyze take them all (--measurements NAME=FILE per set, "
                              "docs/fusion.md); in Python, build_rig(robot, setup.for_set(NAME)) or "
                              "calib.measurements.stack.build_stack(robot, setup).")
    if not setup.measurement.instrument:  # the set names its measured link: no module, no screen
        return _build_tool_rig(robot, setup)
    spec = setup.module
    base = setup.chain.base
    if spec.frame is not None:
        path = robot.path_between(base, spec.frame, key="module.frame", setup_path=setup.path)
        chain = tuple(j for j, _ in path)
        if not chain or chain[-1].type != "fixed" or path[-1][1]:
            raise SetupError(f"'module.frame' = '{spec.frame}' must be a link whose parent joint is fixed (the laser "
                             "module's own joint).", path=setup.path, key="module.frame")
        module_link = chain[-1].child
        lasers = tuple((name, _fixed_below(robot, module_link, name, setup)) for name in spec.lasers)
        module_origin = chain[-1].origin
        module_joint = chain[-1].name
        arm, path = chain[:-1], path[:-1]
    else:
        path = robot.path_between(base, spec.mount, key="module.mount", setup_path=setup.path)
        arm = tuple(j for j, _ in path)
        module_origin = xyz_rpy_matrix(spec.xyz, spec.rpy)
        module_joint = MODULE_JOINT
        lasers = tuple((name, _rotation(rpy)) for name, rpy in zip(spec.lasers, spec.laser_rpy))
        chain = arm
    check_chain(arm, robot)
    origins = tuple(origin_of(j.name, j.origin, j.type, j.axis, reversed=up) for j, up in path)
    origins += (origin_of(module_joint, module_origin, "fixed", np.zeros(3)),)
    joints = tuple(j for j in arm if j.movable)
    if not joints:
        raise UrdfError("no revolute or prismatic joint between the root and the laser module.", path=robot.path)
    _check_ranges(setup, joints)
    labels = _labels(origins, joints, last="LM")
    preset = default_preset(robot, setup)
    parameters = _preset(preset if preset != "auto" else "full", setup.estimate, origins, labels, setup.path,
                         error_model_of(preset, setup.error_model, setup.path), setup.keep_nominal)
    _check_kept_priors(setup, origins)
    rig = Rig(robot, setup, chain, origins, lasers, parameters, joints, labels, preset)
    rig.sampling_ranges  # noqa: B018 - checked now: the laser spots sample poses to reach the screen
    return rig


def base_link(robot: Robot, setup: Setup) -> str:
    """The link the chain starts from: ``[chain] base``, or the URDF root."""
    return setup.chain.base if setup.chain.base is not None else robot.root


def _check_ranges(setup: Setup, joints: tuple[Joint, ...]) -> None:
    by_name = {j.name: j for j in joints}
    for name, (lo, hi) in setup.ranges.items():
        if name not in by_name:
            raise SetupError(f"'sampling.ranges.{name}' names a joint that is not an actuated joint of the chain."
                             f"{suggest(name, by_name)}", path=setup.path, key=f"sampling.ranges.{name}",
                             hint=f"Actuated joints: {', '.join(j.name for j in joints)}.")
        j = by_name[name]
        if lo < j.lower - 1e-9 or hi > j.upper + 1e-9:
            raise SetupError(f"'sampling.ranges.{name}' = [{lo:g}, {hi:g}] goes beyond the URDF limits "
                             f"[{j.lower:g}, {j.upper:g}] of joint '{name}'.", path=setup.path,
                             key=f"sampling.ranges.{name}", hint="Sample within the limits (radians or metres).")


def _build_tool_rig(robot: Robot, setup: Setup) -> Rig:
    """A rig whose chain ends at the measurement's link (a ball, a marker carrier, a tool flange).

    The link's own fixed joint is the chain's last origin; when the link hangs
    from a movable joint, an identity fixed origin named :data:`TOOL_JOINT` is
    appended. The one tool frame is the link frame itself.
    """
    spec = setup.measurement
    path = robot.path_between(setup.chain.base, spec.link, key=spec.link_key, setup_path=setup.path)
    chain = tuple(j for j, _ in path)
    check_chain(chain, robot)
    origins = tuple(origin_of(j.name, j.origin, j.type, j.axis, reversed=up) for j, up in path)
    if not path or path[-1][0].type != "fixed" or path[-1][1]:
        if TOOL_JOINT in robot.joints or TOOL_JOINT in robot.links:
            raise UrdfError(f"'{spec.link}' hangs from a movable joint, so the chain appends a fixed origin named "
                            f"'{TOOL_JOINT}' after it, and the URDF already has a link or joint '{TOOL_JOINT}'.",
                            path=robot.path, hint=f"Rename the URDF's '{TOOL_JOINT}', or measure a link whose own "
                                                  "joint is fixed (add one to the URDF).")
        origins += (origin_of(TOOL_JOINT, np.eye(4), "fixed", np.zeros(3)),)
    joints = tuple(j for j in chain if j.movable)
    if not joints:
        raise UrdfError(f"no revolute or prismatic joint between '{base_link(robot, setup)}' and '{spec.link}'.",
                        path=robot.path)
    _check_ranges(setup, joints)
    labels = _labels(origins, joints)
    preset = default_preset(robot, setup)
    parameters = _preset(preset if preset != "auto" else "full", setup.estimate, origins, labels, setup.path,
                         error_model_of(preset, setup.error_model, setup.path), setup.keep_nominal)
    _check_kept_priors(setup, origins)
    return Rig(robot, setup, chain, origins, ((spec.link, np.eye(4)),), parameters, joints, labels, preset)


def _fixed_below(robot: Robot, module_link: str, name: str, setup: Setup) -> np.ndarray:
    """module_M_laser for a laser link that hangs below the module through fixed joints."""
    if name not in robot.links:
        raise FrameNotFound(name, robot.links, robot.links, urdf=robot.path, path=setup.path, key="module.lasers")
    chain = robot.chain(name)
    links = [j.parent for j in chain]
    if module_link not in links:
        raise SetupError(f"laser '{name}' is not below the module link '{module_link}'.", path=setup.path,
                         key="module.lasers")
    M = np.eye(4)
    for joint in chain[links.index(module_link):]:
        if joint.type != "fixed":
            raise SetupError(f"laser '{name}' hangs below the module through the movable joint '{joint.name}'.",
                             path=setup.path, key="module.lasers")
        M = M @ joint.origin
    return M


def _rotation(rpy: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = rpy_matrix(rpy)
    return M


def _labels(origins: tuple[Origin, ...], joints: tuple[Joint, ...], last: str | None = None) -> tuple[str, ...]:
    """Short labels for symbols: actuated joints numbered from 1, fixed joints by name, the last origin ``last``
    when given (the laser module's 'LM')."""
    number = {j.name: str(i + 1) for i, j in enumerate(joints)}
    labels = [number.get(o.joint, o.joint) for o in origins]
    if last is not None:
        labels[-1] = last
    return tuple(labels)


def default_preset(robot: Robot, setup: Setup) -> str:
    """The setup's preset, or its default: ``"paper"`` for the embedded MyBot, ``"auto"`` for any other URDF."""
    if setup.preset is not None:
        return setup.preset
    mybot = robot.path is not None and Path(robot.path).resolve() == mybot_urdf().resolve()
    return "paper" if mybot else "auto"


def error_model_of(preset: str, error_model: str | None, path: Path | None = None) -> str:
    """The error model of a preset: ``"euler"`` for ``"paper"`` (always) and, by default, ``"custom"``;
    ``"local"`` by default for ``"full"`` and ``"auto"``.

    Raises:
        SetupError: ``"local"`` asked with ``preset = "paper"`` (the paper's rule is defined in its Euler angles).
    """
    if preset == "paper":
        if error_model == "local":
            raise SetupError("'parameters.error_model' = \"local\" does not go with preset = \"paper\": the paper's "
                             "parameters are its additive Euler angles.", path=path, key="parameters.error_model",
                             hint='Use preset = "auto" (local, gimbal-free) or drop error_model.')
        return "euler"
    if error_model is not None:
        return error_model
    return "euler" if preset == "custom" else "local"


def _preset(preset: str, names: tuple[str, ...], origins: tuple[Origin, ...], labels: tuple[str, ...],
            path: Path | None, error_model: str = "euler", keep_nominal: tuple[str, ...] = ()) -> ParameterSet:
    """The preset's selection on the chain, less the candidates ``keep_nominal`` names (:func:`_kept`)."""
    chosen = _preset_selection(preset, names, origins, labels, path, error_model)
    if not keep_nominal:
        return chosen
    kept = _kept(keep_nominal, [o.joint for o in origins], path)
    return ParameterSet(tuple(p for p in chosen if p.name not in kept), chosen.n_origins, chosen.error_model)


def _check_kept_priors(setup, origins: tuple[Origin, ...]) -> None:
    """Refuse a ``[prior.sigma]`` override of a parameter that ``[parameters] keep_nominal`` keeps at the URDF's value.

    Raises:
        SetupError: naming the override's key (the two keys of one setup contradict each other: one says the
            parameter is estimated with that prior, the other that it is not estimated).
    """
    if not setup.keep_nominal or not setup.prior.overrides:
        return
    kept = _kept(setup.keep_nominal, [o.joint for o in origins], setup.path)
    both = [name for name in setup.prior.overrides if name in kept]
    if both:
        raise SetupError(f"'prior.sigma.{both[0]}' gives a prior to a parameter that parameters.keep_nominal keeps at "
                         "the URDF's value" + (f" (and so do {', '.join(both[1:])})" if len(both) > 1 else "") + ".",
                         path=setup.path, key=f"prior.sigma.{both[0]}",
                         hint="Remove it from keep_nominal to estimate it with that prior, or remove the override.")


def _kept(names: tuple[str, ...], joints: list[str], path: Path | None) -> set[str]:
    """The parameter names of ``[parameters] keep_nominal`` (``<joint>.xyz``: the three translations).

    Raises:
        SetupError: a name that is no candidate of the chain (with the closest ones).
    """
    known = [f"{j}.{k}" for j in joints for k in ORIGIN_KINDS]
    out = set()
    for name in names:
        joint, _, kind = name.rpartition(".")
        expanded = [f"{joint}.{axis}" for axis in "xyz"] if kind == "xyz" else [name]
        for each in expanded:
            if each not in known:
                raise SetupError(f"'{name}' in parameters.keep_nominal is not a parameter of this chain."
                                 f"{suggest(name, known + [f'{j}.xyz' for j in joints])}", path=path,
                                 key="parameters.keep_nominal",
                                 hint=f"Names are <joint>.<kind> with kind x, y, z, alpha, beta or theta, or "
                                      f"<joint>.xyz; joints on the chain: {', '.join(joints)}.")
            out.add(each)
    return out


def _preset_selection(preset: str, names: tuple[str, ...], origins: tuple[Origin, ...], labels: tuple[str, ...],
                      path: Path | None, error_model: str) -> ParameterSet:
    joints = [o.joint for o in origins]
    if preset == "custom":
        try:
            return from_names(names, joints, labels, error_model)
        except KeyError as e:
            bad = e.args[0]
            known = [f"{j}.{k}" for j in joints for k in ORIGIN_KINDS]
            raise SetupError(f"'{bad}' is not a parameter of this chain.{suggest(bad, known)}", path=path,
                             key="parameters.estimate",
                             hint=f"Names are <joint>.<kind> with kind x, y, z, alpha, beta or theta; joints on the "
                                  f"chain: {', '.join(joints)}.") from e
        except ValueError as e:
            raise SetupError(str(e), path=path, key="parameters.estimate") from e
    if preset in ("full", "auto"):
        kinds = [ORIGIN_KINDS] * len(origins)
        return select(joints, kinds, labels, error_model=error_model)
    first = next(i for i, o in enumerate(origins) if o.motion != "fixed")
    kinds = []
    for i, o in enumerate(origins):
        if i == first or i == len(origins) - 1:
            kinds.append(("x", "z", "alpha", "beta", "theta"))
        elif o.motion != "fixed" and i > first:
            kinds.append(("x", "z", "alpha", "theta"))
        else:
            kinds.append(())
    return select(joints, kinds, labels, paper=True)


def tool_is_appended(rig: Rig) -> bool:
    """True when the measured link hangs from a movable joint and the chain ends at the appended :data:`TOOL_JOINT`
    origin (no URDF joint carries its errors)."""
    return rig.origins[-1].joint == TOOL_JOINT and TOOL_JOINT not in rig.robot.joints


def module_is_in_setup(rig: Rig) -> bool:
    """True when the setup (not the URDF) places the laser module."""
    return rig.origins[-1].joint == MODULE_JOINT
