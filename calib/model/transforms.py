"""Homogeneous transforms in the paper's convention.

A joint origin is the product ``Trans(x, y, z) · Rx(alpha) · Ry(beta) · Rz(theta)``
(eqs. 1-3 of the paper, with ``x = a`` and ``z = d``). URDF writes rotations as
roll-pitch-yaw, ``Rz(yaw) · Ry(pitch) · Rx(roll)``: a different Euler convention,
converted here and nowhere else.
"""

from __future__ import annotations

import numpy as np

ORIGIN_KINDS = ("x", "y", "z", "alpha", "beta", "theta")
"""The six parameters of a joint origin, in the order of the product above."""


def rot(axis: str, angle: float) -> np.ndarray:
    """Rotation matrix about a principal axis.

    Args:
        axis: ``"x"``, ``"y"`` or ``"z"``.
        angle: [rad].

    Returns:
        (3, 3) rotation matrix.
    """
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    if axis == "z":
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    raise ValueError(f"axis must be 'x', 'y' or 'z', not {axis!r}")


def homogeneous(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(4, 4) transform from a (3, 3) rotation and a (3,) translation [m]."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def origin_matrix(values: np.ndarray) -> np.ndarray:
    """Transform of a joint origin from its six parameters.

    Args:
        values: (6,) ``x, y, z`` [m] and ``alpha, beta, theta`` [rad].

    Returns:
        (4, 4) ``Trans(x, y, z) · Rx(alpha) · Ry(beta) · Rz(theta)``.
    """
    x, y, z, alpha, beta, theta = np.asarray(values, dtype=float)
    R = rot("x", alpha) @ rot("y", beta) @ rot("z", theta)
    return homogeneous(R, np.array([x, y, z]))


def origin_parameters(T: np.ndarray) -> np.ndarray:
    """Inverse of :func:`origin_matrix`: the six parameters of a transform.

    Uses the branch ``|beta| <= pi/2``. At ``|beta| = pi/2`` (gimbal lock) the
    split between alpha and theta is not unique; theta is then set to 0.

    Args:
        T: (4, 4) homogeneous transform.

    Returns:
        (6,) ``x, y, z`` [m], ``alpha, beta, theta`` [rad].
    """
    R = np.asarray(T, dtype=float)[:3, :3]
    cb = np.hypot(R[0, 0], R[0, 1])
    beta = np.arctan2(R[0, 2], cb)
    if cb > 1e-12:
        alpha = np.arctan2(-R[1, 2], R[2, 2])
        theta = np.arctan2(-R[0, 1], R[0, 0])
    else:
        alpha = np.arctan2(R[2, 1], R[1, 1])
        theta = 0.0
    return np.array([T[0, 3], T[1, 3], T[2, 3], alpha, beta, theta])


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of URDF roll-pitch-yaw angles [rad]: ``Rz(y) · Ry(p) · Rx(r)``."""
    r, p, y = np.asarray(rpy, dtype=float)
    return rot("z", y) @ rot("y", p) @ rot("x", r)


def matrix_rpy(R: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw [rad] of a (3, 3) rotation: the inverse of :func:`rpy_matrix`.

    Branch ``|pitch| <= pi/2``. At pitch ±90° only ``roll ∓ yaw`` is defined;
    yaw is then 0, and the rotation is still reproduced exactly.
    """
    R = np.asarray(R, dtype=float)
    cp = np.hypot(R[0, 0], R[1, 0])
    pitch = np.arctan2(-R[2, 0], cp)
    if cp > 1e-12:
        return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])
    return np.array([np.arctan2(-R[1, 2], R[1, 1]), pitch, 0.0])


def rpy_near(R: np.ndarray, reference) -> np.ndarray:
    """URDF roll-pitch-yaw [rad] of a (3, 3) rotation, written as close to ``reference`` (3,) [rad] as it can be.

    A rotation has two roll-pitch-yaw triples, :func:`matrix_rpy`'s ``(r, p, y)`` and ``(r + π, π - p, y + π)``,
    each angle also up to 2π. Of these, the one nearest ``reference`` (the value a file had: each angle within π
    of it, the triple of least squared distance) is returned, :func:`matrix_rpy`'s own values when they are it, so that a rotation the calibration turned by a
    little is written as a little change of the file's numbers (a module at pitch 90°: ``[0, 1.59, -0.02]``, not
    ``[π, 1.55, 3.12]``). ``rpy_matrix`` of the result is ``R`` to rounding.
    """
    reference = np.asarray(reference, dtype=float)
    r, p, y = matrix_rpy(R)
    best = None
    for candidate in (np.array([r, p, y]), np.array([r + np.pi, np.pi - p, y + np.pi])):
        turns = np.round((reference - candidate) / (2 * np.pi))  # whole turns towards the reference
        near = np.where(turns == 0, candidate, candidate + 2 * np.pi * turns)  # no turn: the values as computed
        if best is None or np.sum((near - reference) ** 2) < np.sum((best - reference) ** 2):
            best = near
    return best


def xyz_rpy_matrix(xyz: np.ndarray, rpy: np.ndarray) -> np.ndarray:
    """(4, 4) transform of a URDF ``<origin xyz=... rpy=...>``."""
    return homogeneous(rpy_matrix(rpy), np.asarray(xyz, dtype=float))


def inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a (4, 4) rigid transform."""
    R = T[:3, :3]
    return homogeneous(R.T, -R.T @ T[:3, 3])
