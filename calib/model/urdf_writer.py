"""The calibrated robot as a URDF (and, when the setup attaches the laser
module, as a calibrated setup file).

The calibrated URDF is the user's file byte for byte except the numbers the
calibration changed (:mod:`calib.model.urdf_text` edits the text in place):
the ``xyz`` of each joint origin with a nonzero estimated translation error,
the ``rpy`` of each one with a nonzero estimated angle error, and the fixed
links a kind adds (markers, a tracked frame), each after a comment that says
calib added it, when, and from which results file. The new origin is the
(4, 4) placement of the actual robot in the selection's error model
(:meth:`calib.model.rig.Rig.actual_placements`: ``"euler"`` or ``"local"``),
converted to URDF xyz/rpy by :func:`calib.model.transforms.rpy_near` (the roll-pitch-yaw triple nearest the one
the file wrote) and written with ``repr`` precision. Origins that are not in the URDF (a laser
module placed by the setup) go to the calibrated setup instead. The origin a chain appends after a measured link
that hangs from a movable joint (:data:`calib.model.rig.TOOL_JOINT`, parameters ``tool.x`` ... ``tool.theta``) is no
URDF joint's: it is written as a fixed link ``tool`` of the measured link (:func:`tool_frame_links`), and the frames a
kind places in the measured link hang from it (:func:`on_tool_frame`). Nothing here imports yourdfpy.
"""

from __future__ import annotations

import datetime
from pathlib import Path
from typing import Iterable

import numpy as np
from lxml import etree

from calib.files import atomic_write
from calib.model.rig import TOOL_JOINT, Rig, module_is_in_setup, tool_is_appended  # noqa: F401 (re-exported)
from calib.model.chain import actual_placement
from calib.model.setup_text import edit_setup
from calib.model.transforms import matrix_rpy, rpy_near
from calib.model.urdf_text import AddedLink, OriginEdit, edit_urdf


def calibrated_urdf(rig: Rig, dk: np.ndarray) -> str:
    """URDF text of the robot with the estimated errors ``dk`` (p,) [m, rad] applied.

    The text is the rig's URDF file as read, with only the changed origin
    attributes rewritten (:func:`origin_edits`), and, when the chain appends the
    ``tool`` origin, its fixed link ``tool`` added (:func:`tool_frame_links`).
    """
    return edit_urdf(_source(rig), origin_edits(rig, dk), tool_added_links(tool_frame_links(rig, dk)))


def tool_frame_links(rig: Rig, dk: np.ndarray | None) -> list[tuple[str, str, np.ndarray]]:
    """``[("tool", measured link, link_M_tool (4, 4))]`` when the rig's chain appends the ``tool`` origin (the
    measured link hangs from a movable joint, :func:`calib.model.rig.tool_is_appended`), else ``[]``.

    ``link_M_tool`` is that origin's actual placement for ``dk`` (p,) [m, rad] (identity at nominal; errors within
    :data:`UNCHANGED` read as zero): the frame the rig's model places as the measured link, in which the kind's
    offsets (markers, a touching point, the tracked frame) are given.
    """
    if not tool_is_appended(rig):
        return []
    offset = rig.parameters.offsets(rig.as_dk(dk))[-1]
    offset[np.abs(offset) <= UNCHANGED] = 0.0  # rounding, not a correction (as :func:`origin_edits`)
    return [(TOOL_JOINT, rig.setup.measurement.link,
             actual_placement(rig.origins[-1], offset, rig.parameters.error_model))]


def tool_added_links(links) -> list[AddedLink]:
    """The :class:`AddedLink` of each of :func:`tool_frame_links`, after its comment."""
    out = []
    for name, parent, M in links:
        M = np.asarray(M, dtype=float)
        out.append(AddedLink(name, parent, tuple(M[:3, 3] + 0.0), tuple(matrix_rpy(M[:3, :3]) + 0.0),  # no -0.0
                             f"Added by calib: the frame '{name}' fixed to '{parent}', whose own joint is movable: its "
                             f"placement holds the errors {name}.x ... {name}.theta, which no joint of the URDF can; "
                             f"the frames calib places on '{parent}' (markers, a touching point, the tracked frame) "
                             "hang from it."))
    return out


def on_tool_frame(rig: Rig, links: Iterable[tuple[str, str, np.ndarray]]) -> list[tuple[str, str, np.ndarray]]:
    """``links`` (``(name, parent link, parent_M_link)``) with those fixed to the measured link moved to the ``tool``
    frame when the chain appends it (:func:`tool_frame_links`): a kind's offsets are in the frame the model places as
    the measured link, which is ``tool``."""
    links = list(links)
    if not tool_is_appended(rig):
        return links
    link = rig.setup.measurement.link
    return [(name, TOOL_JOINT if parent == link else parent, M) for name, parent, M in links]


UNCHANGED = 1e-12
"""Errors at most this large [m, rad] leave an origin's text as written: a redundant parameter's estimate of 1e-16
is rounding, not a correction."""


