"""Loading a URDF and extracting the serial chain that carries the laser module.

The URDF is read once with yourdfpy (for its structure, and later for writing
the calibrated copy). Everything downstream works on :class:`Joint` records of
the chain from the URDF root to one link, so any serial-chain URDF works.
"""

from __future__ import annotations

import contextlib
import io
import logging
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yourdfpy
from lxml import etree

from calib.errors import FrameNotFound, UrdfError, suggest
from calib.model.urdf_checks import check_structure, missing_meshes, parse_xml

log = logging.getLogger(__name__)

MOVABLE = ("revolute", "prismatic")


@dataclass(frozen=True, eq=False)
class Joint:
    """One URDF joint, as the calibration sees it.

    Attributes:
        name: URDF joint name.
        type: ``"revolute"``, ``"prismatic"`` or ``"fixed"`` (a URDF
            ``continuous`` joint is a revolute one with infinite limits).
        parent: Parent link name.
        child: Child link name.
        origin: (4, 4) placement of the joint frame in the parent link frame.
        axis: (3,) unit motion axis in the joint frame.
        lower: Lower limit [rad] or [m]; ``-inf`` when unbounded.
        upper: Upper limit [rad] or [m]; ``+inf`` when unbounded.
        continuous: True for a URDF ``continuous`` joint.
    """

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float = -np.inf
    upper: float = np.inf
    continuous: bool = False

    @property
    def movable(self) -> bool:
        """True for a joint with a coordinate (revolute or prismatic)."""
        return self.type in MOVABLE


@dataclass(frozen=True, eq=False)
class Robot:
    """A parsed URDF.

    Attributes:
        name: The URDF robot name.
        path: The file it was read from.
        root: Name of the root link.
        joints: Every joint by name, in file order.
        links: Every link name, in file order.
        urdf: The yourdfpy object, kept for writing a calibrated copy. Never mutated.
        roots: The root link of every tree, the largest first; more than one
            only for a URDF whose links are not all connected.
        missing_meshes: Mesh files the URDF references that do not exist.
        lines: ``{link or joint name: line}`` in the file, for messages.
    """

    name: str
    path: Path | None
    root: str
    joints: dict[str, Joint]
    links: tuple[str, ...]
    urdf: yourdfpy.URDF = field(repr=False)
    roots: tuple[str, ...] = ()
    missing_meshes: tuple[str, ...] = ()
    lines: dict[str, int] = field(default_factory=dict, repr=False)

    @property
    def frames(self) -> tuple[str, ...]:
        """Names that can be used as frames: links, then joints."""
        return self.links + tuple(self.joints)

    def chain(self, link: str, *, key: str | None = None, setup_path: Path | None = None) -> tuple[Joint, ...]:
        """The joints from the root to ``link``, root first.

        Args:
            link: A link name, or a joint name (its child link is used).
            key: Setup key that named the link, for error messages.
            setup_path: Setup file that named the link, for error messages.

        Raises:
            FrameNotFound: ``link`` is neither a link nor a joint.
            UrdfError: a joint on the chain is of an unsupported kind.
        """
        if link in self.joints and link not in self.links:
            link = self.joints[link].child
        if link not in self.links:
            raise FrameNotFound(link, self.frames, path=setup_path, key=key)
        by_child = {j.child: j for j in self.joints.values()}
        chain: list[Joint] = []
        target = link
        while link != self.root:
            joint = by_child.get(link)
            if joint is None:  # ``link`` is the root of another tree
                where = f"'{target}' hangs from '{link}'" if link != target else f"'{target}' is the root of a tree"
                raise UrdfError(f"no path from the root link '{self.root}' to '{target}': {where} "
                                f"that no joint attaches to the rest of the robot (the URDF has "
                                f"{len(self.roots)} unconnected trees, rooted at {', '.join(self.roots)}).",
                                path=self.path, key=key, hint=f"Add a joint whose child is '{link}' and whose parent is a "
                                f"link of the arm (for a laser module: a fixed joint from the flange).")
            chain.append(joint)
            link = joint.parent
        return tuple(reversed(chain))


def load_robot(path: str | Path) -> Robot:
    """Read a URDF file.

    The calibration never loads meshes. A mesh file that the URDF references
    but that does not exist is logged as one warning (``logging``) and listed
    in :attr:`Robot.missing_meshes`; the robot loads without those visuals. A
    ``<robot>`` without a name loads under the file's stem, with a warning.

    Args:
        path: The ``.urdf`` file.

    Raises:
        UrdfError: the file is missing, unreadable, empty or not well-formed
            XML, is not a URDF tree (with the line of the offending element),
            or has a joint kind the calibration refuses.
    """
    path = Path(path)
    root = parse_xml(path)
    lines = check_structure(root, path)
    robot = _robot_from_urdf(_yourdfpy(root, path), path, lines)
    missing = missing_meshes(root, path)
    if missing:
        shown = ", ".join(f"'{name}' (line {line})" for name, line in missing[:3])
        more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        log.warning("%s: %d mesh file%s not found: %s%s. The robot is loaded without them; the calibration "
                    "does not use meshes, but a 3-D view will miss those visuals.", path, len(missing),
                    "s" if len(missing) > 1 else "", shown, more)
    return replace(robot, missing_meshes=tuple(name for name, _ in missing))


