"""From one image to spots in metres, with the checks that decide whether to trust it.

Steps: ArUco markers and their sub-pixel corners, undistorted with the
camera model; the robust homography to the screen; bright blobs in the screen
area off the markers (:mod:`calib.images.search`), those too large on the
screen dropped, the rest refined to sub-pixel (:mod:`calib.images.spots`) and
undistorted; their screen coordinates; the checks of each spot (its window,
its distance to the area's edge and to the markers, the flatness of its
background); the beam labels (:mod:`calib.images.labels`). Distortion is removed from the
detected points (``cv2.undistortPoints``), not by resampling the image: it is
exact for points and spares a 12-megapixel remap.

Every image ends accepted or rejected with its reasons (:data:`REASONS`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from calib.images.camera import CameraModel
from calib.images.homography import ScreenHomography, detect_markers, fit_homography, shrink, shrink_factor
from calib.images.labels import MAX_BEAMS, assign
from calib.images.markers import MarkerLayout
from calib.images.poses import ImageFileError
from calib.images.search import ScreenArea, marker_distance, metres_per_px, search_mask
from calib.images.spots import Blob, find_candidates, refine
from calib.model.setup_file import SpotsSpec

REASONS = {
    "markers": "too few markers",
    "homography": "homography reprojection error above the threshold",
    "missing": "a spot is missing",
    "saturated": "a spot is saturated",
    "elongated": "a spot is elongated (grazing beam)",
    "border": "a spot touches the image border",
    "edge": "a spot is too close to the screen edge",
    "marker": "a spot is too close to a marker",
    "background": "a blob on a background that is not flat (partly hidden by the arm?) was not taken for a spot",
    "extra": "an extra blob",
    "ambiguous": "ambiguous beam identity",
}
"""Rejection codes and what they mean, in the order they are checked."""


@dataclass(frozen=True)
class ExtractionOptions:
    """Thresholds of the per-image pipeline (intensities are fractions of full scale).

    The spot keys come from the setup's ``[spots]`` section (:meth:`from_spec`).

    Attributes:
        min_markers: Fewest markers an image needs.
        max_homography_px: Largest reprojection error of a detected marker corner [px].
        ransac_px: RANSAC inlier threshold of the homography fit [px].
        min_contrast: Smallest spot peak above the local background [full scale]; a blob is kept when its
            3 x 3 mean peak reaches 0.65 of it (what that mean leaves of a σ = 1.5 px spot's peak).
        spot_size_mm: Largest expected spot diameter (4 σ) on the screen [mm]; a bright region more than
            three times as wide on the screen is not a spot and is dropped before any refinement.
        window_mm: Half-width of the refinement window on the screen [mm]; at least 0.9 times the side of the
            candidate region (so that it holds a grazing beam's elongated spot).
        edge_margin_mm: A spot closer than this to the edge of the screen area is rejected [mm].
        marker_margin_mm: A spot closer than this to a marker is rejected [mm].
        channel: Colour channel of the spots (``"gray"``, ``"red"``, ``"green"``, ``"blue"``).
        flat_tolerance: The window's border may depart from a plane by this many times its noise
            (:meth:`calib.images.spots.Blob.flat`).
        max_elongation: Largest long/short axis ratio of a spot (a beam at incidence θ gives 1/cos θ).
        saturation: Grey level (0-255) counted as saturated.
        max_saturated: Most saturated pixels a spot may have.
        ambiguity_ratio: The second-best labelling's residual must exceed the best's this many times...
        ambiguity_gap: ...and by this much [m].
        long_side: Markers and spot candidates are found on the image shrunk to about this long side [px].
        max_candidates: Candidates refined at most; an image with more has extra blobs.
    """

    min_markers: int = 3
    max_homography_px: float = 1.0
    ransac_px: float = 3.0
    # the setup's [spots] keys: their defaults are SpotsSpec's (one source for both)
    min_contrast: float = SpotsSpec.min_contrast
    spot_size_mm: float = SpotsSpec.spot_size_mm
    window_mm: float = SpotsSpec.window_mm
    edge_margin_mm: float = SpotsSpec.edge_margin_mm
    marker_margin_mm: float = SpotsSpec.marker_margin_mm
    channel: str = SpotsSpec.channel
    flat_tolerance: float = 3.0
    max_elongation: float = 2.5
    saturation: int = 250
    max_saturated: int = 0
    ambiguity_ratio: float = 2.0
    ambiguity_gap: float = 0.01
    long_side: int = 1024
    max_candidates: int = 40

    @classmethod
    def from_spec(cls, spec: SpotsSpec, **overrides) -> "ExtractionOptions":
        """The options of a setup's ``[spots]`` section."""
        return cls(**{**{f.name: getattr(spec, f.name) for f in fields(spec)}, **overrides})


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
        dropped: Bright regions that were not taken for spots: too large on the screen (dropped before any
            refinement), or on a background that is not flat away from the edge and the markers.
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
    dropped: int = 0

    @property
    def accepted(self) -> bool:
        return not self.reasons


def read_image(path: Path, camera: CameraModel | None = None) -> np.ndarray:
    """The image as decoded: (H, W) uint8 grey levels, or (H, W, 3) uint8 BGR for a colour file.

    Raises:
        ImageFileError: the file is missing or not an image OpenCV can decode,
            or its size is not the camera's.
    """
    import cv2  # heavy optional dependency

    if not path.is_file():
        raise ImageFileError("the image does not exist.", path=path)
    image = cv2.imread(str(path), cv2.IMREAD_ANYCOLOR)
    if image is None or image.dtype != np.uint8:
        raise ImageFileError("the image cannot be read (not an 8-bit PNG or JPEG file OpenCV can decode).",
                             path=path)
    if camera is not None and (image.shape[1], image.shape[0]) != tuple(camera.size):
        raise ImageFileError(f"the image is {image.shape[1]}x{image.shape[0]} px, the camera "
                             f"{camera.width}x{camera.height}.", path=path, key="camera.size")
    return image


def read_gray(path: Path, camera: CameraModel | None = None) -> np.ndarray:
    """The image as (H, W) uint8 grey levels (colour is converted by OpenCV); see :func:`read_image`."""
    return to_gray(read_image(path, camera))


def to_gray(image: np.ndarray) -> np.ndarray:
    """(H, W) grey levels of a grey or BGR image."""
    import cv2  # heavy optional dependency

    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def spot_channel(image: np.ndarray, gray: np.ndarray, channel: str) -> np.ndarray:
    """(H, W) the plane the spots are found in: ``gray``, or one colour of a BGR image."""
    if image.ndim == 2 or channel == "gray":
        return gray
    return np.ascontiguousarray(image[..., {"blue": 0, "green": 1, "red": 2}[channel]])


def extract_image(image: np.ndarray, camera: CameraModel, layout: MarkerLayout, n_beams: int,
                  predicted: np.ndarray | None = None, options: ExtractionOptions = ExtractionOptions(),
                  name: str = "", area: ScreenArea | None = None) -> ImageResult:
    """Spots of one image, or the reasons to reject it.

    Args:
        image: (H, W) uint8 grey image, or (H, W, 3) uint8 BGR.
        camera: The camera model.
        layout: The markers on the screen.
        n_beams: Spots the image must show.
        predicted: (n_beams, 2) nominal spots (y, z) [m] for the labels; needed when ``n_beams > 1``.
        options: Thresholds.
        name: Image name for the result.
        area: The screen area spots are searched in (``[screen]`` center and size); None: the whole image.
    """
    empty = np.zeros((0, 2))
    gray = to_gray(image)
    factor = shrink_factor(gray.shape, options.long_side)
    half = shrink(gray, 2) if factor % 2 == 0 else None  # OpenCV halves an image several times faster
    small = shrink(gray, factor) if half is None else shrink(half, factor // 2)
    detection = detect_markers(gray, layout, options.long_side, small)
    if len(detection) < options.min_markers:
        return ImageResult(name, ("markers",), empty, empty, len(detection))
    hom = fit_homography(detection, layout, camera, options.ransac_px)
    if hom is None:
        return ImageResult(name, ("homography",), empty, empty, len(detection))
    fit = {"n_markers": len(detection), "homography_rms_px": hom.rms_px, "homography_max_px": hom.max_px}
    if hom.max_px > options.max_homography_px:
        return ImageResult(name, ("homography",), empty, empty, **fit)
    plane = spot_channel(image, gray, options.channel)
    if half is not None and plane is not gray:
        half = shrink(plane, 2)
    found, dropped, crowded = _spots(plane, half, small.shape, factor, hom, camera, layout, area, options)
    found_px = np.array([b.centre_px for b in found]).reshape(-1, 2)
    found_screen = hom.to_screen(camera.undistort(found_px)) if len(found) else empty
    edge = area.inside_distance(found_screen) if area is not None else np.full(len(found), np.inf)
    near_edge = edge < options.edge_margin_mm * 1e-3
    near_marker = marker_distance(layout, found_screen) < options.marker_margin_mm * 1e-3
    flat = np.array([b.flat(options.flat_tolerance) for b in found], bool)
    blobs = [b for b, k in zip(found, flat) if k]  # a blob on a step (an edge, the arm, a marker) is not measured
    spots, spots_px = found_screen[flat], found_px[flat]
    missing = len(blobs) < n_beams
    why = ~flat & missing  # what the blobs not taken may have been: a spot cut by the border, near an edge...
    on_border = np.array([b.on_border for b in found], bool)
    reasons = [code for code, bad in (
        ("missing", missing),
        ("saturated", any(b.saturated_pixels > options.max_saturated for b in blobs)),
        ("elongated", any(b.elongation > options.max_elongation for b in blobs)),
        ("border", np.any(on_border & (flat | why))),
        ("edge", np.any(near_edge & (flat | why))),
        ("marker", np.any(near_marker & (flat | why))),
        ("background", np.any(why & ~near_edge & ~near_marker & ~on_border)),
        ("extra", crowded or len(blobs) > n_beams)) if bad]
    fit["dropped"] = dropped + int((~flat).sum())
    if reasons or n_beams == 1:
        return ImageResult(name, tuple(reasons), spots, spots_px, blobs=tuple(blobs), **fit)
    if predicted is None or n_beams > MAX_BEAMS:
        raise ValueError(f"labelling {n_beams} beams needs their predicted spots (at most {MAX_BEAMS} beams)")
    a = assign(spots, predicted, ratio=options.ambiguity_ratio, min_gap=options.ambiguity_gap)
    order = list(a.order)
    return ImageResult(name, ("ambiguous",) if a.ambiguous else (), spots[order], spots_px[order],
                       label_residual_m=a.residual_m, label_second_m=a.second_m,
                       blobs=tuple(blobs[i] for i in order), **fit)


def _spots(plane: np.ndarray, half: np.ndarray | None, small_shape: tuple[int, int], factor: int, hom: ScreenHomography, camera: CameraModel,
           layout: MarkerLayout, area: ScreenArea | None, options: ExtractionOptions) -> tuple[list[Blob], int, bool]:
    """The refined blobs of the search area, brightest first; the regions dropped for their size; whether
    there were more candidates than ``options.max_candidates`` (none is then refined)."""
    search = search_mask(small_shape, factor, hom, camera, layout, area)
    centre_px = np.array([[camera.width / 2, camera.height / 2]])
    spot_px = options.spot_size_mm * 1e-3 / 2 / metres_per_px(hom, camera, centre_px)[0]
    candidates = find_candidates(plane, factor, search, min_contrast=options.min_contrast,
                                 spot_radius_px=spot_px, half=half)
    if not candidates:
        return [], 0, False
    boxes = hom.to_screen(camera.undistort(np.concatenate([c.box_px for c in candidates]))).reshape(-1, 4, 2)
    extent = np.ptp(boxes, axis=1).max(axis=1)  # the region's size on the screen [m]
    keep = [c for c, e in zip(candidates, extent) if e <= 3 * options.spot_size_mm * 1e-3]
    dropped = len(candidates) - len(keep)
    if not keep or len(keep) > options.max_candidates:
        return [], dropped, len(keep) > options.max_candidates
    guesses = np.array([c.centre_px for c in keep])
    scale = metres_per_px(hom, camera, guesses)
    box = np.array([np.ptp(c.box_px, axis=0).max() for c in keep])  # ±1.2 σ to ±2 σ of a spot, elongated or not
    halves = np.clip(np.round(np.maximum(options.window_mm * 1e-3 / scale, 0.9 * box)), 4, 200).astype(int)
    found = []
    for guess, half in zip(guesses, halves):
        blob = refine(plane, guess, int(half), options.saturation)
        if blob is not None and blob.contrast >= 0.65 * options.min_contrast:
            found.append((blob, half))
    kept: list[Blob] = []
    for blob, half in sorted(found, key=lambda b: -b[0].contrast):  # pieces of one spot refine to one centre
        if all(np.linalg.norm(blob.centre_px - k.centre_px) > half / 2 for k in kept):
            kept.append(blob)
    return kept, dropped, False
