"""The calibrated robot as a URDF (and, when the setup attaches the laser
module, as a calibrated setup file).

Each calibrated joint origin is rewritten as the (4, 4) placement of the
actual robot in the selection's error model (:meth:`calib.model.rig.Rig.actual_placements`:
``"euler"`` or ``"local"``) and converted to URDF xyz/rpy: by yourdfpy for the
URDF (``transformations.euler_from_matrix``, which handles pitch ±90°), by
:func:`calib.model.transforms.matrix_rpy` for the setup. Both write full
``repr`` precision. Everything else in the URDF (visuals, inertias, joints off
the chain) is kept. The nominal URDF tree is copied, never modified.
"""

from __future__ import annotations

import contextlib
import io
import logging
import tomllib
from pathlib import Path
from typing import Iterable

import numpy as np
import tomli_w
from lxml import etree

from calib.files import atomic_write
from calib.model.rig import Rig, module_is_in_setup  # noqa: F401 (re-exported: callers import it from here)
from calib.model.transforms import matrix_rpy


def calibrated_urdf(rig: Rig, dk: np.ndarray) -> str:
    """URDF text of the robot with the estimated errors ``dk`` (p,) [m, rad] applied."""
    robot = _yourdfpy_robot(rig.robot.xml)
    joints = {j.name: j for j in robot.joints}
    for origin, placement in zip(rig.origins, rig.actual_placements(dk)):
        if origin.joint in joints:
            joints[origin.joint].origin = placement
    import yourdfpy  # heavy (trimesh, networkx): imported only when a URDF is written

    quiet = logging.getLogger("yourdfpy")  # it warns per mesh it cannot resolve without a file; load_robot warned once
    level, quiet.level = quiet.level, logging.ERROR
    try:
        out = yourdfpy.URDF(robot=robot, build_scene_graph=False, load_meshes=False)
        text = etree.tostring(out.write_xml(), xml_declaration=True, pretty_print=True, encoding="utf-8")
    finally:
        quiet.level = level
    return text.decode("utf-8")


def _yourdfpy_robot(xml):
    """A fresh yourdfpy robot description of a URDF tree (the tree is only serialised, not changed)."""
    import yourdfpy  # heavy (trimesh, networkx): imported only when a URDF is written

    quiet = logging.getLogger("yourdfpy")  # meshes are not loaded; its per-file warnings would only be noise
    level, quiet.level = quiet.level, logging.ERROR
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            urdf = yourdfpy.URDF.load(io.BytesIO(etree.tostring(xml)), build_scene_graph=False, load_meshes=False,
                                      build_collision_scene_graph=False, load_collision_meshes=False)
    finally:
        quiet.level = level
    return urdf.robot


def write_calibrated_urdf(path: str | Path, rig: Rig, dk: np.ndarray, *, force: bool = False,
                          inputs: Iterable[str | Path] = ()) -> Path:
    """Write :func:`calibrated_urdf` atomically."""
    return atomic_write(path, calibrated_urdf(rig, dk), force=force, inputs=inputs)


def calibrated_setup(rig: Rig, dk: np.ndarray) -> str:
    """Setup TOML with the module placement corrected; for setups that attach the module."""
    if rig.setup.path is None:
        raise ValueError("the rig's setup has no file to start from")
    doc = tomllib.loads(Path(rig.setup.path).read_text(encoding="utf-8"))
    M = rig.actual_placements(dk)[-1]
    doc["module"]["xyz"] = [float(v) for v in M[:3, 3]]
    doc["module"]["rpy"] = [float(v) for v in matrix_rpy(M[:3, :3])]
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
        rpy = matrix_rpy(np.asarray(M)[:3, :3])
        etree.SubElement(joint, "origin", xyz=" ".join(repr(float(v)) for v in np.asarray(M)[:3, 3]),
                         rpy=" ".join(repr(float(v)) for v in rpy))
        existing.add(name)
    text = etree.tostring(root, xml_declaration=True, pretty_print=True, encoding="utf-8")
    return text.decode("utf-8")
