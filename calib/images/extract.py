"""From one image to spots in metres, with the checks that decide whether to trust it.

Steps: ArUco markers and their sub-pixel corners, undistorted with the
camera model; the robust homography to the screen; bright blobs away from the
markers, refined to sub-pixel and undistorted; their screen coordinates; the
beam labels (:mod:`calib.images.labels`). Distortion is removed from the
detected points (``cv2.undistortPoints``), not by resampling the image: it is
exact for points and spares a 12-megapixel remap.

Every image ends accepted or rejected with its reasons (:data:`REASONS`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calib.images.camera import CameraModel
from calib.images.homography import (ScreenHomography, detect_markers, distort, fit_homography, shrink,
                                     shrink_factor)
from calib.images.labels import MAX_BEAMS, assign
from calib.images.markers import MarkerLayout
from calib.images.poses import ImageFileError
from calib.images.spots import Blob, find_blobs

REASONS = {
    "markers": "too few markers",
    "homography": "homography reprojection error above the threshold",
    "missing": "a spot is missing",
    "saturated": "a spot is saturated",
    "elongated": "a spot is elongated (grazing beam)",
    "border": "a spot touches the image border",
    "extra": "an extra blob",
    "ambiguous": "ambiguous beam identity",
}
"""Rejection codes and what they mean, in the order they are checked."""


@dataclass(frozen=True)
class ExtractionOptions:
    """Thresholds of the per-image pipeline (intensities are fractions of full scale).

    Attributes:
        min_markers: Fewest markers an image needs.
        max_homography_px: Largest reprojection error of a detected marker corner [px].
        ransac_px: RANSAC inlier threshold of the homography fit [px].
        min_contrast: Smallest spot peak above the local background [full scale].
        max_spot_px: Largest spot radius expected [px].
        max_elongation: Largest long/short axis ratio of a spot (a beam at incidence θ gives 1/cos θ).
        saturation: Grey level (0-255) counted as saturated.
        max_saturated: Most saturated pixels a spot may have.
        ambiguity_ratio: The second-best labelling's residual must exceed the best's this many times...
        ambiguity_gap: ...and by this much [m].
        marker_margin: Spots are not searched on the markers and this fraction of their side around them.
        long_side: Markers and spot candidates are found on the image shrunk to about this long side [px].
    """

    min_markers: int = 3
    max_homography_px: float = 1.0
    ransac_px: float = 3.0
    min_contrast: float = 0.1
    max_spot_px: float = 25.0
    max_elongation: float = 2.5
    saturation: int = 250
    max_saturated: int = 0
    ambiguity_ratio: float = 2.0
    ambiguity_gap: float = 0.01
    marker_margin: float = 0.25
    long_side: int = 1024


@dataclass(frozen=True)
class ImageResult:
    """What one image gave.

    Attributes:
        image: File name.
        reasons: Rejection codes (:data:`REASONS`); empty when accepted.
        spots_screen: (k, 2) spots found (y, z) [m]; in beam order when accepted.
        spots_px: (k, 2) the same in the observed image [px].
        n_markers: Markers detected.
        homography_rms_px, homography_max_px: Reprojection errors of the marker corners [px] (NaN without a fit).
        label_residual_m, label_second_m: Pattern residual of the best and second-best labelling [m].
        blobs: The blobs found.
    """

    image: str
    reasons: tuple[str, ...]
    spots_screen: np.ndarray
    spots_px: np.ndarray
    n_markers: int
    homography_rms_px: float = float("nan")
    homography_max_px: float = float("nan")
    label_residual_m: float = float("nan")
    label_second_m: float = float("nan")
    blobs: tuple[Blob, ...] = field(default=(), repr=False)

    @property
    def accepted(self) -> bool:
        return not self.reasons


def read_gray(path: Path, camera: CameraModel | None = None) -> np.ndarray:
    """The image as (H, W) uint8 grey levels (colour is converted by OpenCV).

    Raises:
        ImageFileError: the file is missing or not an image OpenCV can decode,
            or its size is not the camera's.
    """
    import cv2  # heavy optional dependency

    if not path.is_file():
        raise ImageFileError("the image does not exist.", path=path)
    gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise ImageFileError("the image cannot be read (not a PNG or JPEG file OpenCV can decode).", path=path)
    if camera is not None and (gray.shape[1], gray.shape[0]) != tuple(camera.size):
        raise ImageFileError(f"the image is {gray.shape[1]}x{gray.shape[0]} px, the camera "
                             f"{camera.width}x{camera.height}.", path=path, key="camera.size")
    return gray


def marker_mask(shape: tuple[int, int], layout: MarkerLayout, homography: ScreenHomography, camera: CameraModel,
                margin: float, factor: int = 1) -> np.ndarray:
    """Bool mask, True on every marker of the layout (detected or not) and ``margin`` of its side around it.

    Args:
        shape: (H, W) of the mask: the image shrunk by ``factor``.
    """
    import cv2  # heavy optional dependency

    mask = np.zeros(shape, np.uint8)
    grow = layout.size * margin
    for centre, quad in zip(layout.centers, layout.corners()):
        big = centre + (quad - centre) * (1 + 2 * grow / layout.size)
        edge = np.concatenate([np.linspace(big[i], big[(i + 1) % 4], 8, endpoint=False) for i in range(4)])
        px = (distort(camera, homography.to_image(edge)) - (factor - 1) / 2) / factor
        if np.all(np.isfinite(px)):
            cv2.fillPoly(mask, [np.round(px).astype(np.int32)], 1)
    return mask.astype(bool)


def extract_image(gray: np.ndarray, camera: CameraModel, layout: MarkerLayout, n_beams: int,
                  predicted: np.ndarray | None = None, options: ExtractionOptions = ExtractionOptions(),
                  name: str = "") -> ImageResult:
    """Spots of one image, or the reasons to reject it.

    Args:
        gray: (H, W) uint8 image.
        camera: The camera model.
        layout: The markers on the screen.
        n_beams: Spots the image must show.
        predicted: (n_beams, 2) nominal spots (y, z) [m] for the labels; needed when ``n_beams > 1``.
        options: Thresholds.
        name: Image name for the result.
    """
    empty = np.zeros((0, 2))
    factor = shrink_factor(gray.shape, options.long_side)
    small = shrink(gray, factor)
    detection = detect_markers(gray, layout, options.long_side, small)
    if len(detection) < options.min_markers:
        return ImageResult(name, ("markers",), empty, empty, len(detection))
    hom = fit_homography(detection, layout, camera, options.ransac_px)
    if hom is None:
        return ImageResult(name, ("homography",), empty, empty, len(detection))
    fit = {"n_markers": len(detection), "homography_rms_px": hom.rms_px, "homography_max_px": hom.max_px}
    if hom.max_px > options.max_homography_px:
        return ImageResult(name, ("homography",), empty, empty, **fit)
    exclude = marker_mask(small.shape, layout, hom, camera, options.marker_margin, factor)
    blobs = find_blobs(gray, exclude, min_contrast=options.min_contrast, max_spot_px=options.max_spot_px,
                       saturation=options.saturation, long_side=options.long_side, small=small)
    spots_px = np.array([b.centre_px for b in blobs]).reshape(-1, 2)
    spots = hom.to_screen(camera.undistort(spots_px)) if len(blobs) else empty
    reasons = [code for code, bad in (
        ("missing", len(blobs) < n_beams),
        ("saturated", any(b.saturated_pixels > options.max_saturated for b in blobs)),
        ("elongated", any(b.elongation > options.max_elongation for b in blobs)),
        ("border", any(b.on_border for b in blobs)),
        ("extra", len(blobs) > n_beams)) if bad]
    if reasons or n_beams == 1:
        return ImageResult(name, tuple(reasons), spots, spots_px, blobs=tuple(blobs), **fit)
    if predicted is None or n_beams > MAX_BEAMS:
        raise ValueError(f"labelling {n_beams} beams needs their predicted spots (at most {MAX_BEAMS} beams)")
    a = assign(spots, predicted, ratio=options.ambiguity_ratio, min_gap=options.ambiguity_gap)
    order = list(a.order)
    return ImageResult(name, ("ambiguous",) if a.ambiguous else (), spots[order], spots_px[order],
                       label_residual_m=a.residual_m, label_second_m=a.second_m,
                       blobs=tuple(blobs[i] for i in order), **fit)