def _yourdfpy(root, path: Path) -> yourdfpy.URDF:
    """The yourdfpy object of a checked tree (no meshes, no scene graph)."""
    source: str | io.BytesIO = str(path)
    if not root.get("name"):  # some exporters omit it (example-robot-data's ur3.urdf); yourdfpy needs one
        log.warning("%s:%d: the <robot> element has no 'name' attribute; using '%s'.", path, root.sourceline,
                    path.stem)
        root.set("name", path.stem)
        source = io.BytesIO(etree.tostring(root))
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            return yourdfpy.URDF.load(source, mesh_dir=str(path.parent), build_scene_graph=False,
                                      load_meshes=False, build_collision_scene_graph=False,
                                      load_collision_meshes=False)
    except Exception as e:  # yourdfpy raises many kinds; all are bad input here
        raise UrdfError(f"not a valid URDF: {type(e).__name__}: {e}.", path=path) from e


def _robot_from_urdf(urdf: yourdfpy.URDF, path: Path | None, lines: dict[str, int] | None = None) -> Robot:
    lines = lines or {}
    robot = urdf.robot
    links = tuple(link.name for link in robot.links)
    if not links:
        raise UrdfError("the URDF has no links.", path=path)
    joints: dict[str, Joint] = {}
    for j in robot.joints:
        joints[j.name] = _joint(j, path, lines.get(j.name))
    roots = _roots(links, joints, path, lines)
    return Robot(name=robot.name, path=path, root=roots[0], joints=joints, links=links, urdf=urdf, roots=roots,
                 lines=lines)


def _joint(j, path: Path | None, line: int | None = None) -> Joint:
    origin = np.eye(4) if j.origin is None else np.array(j.origin, dtype=float)
    axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.array(j.axis, dtype=float)
    kind = j.type
    continuous = kind == "continuous"
    if continuous:
        kind = "revolute"
    if kind not in ("revolute", "prismatic", "fixed", "floating", "planar"):
        raise UrdfError(f"joint '{j.name}' has unknown type '{j.type}'.", path=path, line=line)
    if origin.shape != (4, 4) or not np.all(np.isfinite(origin)):
        raise UrdfError(f"joint '{j.name}' has an invalid <origin>.", path=path, line=line)
    lower, upper = -np.inf, np.inf
    if kind in MOVABLE:
        norm = np.linalg.norm(axis) if axis.shape == (3,) else np.nan
        if not np.isfinite(norm) or norm < 1e-9:
            raise UrdfError(f"joint '{j.name}' has a zero axis.", path=path, line=line,
                            hint='Give a unit vector, e.g. <axis xyz="0 0 1"/>.')
        axis = axis / norm
        if not continuous and j.limit is not None:
            lower = -np.inf if j.limit.lower is None else float(j.limit.lower)
            upper = np.inf if j.limit.upper is None else float(j.limit.upper)
            if lower > upper:
                raise UrdfError(f"joint '{j.name}' has lower limit {lower} above its upper limit {upper}.", path=path,
                                line=line)
    return Joint(name=j.name, type=kind, parent=j.parent, child=j.child, origin=origin, axis=axis,
                 lower=lower, upper=upper, continuous=continuous)


def _roots(links: tuple[str, ...], joints: dict[str, Joint], path: Path | None,
           lines: dict[str, int]) -> tuple[str, ...]:
    """The root link of each tree, the largest tree first.

    A URDF is normally one tree. A forest (say, a laser module whose link is not
    attached to the arm) loads; asking for a chain into a tree other than the
    first then names the problem (:meth:`Robot.chain`).
    """
    children: dict[str, str] = {}
    for j in joints.values():
        for link in (j.parent, j.child):
            if link not in links:
                raise UrdfError(f"joint '{j.name}' names link '{link}', which the URDF does not define.{suggest(link, links)}",
                                path=path, line=lines.get(j.name))
        if j.child in children:
            raise UrdfError(f"link '{j.child}' is the child of two joints, '{children[j.child]}' and '{j.name}'.",
                            path=path, line=lines.get(j.name), hint="A URDF must be a tree.")
        children[j.child] = j.name
    roots = [link for link in links if link not in children]
    if not roots:
        raise UrdfError("the URDF has no root link: its joints form a loop.", path=path,
                        hint="A URDF must be a tree; every link but one is the child of exactly one joint.")
    parent_of = {j.child: j.parent for j in joints.values()}
    size = dict.fromkeys(roots, 0)
    for link in links:
        seen = set()
        while link in parent_of:
            if link in seen:
                raise UrdfError(f"the joints around link '{link}' form a loop.", path=path,
                                line=lines.get(children[link]), hint="A URDF must be a tree.")
            seen.add(link)
            link = parent_of[link]
        size[link] += 1
    return tuple(sorted(roots, key=lambda r: -size[r]))


def check_chain(chain: tuple[Joint, ...], robot: Robot) -> None:
    """Refuse, by name, the joint kinds the calibration cannot handle on the chain.

    Revolute, continuous, prismatic and fixed joints are supported. Floating and
    planar joints have no single coordinate; mimic joints are driven by another
    joint, which the measurement file cannot express.
    """
    for joint in chain:
        if joint.type in ("floating", "planar"):
            raise UrdfError(f"joint '{joint.name}' on the chain is {joint.type}; only revolute, continuous, "
                            "prismatic and fixed joints are supported.", path=robot.path,
                            line=robot.lines.get(joint.name),
                            hint="Make it fixed at its measured value, or cut the chain before it.")
        urdf_joint = robot.urdf.joint_map[joint.name]
        if urdf_joint.mimic is not None:
            raise UrdfError(f"joint '{joint.name}' on the chain mimics '{urdf_joint.mimic.joint}'; mimic joints "
                            "are not supported on the chain.", path=robot.path, line=robot.lines.get(joint.name),
                            hint="Remove the <mimic> element and give the joint its own column in the measurement "
                                 "file, or make the joint fixed.")
