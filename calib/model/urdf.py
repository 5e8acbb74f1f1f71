"""Loading a URDF and extracting the serial chain that carries the laser module.

The URDF is read once with lxml, checked element by element
(:mod:`calib.model.urdf_checks`), and kept as its XML tree for writing the
calibrated copy; the file's bytes are kept too, since the calibrated URDF is
that text with new numbers (:mod:`calib.model.urdf_writer`). Reading needs
neither yourdfpy nor trimesh, so loading a robot is fast. Everything
downstream works on :class:`Joint` records of the chain from the URDF root to
one link, so any serial-chain URDF works.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from calib.errors import FrameNotFound, UrdfError, suggest
from calib.model.bundled import robots_dir
from calib.model.transforms import xyz_rpy_matrix
from calib.model.urdf_checks import check_structure, missing_meshes, parse_bytes, read_urdf_bytes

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
        mimic: The joint this one mimics, or None.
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
    mimic: str | None = None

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
        xml: The URDF's root ``<robot>`` element (lxml, comments removed), kept for
            writing a calibrated copy. Never mutated: writers copy it.
        roots: The root link of every tree, the largest first; more than one
            only for a URDF whose links are not all connected.
        missing_meshes: Mesh files the URDF references that do not exist.
        lines: ``{link or joint name: line}`` in the file, for messages.
        source: The file's bytes as read (empty for a robot built in code), the text
            the calibrated URDF is edited from.
    """

    name: str
    path: Path | None
    root: str
    joints: dict[str, Joint]
    links: tuple[str, ...]
    xml: object = field(repr=False)
    roots: tuple[str, ...] = ()
    missing_meshes: tuple[str, ...] = ()
    lines: dict[str, int] = field(default_factory=dict, repr=False)
    source: bytes = field(default=b"", repr=False)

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
            raise FrameNotFound(link, self.frames, self.links, urdf=self.path, path=setup_path, key=key)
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

    def path_between(self, base: str | None, link: str, *, key: str | None = None, base_key: str = "chain.base",
             setup_path: Path | None = None) -> tuple[tuple[Joint, bool], ...]:
        """The joints from ``base`` to ``link``, each with True where the path crosses it child to parent.

        The path climbs from ``base`` to the last link it shares with the root's path to ``link`` (crossing
        those joints child to parent), then descends to ``link``. ``base`` None is the URDF root (no joint is
        crossed backwards, the same joints as :meth:`chain`).

        Raises:
            FrameNotFound: ``base`` or ``link`` is neither a link nor a joint.
            UrdfError: no path joins them (a forest), or a joint on it is of an unsupported kind.
        """
        down = self.chain(link, key=key, setup_path=setup_path)
        if base is None or base == self.root:
            return tuple((j, False) for j in down)
        up = self.chain(base, key=base_key, setup_path=setup_path)
        shared = 0
        while shared < min(len(up), len(down)) and up[shared] is down[shared]:
            shared += 1
        return tuple((j, True) for j in reversed(up[shared:])) + tuple((j, False) for j in down[shared:])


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
    source = read_urdf_bytes(path)
    root = parse_bytes(source, path)
    lines = check_structure(root, path)
    robot = _robot_from_xml(_named(root, path), path, lines)
    missing = missing_meshes(root, path)
    if missing:
        shown = ", ".join(f"'{name}' (line {line})" for name, line in missing[:3])
        more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        log.log(logging.INFO if is_shipped(path) else logging.WARNING,
                "%s: %d mesh file%s not found: %s%s. The robot is loaded without them; the calibration "
                "does not use meshes, but a 3-D view will miss those visuals.", path, len(missing),
                "s" if len(missing) > 1 else "", shown, more)
    return replace(robot, missing_meshes=tuple(name for name, _ in missing), source=source)


def is_shipped(path: str | Path | None) -> bool:
    """True for a URDF of calib's own ``robots/`` folder, whose README says which meshes are not shipped: a
    missing mesh there is no news to the user (logged at INFO, not as a warning)."""
    if path is None:
        return False
    return robots_dir().resolve() in Path(path).resolve().parents


def _named(root, path: Path):
    """The tree itself, or a copy named after the file when ``<robot>`` has no name."""
    if root.get("name"):
        return root
    # some exporters omit it (example-robot-data's ur3.urdf); writers need one
    log.warning("%s:%d: the <robot> element has no 'name' attribute; using '%s'.", path, root.sourceline, path.stem)
    root = copy.deepcopy(root)
    root.set("name", path.stem)
    return root


def _robot_from_xml(root, path: Path | None, lines: dict[str, int] | None = None) -> Robot:
    """The :class:`Robot` of a checked ``<robot>`` tree."""
    lines = lines or {}
    links = tuple(link.get("name") for link in root.findall("link"))
    if not links:
        raise UrdfError("the URDF has no links.", path=path)
    joints = {element.get("name"): _joint(element, path, lines.get(element.get("name"))) for element in root.findall("joint")}
    roots = _roots(links, joints, path, lines)
    return Robot(name=root.get("name"), path=path, root=roots[0], joints=joints, links=links, xml=root, roots=roots,
                 lines=lines)


def _floats(element, attr: str, default: tuple[float, ...]) -> np.ndarray:
    """The numbers of an attribute (checked by :func:`check_structure`), or ``default``."""
    text = None if element is None else element.get(attr)
    return np.array(default if text is None else [float(v) for v in text.split()], dtype=float)


def _joint(element, path: Path | None, line: int | None = None) -> Joint:
    name, kind = element.get("name"), element.get("type")
    origin_element = element.find("origin")
    origin = xyz_rpy_matrix(_floats(origin_element, "xyz", (0.0, 0.0, 0.0)), _floats(origin_element, "rpy", (0.0, 0.0, 0.0)))
    axis = _floats(element.find("axis"), "xyz", (1.0, 0.0, 0.0))
    continuous = kind == "continuous"
    if continuous:
        kind = "revolute"
    lower, upper = -np.inf, np.inf
    if kind in MOVABLE:
        norm = np.linalg.norm(axis)
        if norm < 1e-9:
            raise UrdfError(f"joint '{name}' has a zero axis.", path=path, line=line,
                            hint='Give a unit vector, e.g. <axis xyz="0 0 1"/>.')
        axis = axis / norm
        limit = element.find("limit")
        if not continuous and limit is not None:
            lower = float(limit.get("lower")) if limit.get("lower") is not None else -np.inf
            upper = float(limit.get("upper")) if limit.get("upper") is not None else np.inf
            if lower > upper:
                raise UrdfError(f"joint '{name}' has lower limit {lower} above its upper limit {upper}.", path=path,
                                line=line)
    mimic = element.find("mimic")
    return Joint(name=name, type=kind, parent=element.find("parent").get("link"), child=element.find("child").get("link"),
                 origin=origin, axis=axis, lower=lower, upper=upper, continuous=continuous,
                 mimic=None if mimic is None else mimic.get("joint"))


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
        if joint.mimic is not None:
            raise UrdfError(f"joint '{joint.name}' on the chain mimics '{joint.mimic}'; mimic joints "
                            "are not supported on the chain.", path=robot.path, line=robot.lines.get(joint.name),
                            hint="Remove the <mimic> element and give the joint its own column in the measurement "
                                 "file, or make the joint fixed.")
