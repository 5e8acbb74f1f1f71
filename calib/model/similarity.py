"""The robot scaled about its first movable joint: the one motion of the errors that changes no angle.

Scaling every translation of the origins after the first movable joint by ``s`` maps every point the chain
carries to ``c + s (p - c)``, ``c`` the first movable joint's frame origin (on its axis), at every
configuration of revolute joints: the arm keeps its shape and grows about ``c``. A measurement that sees only
heights above planes whose distances are all unknown cannot tell the two robots apart (every plane moves to
``s d + (1 - s) n·c`` and every height residual is multiplied by ``s``): that is a plane set's overall scale
(:func:`calib.measurements.kinds.plane.symmetries`). A prismatic joint at or after the pivot breaks the similarity
(its travel is not scaled), and so does a selection that cannot scale every nonzero translation.
"""

from __future__ import annotations

import numpy as np

from calib.model.rig import Rig


def _first_movable(rig: Rig) -> int | None:
    """Index of the first origin followed by a movable joint, or None."""
    return next((i for i, o in enumerate(rig.origins) if o.motion != "fixed"), None)


def scale_pivot(rig: Rig) -> np.ndarray | None:
    """(3,) ``c``: the first movable joint's frame origin in the chain's base frame [m], or None (no movable joint,
    or an origin up to it crossed child to parent)."""
    f = _first_movable(rig)
    if f is None or any(o.reversed for o in rig.origins[: f + 1]):
        return None
    M = np.eye(4)
    for placement in rig.actual_placements(None)[: f + 1]:
        M = M @ placement
    return M[:3, 3].copy()


def scale_direction(rig: Rig, centre: np.ndarray | None = None) -> np.ndarray | None:
    """(p,) ``d dk / d s`` at the nominal robot for the scaling about ``centre`` [m per unit of scale].

    The scaling about :func:`scale_pivot` ``c``: each selected translation error after the pivot takes its
    origin's nominal translation (in the error model's frame: the parent's for ``"euler"``, the origin's own for
    ``"local"``); about another ``centre`` (the chain base's frame [m]), the whole chain moves besides by
    ``c - centre`` per unit of scale, through the translation of the first origin that can carry it
    (:func:`_carrier`: an origin up to the pivot's, or the next one when the shift lies along the pivot joint's
    axis, which turns nothing about it). None when the similarity cannot be written with the selection (a
    prismatic joint at or after the pivot, a nonzero translation whose parameter is not selected, no origin that
    carries the shift, no pivot).
    """
    f = _first_movable(rig)
    c = scale_pivot(rig)
    if c is None or any(o.motion == "prismatic" for o in rig.origins[f:]):
        return None
    index = {name: i for i, name in enumerate(rig.parameters.names)}
    placements = rig.actual_placements(None)
    out = np.zeros(len(rig.parameters))
    moves = [(k, M[:3, 3]) for k, M in enumerate(placements) if k > f]
    if centre is not None and np.linalg.norm(c - centre) > 1e-12:
        carried = _carrier(rig, f, c - np.asarray(centre, dtype=float), index, placements)
        if carried is None:
            return None
        moves.insert(0, carried)  # a translation of everything
    for k, t in moves:
        columns = _translation_columns(rig, k, t, index, placements)
        if columns is None:
            return None
        for i, value in columns:
            out[i] += value
    return out


def _translation_columns(rig: Rig, k: int, t: np.ndarray, index: dict, placements: np.ndarray
                         ) -> list[tuple[int, float]] | None:
    """``(parameter index, value)`` of origin ``k``'s translation error that moves it by ``t`` (its parent's frame
    [m]), in the error model's frame; None when a nonzero component's parameter is not selected."""
    t = t if rig.parameters.error_model == "euler" else placements[k][:3, :3].T @ t
    out = []
    for axis, value in zip("xyz", t):
        if abs(value) <= 1e-12:
            continue
        name = f"{rig.origins[k].joint}.{axis}"
        if name not in index:
            return None
        out.append((index[name], float(value)))
    return out


def _carrier(rig: Rig, f: int, shift: np.ndarray, index: dict, placements: np.ndarray
             ) -> tuple[int, np.ndarray] | None:
    """``(k, t)``: the first origin ``k`` whose selected translation moves the whole chain by ``shift`` (the
    chain base's frame [m]), and that shift in ``k``'s parent frame; None when none can.

    Up to the pivot's origin ``f`` every joint before ``k`` is fixed, so any translation of ``k`` moves
    everything after it rigidly; the origin after the pivot's can carry a shift along the pivot joint's axis,
    about which the joint only turns (a table's pivot below the first joint, whose height the next origin gives).
    """
    frame = np.eye(3)  # the parent frame of origin k, in the chain base's frame (the joints before it at zero)
    for k in range(min(f + 2, len(rig.origins))):
        if k == f + 1:
            axis = frame @ rig.origins[f].axis
            if np.linalg.norm(np.cross(axis, shift)) > 1e-9 * np.linalg.norm(shift):
                return None
        t = frame.T @ shift
        if _translation_columns(rig, k, t, index, placements) is not None:
            return k, t
        frame = frame @ placements[k][:3, :3]
    return None


__all__ = ["scale_direction", "scale_pivot"]
