"""Checks of a URDF file at the XML level, before its joints are read.

A missing attribute, a word where a number belongs, or NaN would otherwise
surface as a ``KeyError``, a ``ValueError`` or a silent NaN; these checks find
those problems first and name the line of the offending element.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

from lxml import etree

from calib.files import read_input
from calib.errors import UrdfError
from calib.model.bundled import example_robot_data_dir

_LXML_POSITION = re.compile(r",? line \d+, column \d+$")
_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


def parse_xml(path: Path):
    """The root element of a URDF file, comments removed, entities not fetched.

    Raises:
        UrdfError: the file is a folder, missing, unreadable, empty or not
            well-formed XML (with line and column).
    """
    return parse_bytes(_read_bytes(path), path)


def read_urdf_bytes(path: Path) -> bytes:
    """The bytes of a URDF file.

    Raises:
        UrdfError: the file is a folder, missing, unreadable or empty.
    """
    return _read_bytes(path)


def parse_bytes(text: bytes, path: Path):
    """The root element of a URDF file's bytes, comments removed, entities not fetched (see :func:`parse_xml`)."""
    try:
        return etree.fromstring(text, etree.XMLParser(remove_comments=True, resolve_entities=False, no_network=True))
    except etree.XMLSyntaxError as e:
        line, col = e.position if e.position else (None, None)
        msg = _LXML_POSITION.sub("", e.msg or "syntax error")
        raise UrdfError(f"malformed XML: {msg}.", path=path, line=line, column=col,
                        hint="Fix the XML syntax; check that every tag is closed.") from e


def _read_bytes(path: Path) -> bytes:
    data = read_input(path, UrdfError, "URDF file")
    if not data.strip():
        raise UrdfError("the URDF file is empty.", path=path, hint="Export the robot description again.")
    return data


def check_structure(root, path: Path) -> dict[str, int]:
    """Check the URDF structure yourdfpy assumes, with the line of each offending element.

    Returns:
        ``{link or joint name: line}`` for later messages.
    """
    if not isinstance(root.tag, str) or root.tag != "robot":
        raise UrdfError(f"the top element is <{root.tag}>, not <robot>: this is not a URDF file.", path=path,
                        line=root.sourceline)
    lines: dict[str, int] = {}
    for kind in ("link", "joint"):
        for element in root.findall(kind):
            name = element.get("name")
            if not name:
                raise UrdfError(f"a <{kind}> has no 'name' attribute.", path=path, line=element.sourceline)
            if (kind, name) in lines:
                raise UrdfError(f"{kind} '{name}' is defined twice (first at line {lines[kind, name]}).", path=path,
                                line=element.sourceline, hint=f"{kind.capitalize()} names must be unique.")
            lines[kind, name] = element.sourceline
            if kind == "joint":
                _check_joint_xml(element, name, path)
            else:
                for child in element.iter():
                    for attr, n in _LINK_NUMBERS.get(child.tag, ()):
                        _numbers(child, attr, n, f"link '{name}'", path)
    return {name: line for (_, name), line in lines.items()}


_LINK_NUMBERS = {
    "origin": (("xyz", 3), ("rpy", 3)), "box": (("size", 3),), "cylinder": (("radius", 1), ("length", 1)),
    "sphere": (("radius", 1),), "mesh": (("scale", 3),), "color": (("rgba", 4),), "mass": (("value", 1),),
    "inertia": tuple((a, 1) for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")),
}
"""Numeric attributes of the elements inside a <link>, and how many numbers each holds."""


def _check_joint_xml(element, name: str, path: Path) -> None:
    where = f"joint '{name}'"
    kind = element.get("type")
    if kind not in _JOINT_TYPES:
        raise UrdfError(f"{where} has {'no type' if kind is None else f'unknown type {kind!r}'}.", path=path,
                        line=element.sourceline, hint=f"URDF joint types: {', '.join(_JOINT_TYPES)}.")
    for tag in ("parent", "child"):
        found = element.find(tag)
        if found is None or not found.get("link"):
            raise UrdfError(f"{where} has no <{tag} link=\"...\"/>.", path=path,
                            line=(found if found is not None else element).sourceline)
    for tag, attrs in (("origin", (("xyz", 3), ("rpy", 3))), ("axis", (("xyz", 3),)),
                       ("limit", (("lower", 1), ("upper", 1), ("effort", 1), ("velocity", 1))),
                       ("mimic", (("multiplier", 1), ("offset", 1)))):
        found = element.find(tag)
        if found is not None:
            for attr, n in attrs:
                _numbers(found, attr, n, where, path)
    mimic = element.find("mimic")
    if mimic is not None and not mimic.get("joint"):
        raise UrdfError(f"{where} has a <mimic> without a 'joint' attribute.", path=path, line=mimic.sourceline)


def _numbers(element, attr: str, n: int, where: str, path: Path) -> None:
    """Check that ``element``'s ``attr``, when present, holds ``n`` finite numbers."""
    text = element.get(attr)
    if text is None:
        return
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != n or not all(math.isfinite(v) for v in values):
        what = "a finite number" if n == 1 else f"{n} finite numbers"
        raise UrdfError(f"{where}: <{element.tag} {attr}=\"{text}\"> must be {what}.", path=path,
                        line=element.sourceline)


def _in_example_robot_data(name: str) -> bool:
    """True when a ``package://`` URI names a file of the installed example-robot-data."""
    if not name.startswith("package://"):
        return False
    try:
        robots = example_robot_data_dir()
    except (FileNotFoundError, ImportError):  # not installed (PackageNotFoundError is an ImportError)
        return False
    rest = name[len("package://"):]
    return (robots.parent.parent / rest).is_file() or (robots / rest).is_file()


def missing_meshes(root, path: Path) -> list[tuple[str, int]]:
    """``(filename, line)`` of every referenced mesh file that cannot be found.

    Names are resolved by :func:`resolve_mesh`, then ``package://PKG/rest`` as
    ``PKG/rest`` in the folder that holds example-robot-data's share folder
    (``package://example-robot-data/robots/...``) and as ``rest`` in its
    ``robots/`` folder (``package://panda_description/...``).
    """
    missing, seen = [], set()
    for mesh in root.iter("mesh"):
        name = mesh.get("filename")
        if not name or name in seen:
            continue
        seen.add(name)
        if resolve_mesh(name, path.parent) is None and not _in_example_robot_data(name):
            missing.append((name, mesh.sourceline))
    return missing


def resolve_mesh(name: str, urdf_dir: Path) -> Path | None:
    """The file a URDF mesh name refers to, or None.

    ``package://PKG/rel`` and ``file://`` names are tried as they are, then with
    the scheme stripped and each leading folder dropped in turn, relative to the
    URDF's folder and to each of its parents (a URDF in ``PKG/urdf/`` finds
    ``PKG/meshes/...``).
    """
    rest = name.split("://", 1)[1] if "://" in name else name
    if name.startswith("file://") and os.path.isfile(rest):
        return Path(rest)
    parts = Path(rest).parts
    tails = [Path(*parts[k:]) for k in range(len(parts))]
    for folder in (urdf_dir, *urdf_dir.parents):
        for tail in tails:
            candidate = folder / tail
            if candidate.is_file():
                return candidate
    return None
