"""The screen: beam-plane intersection (eqs. 8-9), the spot Jacobian Jac2 (eq. 12)
and the measurability of a beam.

All quantities are in the screen frame {0}, whose plane x = 0 is the screen.
A beam is the z axis of its laser frame: it leaves the laser origin ``p`` along
the unit direction ``z``; its spot is ``p + k z`` with ``k = -p_x / z_x``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OK, BEHIND, GRAZING, OUTSIDE = 0, 1, 2, 3
REASONS = {BEHIND: "behind", GRAZING: "grazing", OUTSIDE: "outside"}
_TINY = 1e-12


@dataclass(frozen=True)
class Screen:
    """Where the screen is and which spots on it can be measured.

    Attributes:
        root_M_screen: (4, 4) placement of the screen frame in the URDF root frame.
        center: (2,) centre of the measurable area, (y, z) in the screen frame [m].
        size: (2,) width along y and height along z of the measurable area [m].
        max_incidence: Largest angle between a beam and the screen normal [rad].
    """

    root_M_screen: np.ndarray
    center: np.ndarray
    size: np.ndarray
    max_incidence: float = np.deg2rad(60.0)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 2) ``[[y_min, y_max], [z_min, z_max]]`` [m]."""
        half = np.asarray(self.size) / 2.0
        c = np.asarray(self.center)
        return np.stack([c - half, c + half], axis=1)


def _safe(zx: np.ndarray) -> np.ndarray:
    """z_x pushed away from 0, so that divisions stay finite near grazing."""
    return np.where(np.abs(zx) < _TINY, np.where(zx < 0, -_TINY, _TINY), zx)


def intersect(p: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where beams meet the plane x = 0 (eq. 9).

    Args:
        p: (..., 3) laser origins in the screen frame [m].
        z: (..., 3) unit beam directions in the screen frame.

    Returns:
        k: (...) distance along the beam to the plane [m] (negative: behind).
        spots: (..., 2) (y, z) of the intersection [m]. Always finite: near
            grazing incidence the values are huge but finite, and
            :func:`classify` flags the beam.
    """
    zx = _safe(z[..., 0])
    k = -p[..., 0] / zx
    spots = p[..., 1:] + k[..., None] * z[..., 1:]
    return k, spots


def classify(p: np.ndarray, z: np.ndarray, screen: Screen) -> np.ndarray:
    """Measurability code of each beam: OK, BEHIND, GRAZING or OUTSIDE.

    Args:
        p: (..., 3) laser origins in the screen frame [m].
        z: (..., 3) unit beam directions in the screen frame.
        screen: The measurable area and incidence limit.

    Returns:
        (...) int8 codes; the first failing test wins, in the order above.
    """
    k, spots = intersect(p, z)
    lo, hi = screen.bounds[:, 0], screen.bounds[:, 1]
    inside = np.all((spots >= lo) & (spots <= hi), axis=-1)
    grazing = np.abs(z[..., 0]) < np.cos(screen.max_incidence)
    codes = np.full(k.shape, OK, dtype=np.int8)
    codes[~inside] = OUTSIDE
    codes[grazing] = GRAZING
    codes[~(k > 0)] = BEHIND
    return codes


def jac2(p: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Jac2 of eq. (12): spot velocity from the laser frame's velocity.

    The twist is ``(v, w)``: the linear velocity of the laser origin and the
    angular velocity, both in the screen frame (Pinocchio's
    ``LOCAL_WORLD_ALIGNED``).

    Args:
        p: (..., 3) laser origins in the screen frame [m].
        z: (..., 3) unit beam directions in the screen frame.

    Returns:
        (..., 2, 6) d(spot_y, spot_z) / d(v, w).
    """
    zx, zy, zz = _safe(z[..., 0]), z[..., 1], z[..., 2]
    px = p[..., 0]
    r = px / zx
    r2 = px / zx**2
    J = np.zeros(z.shape[:-1] + (2, 6))
    J[..., 0, 0] = -zy / zx
    J[..., 0, 1] = 1.0
    J[..., 0, 3] = zz * r
    J[..., 0, 4] = zz * zy * r2
    J[..., 0, 5] = -(1.0 - zz**2) * r2
    J[..., 1, 0] = -zz / zx
    J[..., 1, 2] = 1.0
    J[..., 1, 3] = -zy * r
    J[..., 1, 4] = (1.0 - zy**2) * r2
    J[..., 1, 5] = -zz * zy * r2
    return J
