"""Where spots are looked for: the screen area mapped into the image, off the markers, and what is near.

Once the markers give the homography, the ``[screen]`` area (``center`` ±
``size`` / 2) is drawn into the shrunk image and eroded by two of its pixels,
so that nothing outside it (the wall, a lamp, the robot) is ever a candidate;
every marker of the layout, detected or not, is cut out with two pixels of the
shrunk image around it. Spots found in the margins that remain (closer to the area's
edge or to a marker than the ``[spots]`` margins) are then rejected with that
reason, not searched for silently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.images.camera import CameraModel
from calib.images.homography import ScreenHomography, distort
from calib.images.markers import MarkerLayout


@dataclass(frozen=True)
class ScreenArea:
    """The rectangle of the screen the spots may fall on.

    Attributes:
        low: (2,) smallest (y, z) [m].
        high: (2,) largest (y, z) [m].
    """

    low: np.ndarray
    high: np.ndarray

    @classmethod
    def from_center(cls, center: np.ndarray, size: np.ndarray) -> "ScreenArea":
        """The area of ``[screen]``'s ``center`` and ``size`` [m]."""
        center, size = np.asarray(center, float), np.asarray(size, float)
        return cls(center - size / 2, center + size / 2)

    def inside_distance(self, yz: np.ndarray) -> np.ndarray:
        """(n,) distance of (n, 2) points to the nearest edge [m], negative outside."""
        yz = np.asarray(yz, float).reshape(-1, 2)
        return np.minimum(yz - self.low, self.high - yz).min(axis=1)

    def outline(self, per_side: int = 64) -> np.ndarray:
        """(4 per_side, 2) points along the edge (y, z) [m]."""
        c = np.array([self.low, [self.high[0], self.low[1]], self.high, [self.low[0], self.high[1]]])
        return _outline(c, per_side)


def marker_distance(layout: MarkerLayout, yz: np.ndarray) -> np.ndarray:
    """(n,) distance of (n, 2) screen points to the nearest marker's outer square [m] (0 on a marker)."""
    d = np.abs(np.asarray(yz, float).reshape(-1, 1, 2) - layout.centers[None]) - layout.size / 2
    return np.linalg.norm(np.maximum(d, 0.0), axis=-1).min(axis=1)


def _outline(corners: np.ndarray, per_side: int) -> np.ndarray:
    return np.concatenate([np.linspace(corners[i], corners[(i + 1) % 4], per_side, endpoint=False)
                           for i in range(4)])


def _to_small(points_screen: np.ndarray, homography: ScreenHomography, camera: CameraModel, factor: int
              ) -> np.ndarray | None:
    """Shrunk-image pixels of screen points, the ideal pixels clamped to the image and a tenth around it
    (beyond it the distortion polynomial may fold back); None when a point is behind the camera."""
    h = homography.image_H_screen
    p = np.asarray(points_screen, float) @ h[:, :2].T + h[:, 2]
    if np.any(p[:, 2] * np.sign(p[:, 2].mean()) <= 0):
        return None
    ideal = p[:, :2] / p[:, 2:]
    w, hh = camera.size
    ideal = np.clip(ideal, [-0.1 * w, -0.1 * hh], [1.1 * w, 1.1 * hh])
    return (distort(camera, ideal) - (factor - 1) / 2) / factor


def search_mask(shape: tuple[int, int], factor: int, homography: ScreenHomography, camera: CameraModel,
                layout: MarkerLayout, area: ScreenArea | None) -> np.ndarray:
    """Bool mask of the shrunk image, True where spots are searched for.

    Args:
        shape: (h, w) of the shrunk image.
        factor: The shrink factor.
        area: The screen area, or None for the whole image.
    """
    import cv2  # heavy optional dependency

    mask = np.zeros(shape, np.uint8)
    px = None if area is None else _to_small(area.outline(), homography, camera, factor)
    if px is None:
        mask[:] = 1
        mask[:2], mask[-2:], mask[:, :2], mask[:, -2:] = 0, 0, 0, 0
    else:
        outline = [np.round(px).astype(np.int32)]
        cv2.fillPoly(mask, outline, 1)
        cv2.polylines(mask, outline, True, 0, thickness=5)  # two pixels inside the edge
    for quad in layout.corners():
        q = _to_small(_outline(quad, 8), homography, camera, factor)
        if q is not None:
            outline = [np.round(q).astype(np.int32)]
            cv2.fillPoly(mask, outline, 0)
            cv2.polylines(mask, outline, True, 0, thickness=5)  # and two around the marker
    return mask > 0


def metres_per_px(homography: ScreenHomography, camera: CameraModel, points_px: np.ndarray) -> np.ndarray:
    """(n,) size on the screen of one pixel at (n, 2) observed pixels [m] (the root of the local area scale)."""
    p = np.asarray(points_px, float).reshape(-1, 2)
    ideal = camera.undistort(np.concatenate([p, p + [1.0, 0.0], p + [0.0, 1.0]]))
    s = homography.to_screen(ideal).reshape(3, -1, 2)
    du, dv = s[1] - s[0], s[2] - s[0]
    return np.sqrt(np.abs(du[:, 0] * dv[:, 1] - du[:, 1] * dv[:, 0]))
