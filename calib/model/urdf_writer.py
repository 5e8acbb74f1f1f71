"""The calibrated robot as a URDF (and, when the setup attaches the laser
module, as a calibrated setup file).

Each calibrated joint origin is rewritten as ``Trans(x, y, z) · Rx · Ry · Rz`` of
its actual parameters, converted to URDF xyz/rpy by yourdfpy. Everything else in
the URDF (visuals, inertias, joints off the chain) is kept. The nominal URDF
object is deep-copied, never modified.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Iterable

import numpy as np
import pinocchio as pin
import tomli_w
import yourdfpy
from lxml import etree

from calib.files import atomic_write
from calib.model.rig import MODULE_JOINT, Rig
from calib.model.transforms import origin_matrix


def calibrated_urdf(rig: Rig, dk: np.ndarray) -> str:
    """URDF text of the robot with the estimated errors ``dk`` (p,) [m, rad] applied."""
    robot = copy.deepcopy(rig.robot.urdf.robot)
    joints = {j.name: j for j in robot.joints}
    for origin, values in zip(rig.origins, rig.actual_origins(dk)):
        if origin.joint in joints:
            joints[origin.joint].origin = origin_matrix(values)
    out = yourdfpy.URDF(robot=robot, build_scene_graph=False, load_meshes=False)
    text = etree.tostring(out.write_xml(), xml_declaration=True, pretty_print=True, encoding="utf-8")
    return text.decode("utf-8")


def write_calibrated_urdf(path: str | Path, rig: Rig, dk: np.ndarray, *, force: bool = False,
                          inputs: Iterable[str | Path] = ()) -> Path:
    """Write :func:`calibrated_urdf` atomically."""
    return atomic_write(path, calibrated_urdf(rig, dk), force=force, inputs=inputs)


def module_is_in_setup(rig: Rig) -> bool:
    """True when the setup (not the URDF) places the laser module."""
    return rig.origins[-1].joint == MODULE_JOINT


def calibrated_setup(rig: Rig, dk: np.ndarray) -> str:
    """Setup TOML with the module placement corrected; for setups that attach the module."""
    import tomllib

    if rig.setup.path is None:
        raise ValueError("the rig's setup has no file to start from")
    doc = tomllib.loads(Path(rig.setup.path).read_text(encoding="utf-8"))
    M = origin_matrix(rig.actual_origins(dk)[-1])
    doc["module"]["xyz"] = [float(v) for v in M[:3, 3]]
    doc["module"]["rpy"] = [float(v) for v in pin.rpy.matrixToRpy(M[:3, :3])]
    header = "# Calibrated by calib: module.xyz and module.rpy hold the estimated laser-module placement.\n"
    return header + tomli_w.dumps(doc)


def with_fixed_links(urdf_text: str, links: Iterable[tuple[str, str, np.ndarray]]) -> str:
    """URDF text with fixed links added: ``(name, parent link, parent_M_link (4, 4))`` each.

    Each becomes ``<link name=name/>`` and a fixed joint ``<name>_joint`` from
    ``parent``, so that estimated frames (markers, a tracked tool frame) load
    as frames of the calibrated robot.

    Raises:
        ValueError: a name that is already a link of the URDF.
    """
    root = etree.fromstring(urdf_text.encode("utf-8"))
    existing = {link.get("name") for link in root.iter("link")}
    for name, parent, M in links:
        if name in existing:
            raise ValueError(f"the URDF already has a link named '{name}'")
        etree.SubElement(root, "link", name=name)
        joint = etree.SubElement(root, "joint", name=f"{name}_joint", type="fixed")
        etree.SubElement(joint, "parent", link=parent)
        etree.SubElement(joint, "child", link=name)
        rpy = pin.rpy.matrixToRpy(np.asarray(M)[:3, :3])
        etree.SubElement(joint, "origin", xyz=" ".join(repr(float(v)) for v in np.asarray(M)[:3, 3]),
                         rpy=" ".join(repr(float(v)) for v in rpy))
        existing.add(name)
    text = etree.tostring(root, xml_declaration=True, pretty_print=True, encoding="utf-8")
    return text.decode("utf-8")
