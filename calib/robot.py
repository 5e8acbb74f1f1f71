"""Loading a URDF and extracting the serial chain that carries the laser module.

The URDF is read once with yourdfpy (for its structure, and later for writing
the calibrated copy). Everything downstream works on :class:`Joint` records of
the chain from the URDF root to one link, so any serial-chain URDF works.
"""

from __future__ import annotations

import contextlib
import io
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yourdfpy
from lxml import etree

from .errors import FrameNotFound, UrdfError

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
    """

    name: str
    path: Path | None
    root: str
    joints: dict[str, Joint]
    links: tuple[str, ...]
    urdf: yourdfpy.URDF = field(repr=False)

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
        while link != self.root:
            joint = by_child.get(link)
            if joint is None:  # pragma: no cover - prevented by _root()
                raise UrdfError(f"no path from the root link '{self.root}' to '{link}'.", path=self.path)
            chain.append(joint)
            link = joint.parent
        return tuple(reversed(chain))


def load_robot(path: str | Path) -> Robot:
    """Read a URDF file.

    Args:
        path: The ``.urdf`` file.

    Raises:
        UrdfError: the file is missing, is not well-formed XML, is not a
            URDF tree, or has a joint kind the calibration refuses.
    """
    path = Path(path)
    if not path.is_file():
        raise UrdfError("the URDF file does not exist.", path=path)
    try:
        etree.parse(str(path), etree.XMLParser(remove_comments=True))
    except etree.XMLSyntaxError as e:
        line, col = e.position if e.position else (None, None)
        raise UrdfError(f"malformed XML: {e.msg}.", path=path, line=line, column=col,
                        hint="Fix the XML syntax; check that every tag is closed.") from e
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                                      build_collision_scene_graph=False, load_collision_meshes=False)
    except Exception as e:  # yourdfpy raises many kinds; all are bad input here
        raise UrdfError(f"not a valid URDF: {e}.", path=path) from e
    return _robot_from_urdf(urdf, path)


def _robot_from_urdf(urdf: yourdfpy.URDF, path: Path | None) -> Robot:
    robot = urdf.robot
    links = tuple(link.name for link in robot.links)
    if not links:
        raise UrdfError("the URDF has no links.", path=path)
    joints: dict[str, Joint] = {}
    for j in robot.joints:
        joints[j.name] = _joint(j, path)
    return Robot(name=robot.name, path=path, root=_root(links, joints, path), joints=joints, links=links, urdf=urdf)


def _joint(j, path: Path | None) -> Joint:
    origin = np.eye(4) if j.origin is None else np.array(j.origin, dtype=float)
    axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.array(j.axis, dtype=float)
    kind = j.type
    continuous = kind == "continuous"
    if continuous:
        kind = "revolute"
    if kind not in ("revolute", "prismatic", "fixed", "floating", "planar"):
        raise UrdfError(f"joint '{j.name}' has unknown type '{j.type}'.", path=path)
    lower, upper = -np.inf, np.inf
    if kind in MOVABLE:
        norm = np.linalg.norm(axis)
        if not np.isfinite(norm) or norm < 1e-9:
            raise UrdfError(f"joint '{j.name}' has a zero axis.", path=path)
        axis = axis / norm
        if not continuous and j.limit is not None:
            lower = -np.inf if j.limit.lower is None else float(j.limit.lower)
            upper = np.inf if j.limit.upper is None else float(j.limit.upper)
            if lower > upper:
                raise UrdfError(f"joint '{j.name}' has lower limit {lower} above its upper limit {upper}.", path=path)
    return Joint(name=j.name, type=kind, parent=j.parent, child=j.child, origin=origin, axis=axis,
                 lower=lower, upper=upper, continuous=continuous)


def _root(links: tuple[str, ...], joints: dict[str, Joint], path: Path | None) -> str:
    children: dict[str, str] = {}
    for j in joints.values():
        for link in (j.parent, j.child):
            if link not in links:
                raise UrdfError(f"joint '{j.name}' names link '{link}', which the URDF does not define.", path=path)
        if j.child in children:
            raise UrdfError(f"link '{j.child}' is the child of two joints, '{children[j.child]}' and '{j.name}'.",
                            path=path, hint="A URDF must be a tree.")
        children[j.child] = j.name
    roots = [link for link in links if link not in children]
    if len(roots) != 1:
        raise UrdfError(f"the URDF must have exactly one root link, found {len(roots)}: {', '.join(roots) or 'none (a loop)'}.",
                        path=path)
    return roots[0]


def check_chain(chain: tuple[Joint, ...], robot: Robot) -> None:
    """Refuse, by name, the joint kinds the calibration cannot handle on the chain.

    Revolute, continuous, prismatic and fixed joints are supported. Floating and
    planar joints have no single coordinate; mimic joints are driven by another
    joint, which the measurement file cannot express.
    """
    for joint in chain:
        if joint.type in ("floating", "planar"):
            raise UrdfError(f"joint '{joint.name}' on the chain is {joint.type}; only revolute, continuous, "
                            "prismatic and fixed joints are supported.", path=robot.path)
        urdf_joint = robot.urdf.joint_map[joint.name]
        if urdf_joint.mimic is not None:
            raise UrdfError(f"joint '{joint.name}' on the chain mimics '{urdf_joint.mimic.joint}'; mimic joints "
                            "are not supported.", path=robot.path,
                            hint="Replace it by a fixed joint at the pose of the measurement, or calibrate without it.")
