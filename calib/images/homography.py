"""The screen's ArUco markers in an image, and the homography from image to screen.

Markers are detected with ``cv2.aruco.ArucoDetector`` on a copy of the image
shrunk by an integer factor (large images detect ten times faster), their
corners refined with ``cv2.cornerSubPix`` on the full-resolution image, then
undistorted with the camera model. ``cv2.findHomography`` (RANSAC, then
Levenberg-Marquardt on the inliers) fits the map from screen (y, z) to ideal
pixels; its check is the reprojection error of *every* detected corner, so a
marker that is not where the setup says is reported, not hidden.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.images.camera import CameraModel
from calib.images.markers import MarkerLayout, aruco_dictionary


@dataclass(frozen=True)
class MarkerDetection:
    """Markers found in one image.

    Attributes:
        ids: (m,) ids of the layout's markers that were found (unknown ids are dropped).
        corners_px: (m, 4, 2) corners in the observed (distorted) image [px], OpenCV's order.
    """

    ids: np.ndarray
    corners_px: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)


def shrink_factor(shape: tuple[int, ...], long_side: int) -> int:
    """The integer factor that brings the image's long side to about ``long_side`` pixels (at least 1)."""
    return max(1, int(round(max(shape[:2]) / long_side)))


def shrink(gray: np.ndarray, factor: int) -> np.ndarray:
    """``gray`` averaged over ``factor x factor`` blocks (``cv2.INTER_AREA``)."""
    import cv2  # heavy optional dependency

    if factor == 1:
        return gray
    return cv2.resize(gray, (gray.shape[1] // factor, gray.shape[0] // factor), interpolation=cv2.INTER_AREA)


def detect_markers(gray: np.ndarray, layout: MarkerLayout, long_side: int = 1024,
                   small: np.ndarray | None = None) -> MarkerDetection:
    """Find the layout's markers in a grey image and refine their corners to sub-pixel.

    Args:
        gray: (H, W) uint8 image.
        layout: The markers on the screen.
        long_side: Detection runs on the image shrunk to about this long side [px].
        small: The image already shrunk by :func:`shrink_factor`, if at hand.
    """
    import cv2  # heavy optional dependency

    factor = shrink_factor(gray.shape, long_side)
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(layout.dictionary), cv2.aruco.DetectorParameters())
    corners, ids, _ = detector.detectMarkers(shrink(gray, factor) if small is None else small)
    if ids is None or len(ids) == 0:
        return MarkerDetection(np.zeros(0, int), np.zeros((0, 4, 2)))
    ids = ids.ravel()
    keep = [i for i, marker in enumerate(ids) if layout.index_of(int(marker)) is not None]
    _, first = np.unique(ids[keep], return_index=True)  # a duplicated id keeps its first sighting
    keep = [keep[i] for i in sorted(first)]
    corners_px = np.array([corners[i].reshape(4, 2) for i in keep], dtype=np.float64) * factor + (factor - 1) / 2
    side_px = np.linalg.norm(np.diff(corners_px, axis=1, append=corners_px[:, :1]), axis=-1).mean(axis=1)
    refined = np.empty_like(corners_px)
    for k, (quad, side) in enumerate(zip(corners_px, side_px)):
        cell = side / (layout.bits + 2)
        win = int(np.clip(round(0.4 * cell), 2, 10))
        pts = np.ascontiguousarray(quad.reshape(-1, 1, 2), dtype=np.float32)
        cv2.cornerSubPix(gray, pts, (win, win), (-1, -1), (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-3))
        refined[k] = pts.reshape(4, 2)
    return MarkerDetection(ids[keep].astype(int), refined)


@dataclass(frozen=True)
class ScreenHomography:
    """The map between screen coordinates and ideal (undistorted) pixels of one image.

    Attributes:
        screen_H_image: (3, 3) ideal pixels -> screen (y, z) [m].
        image_H_screen: (3, 3) screen (y, z) [m] -> ideal pixels.
        n_markers: Markers used.
        inliers: Corners RANSAC kept.
        rms_px: RMS reprojection error of every detected corner [px].
        max_px: Largest reprojection error of a detected corner [px].
    """

    screen_H_image: np.ndarray
    image_H_screen: np.ndarray
    n_markers: int
    inliers: int
    rms_px: float
    max_px: float

    def to_screen(self, ideal_px: np.ndarray) -> np.ndarray:
        """(n, 2) screen (y, z) [m] of (n, 2) ideal pixels."""
        return _apply(self.screen_H_image, ideal_px)

    def to_image(self, screen_yz: np.ndarray) -> np.ndarray:
        """(n, 2) ideal pixels of (n, 2) screen points (y, z) [m]."""
        return _apply(self.image_H_screen, screen_yz)


def _apply(h: np.ndarray, points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, float).reshape(-1, 2) @ h[:, :2].T + h[:, 2]
    return p[:, :2] / p[:, 2:]


def fit_homography(detection: MarkerDetection, layout: MarkerLayout, camera: CameraModel,
                   ransac_px: float = 3.0) -> ScreenHomography | None:
    """Fit screen -> ideal pixels on the detected corners; None with fewer than 4 corners or a degenerate fit."""
    import cv2  # heavy optional dependency

    if len(detection) == 0:
        return None
    screen = layout.corners()[[layout.index_of(int(i)) for i in detection.ids]].reshape(-1, 2)
    ideal = camera.undistort(detection.corners_px.reshape(-1, 2))
    h, mask = cv2.findHomography(screen, ideal, cv2.RANSAC, ransac_px)
    if h is None or abs(np.linalg.det(h)) < 1e-300:
        return None
    err = np.linalg.norm(_apply(h, screen) - ideal, axis=1)
    return ScreenHomography(np.linalg.inv(h), h, len(detection), int(mask.sum()), float(np.sqrt(np.mean(err**2))),
                            float(err.max()))


def distort(camera: CameraModel, ideal_px: np.ndarray) -> np.ndarray:
    """(n, 2) observed pixels of (n, 2) ideal pixels: the inverse of :meth:`CameraModel.undistort`."""
    k = camera.matrix
    ideal_px = np.asarray(ideal_px, float).reshape(-1, 2)
    y = (ideal_px[:, 1] - k[1, 2]) / k[1, 1]
    x = (ideal_px[:, 0] - k[0, 2] - k[0, 1] * y) / k[0, 0]
    return camera.project(np.stack([x, y, np.ones_like(x)], axis=1))
