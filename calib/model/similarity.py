"""The robot scaled about its first movable joint: the one motion of the errors that changes no angle.

Scaling every translation of the origins after the first movable joint by ``s`` maps every point the chain
carries to ``c + s (p - c)``, ``c`` the first movable joint's frame origin (on its axis), at every
configuration of revolute joints: the arm keeps its shape and grows about ``c``. A measurement that sees only
heights above planes whose distances are all unknown cannot tell the two robots apart (every plane moves to
``s d + (1 - s) n·c`` and every height residual is multiplied by ``s``): that is a plane set's overall scale
(:func:`calib.measurements.kinds.plane.symmetries`). A prismatic joint after the pivot breaks the similarity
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
    ``c - centre`` per unit of scale, through the first origin's translation. None when the similarity cannot be
    written with the selection (a prismatic joint after the pivot, a nonzero translation whose parameter is not
    selected, no pivot).
    """
    f = _first_movable(rig)
    c = scale_pivot(rig)
    if c is None or any(o.motion == "prismatic" for o in rig.origins[f + 1:]):
        return None
    index = {name: i for i, name in enumerate(rig.parameters.names)}
    placements = rig.actual_placements(None)
    out = np.zeros(len(rig.parameters))
    moves = [(o, M[:3, 3]) for o, M in zip(rig.origins[f + 1:], placements[f + 1:])]
    if centre is not None and np.linalg.norm(c - centre) > 1e-12:
        moves.insert(0, (rig.origins[0], c - np.asarray(centre, dtype=float)))  # a translation of everything
    for o, t in moves:
        M = placements[rig.origins.index(o)]
        t = t if rig.parameters.error_model == "euler" else M[:3, :3].T @ t
        for axis, value in zip("xyz", t):
            if abs(value) <= 1e-12:
                continue
            name = f"{o.joint}.{axis}"
            if name not in index:
                return None
            out[index[name]] += value
    return out


__all__ = ["scale_direction", "scale_pivot"]