def origin_edits(rig: Rig, dk: np.ndarray) -> list[OriginEdit]:
    """The URDF origins that ``dk`` changes: ``xyz`` when a translation error exceeds :data:`UNCHANGED` (m), ``rpy``
    when an angle does (rad); an origin within it keeps its text as written (no rounding noise on what the data left
    alone)."""
    offsets = rig.parameters.offsets(np.asarray(dk, dtype=float))
    edits = []
    for origin, offset, M in zip(rig.origins, offsets, rig.actual_placements(dk)):
        moved, turned = bool(np.any(np.abs(offset[:3]) > UNCHANGED)), bool(np.any(np.abs(offset[3:]) > UNCHANGED))
        if origin.joint in rig.robot.joints and (moved or turned):
            edits.append(OriginEdit(origin.joint, xyz=tuple(M[:3, 3]) if moved else None,
                                    rpy=tuple(rpy_near(M[:3, :3], _written_rpy(rig, origin.joint))) if turned
                                    else None))
    return edits


def _written_rpy(rig: Rig, joint: str) -> np.ndarray:
    """(3,) the ``rpy`` the URDF writes for ``joint``'s origin [rad] (the nominal origin's :func:`matrix_rpy` when
    the text has none or cannot be read as three numbers)."""
    for element in rig.robot.xml.findall("joint"):  # the robot's own joints, not a <transmission>'s
        if element.get("name") == joint:
            origin = element.find("origin")
            try:
                values = [float(v) for v in (origin.get("rpy") or "").split()] if origin is not None else []
            except ValueError:
                values = []
            if len(values) == 3:
                return np.array(values)
            break
    return matrix_rpy(rig.robot.joints[joint].origin[:3, :3])


def _source(rig: Rig) -> bytes:
    """The URDF's bytes as read; for a robot built in code, its tree serialised."""
    if rig.robot.source:
        return rig.robot.source
    return etree.tostring(rig.robot.xml, xml_declaration=True, encoding="utf-8")


def write_calibrated_urdf(path: str | Path, rig: Rig, dk: np.ndarray, *, force: bool = False,
                          inputs: Iterable[str | Path] = ()) -> Path:
    """Write :func:`calibrated_urdf` atomically."""
    return atomic_write(path, calibrated_urdf(rig, dk), force=force, inputs=inputs)


def calibrated_setup(rig: Rig, dk: np.ndarray, *, simulated: bool = False) -> str:
    """Setup TOML with the module placement corrected; for setups that attach the module.

    ``simulated``: ``dk`` is a simulation's truth (``calib simulate``'s ``data.truth.toml``), and the comment line
    says so.

    The text is the rig's setup file as written, comments, key order and layout kept
    (:func:`calib.model.setup_text.edit_setup`), after one comment line that says what changed:
    ``module.xyz`` when a translation error of the module exceeds :data:`UNCHANGED` (m), ``module.rpy`` when
    an angle does (rad), each the (4, 4) actual placement's xyz / URDF rpy with ``repr`` precision; a value the
    calibration leaves alone keeps its text.
    """
    if rig.setup.path is None:
        raise ValueError("the rig's setup has no file to start from")
    text = Path(rig.setup.path).read_text(encoding="utf-8")
    offset = rig.parameters.offsets(np.asarray(dk, dtype=float))[-1]
    M = rig.actual_placements(dk)[-1]
    values = {}
    if np.any(np.abs(offset[:3]) > UNCHANGED):
        values[("module", "xyz")] = [float(v) for v in M[:3, 3]]
    if np.any(np.abs(offset[3:]) > UNCHANGED):
        values[("module", "rpy")] = [float(v) for v in rpy_near(M[:3, :3], rig.setup.module.rpy)]
    changed = " and ".join(".".join(key) for key in values)
    hold = f"hold{'s' if len(values) == 1 else ''}"
    if simulated:
        header = (f"# Simulated by calib: {changed} {hold} the true laser-module placement of the simulation (the "
                  "robot's in the .truth.urdf beside this file); everything else is as written.\n" if values else
                  "# Simulated by calib: the laser-module placement is the true one as written (the simulation put "
                  "no error on it).\n")
    else:
        header = (f"# Calibrated by calib: {changed} {hold} the estimated laser-module placement; everything else is "
                  "as written.\n" if values else
                  "# Calibrated by calib: the laser-module placement is as written (the calibration did not change "
                  "it).\n")
    return header + edit_setup(text, values)


def with_fixed_links(urdf_text: str, links: Iterable[tuple[str, str, np.ndarray]], *,
                     results: str = "results.json") -> str:
    """URDF text with fixed links added: ``(name, parent link, parent_M_link (4, 4))`` each.

    Each becomes ``<link name=name/>`` and a fixed joint ``<name>_joint`` from
    ``parent``, so that estimated frames (markers, a tracked tool frame) load
    as frames of the calibrated robot. They go at the end of ``<robot>``, each
    after a comment naming calib, today's date (UTC) and ``results``, the file
    that holds the estimate; the rest of the text is kept as it is.

    Raises:
        ValueError: a name that is already a link or joint of the URDF.
    """
    today = datetime.datetime.now(datetime.timezone.utc).date().isoformat()
    added = []
    for name, parent, M in links:
        M = np.asarray(M, dtype=float)
        added.append(AddedLink(name, parent, tuple(M[:3, 3]), tuple(matrix_rpy(M[:3, :3])),
                               f"Added by calib on {today}: the estimated frame '{name}' fixed to '{parent}' "
                               f"(estimate in {results})."))
    return edit_urdf(urdf_text.encode("utf-8"), (), added)
