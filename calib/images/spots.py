"""Laser spots in an image: bright blobs above the local background, refined to sub-pixel.

Candidates are the connected regions (``cv2.connectedComponentsWithStats``)
where a shrunk copy of the image exceeds the local mean of the pixels off the
markers (``cv2.blur`` over a box four times the largest spot radius) by half
``min_contrast`` (shrinking dims a small spot); a candidate is kept when its
peak (3 x 3 mean) on the full image exceeds the local background by
``min_contrast``, and when it is not a piece of a brighter spot already found. Each candidate is then refined on the
full-resolution image: a plane fitted to the window's border is the local
background, and the centroid of the intensity above it (minus three times the
border's noise, which keeps the weights symmetric about the spot) is the spot
(``cv2.moments``). The second moments give the spot's elongation; the window
is re-centred twice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.images.homography import shrink, shrink_factor


@dataclass(frozen=True)
class Blob:
    """One bright blob.

    Attributes:
        centre_px: (2,) intensity-weighted centroid (u, v) in the observed image [px].
        elongation: Ratio of the long to the short axis (sqrt of the second moments' eigenvalues).
        contrast: Peak above the local background [full scale].
        saturated_pixels: Pixels of the blob at or above the saturation level.
        on_border: The blob's window is cut by the image border.
    """

    centre_px: np.ndarray
    elongation: float
    contrast: float
    saturated_pixels: int
    on_border: bool


def find_blobs(gray: np.ndarray, exclude_small: np.ndarray | None = None, *, min_contrast: float = 0.1,
               max_spot_px: float = 25.0, saturation: int = 250, long_side: int = 1024,
               min_area: int = 2, small: np.ndarray | None = None) -> list[Blob]:
    """Bright blobs in a grey image.

    Args:
        gray: (H, W) uint8 image.
        exclude_small: Boolean mask of the shrunk image, True where blobs are ignored (the markers), or None.
        min_contrast: Smallest peak above the local background [full scale].
        max_spot_px: Largest spot radius expected [px]; the background filter is larger.
        saturation: Grey level counted as saturated.
        long_side: Candidates are found on the image shrunk to about this long side [px].
        min_area: Smallest candidate, in pixels of the shrunk image.
        small: The image already shrunk by :func:`~calib.images.homography.shrink_factor`, if at hand.

    Returns:
        Blobs, brightest first.
    """
    import cv2  # heavy optional dependency

    factor = shrink_factor(gray.shape, long_side)
    small = shrink(gray, factor) if small is None else small
    k = 2 * int(np.ceil(2 * max_spot_px / factor)) + 1  # the box is large beside a spot: a spot barely lifts it
    valid = np.ones(small.shape, np.float32) if exclude_small is None else (~exclude_small).astype(np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):  # the mean of the valid pixels only: markers do not darken it
        background = cv2.blur(small.astype(np.float32) * valid, (k, k)) / cv2.blur(valid, (k, k))
    mask = (small - np.nan_to_num(background, nan=255.0) > 0.5 * min_contrast * 255) & (valid > 0)
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    blobs = []
    for i in range(1, n):
        if stats[i, cv2.CC_STAT_AREA] < min_area:
            continue
        guess = centroids[i] * factor + (factor - 1) / 2
        half = int(max(stats[i, cv2.CC_STAT_WIDTH], stats[i, cv2.CC_STAT_HEIGHT]) * factor + 4)
        blob = refine(gray, guess, half, saturation)
        if blob is not None and blob.contrast >= min_contrast:
            blobs.append((blob, half))
    kept: list[Blob] = []
    for blob, half in sorted(blobs, key=lambda b: -b[0].contrast):  # pieces of one spot refine to one centre
        if all(np.linalg.norm(blob.centre_px - k.centre_px) > half / 2 for k in kept):
            kept.append(blob)
    return kept


def refine(gray: np.ndarray, guess_px: np.ndarray, half: int, saturation: int = 250,
           iterations: int = 3) -> Blob | None:
    """Sub-pixel centroid of the blob near ``guess_px`` in a ``(2 half + 1)`` square window; None if it vanishes."""
    import cv2  # heavy optional dependency

    centre = np.asarray(guess_px, float)
    h, w = gray.shape
    blob = None
    for _ in range(iterations):
        c, r = int(round(centre[0])), int(round(centre[1]))
        r0, r1, c0, c1 = max(r - half, 0), min(r + half + 1, h), max(c - half, 0), min(c + half + 1, w)
        on_border = r0 == 0 or c0 == 0 or r1 == h or c1 == w
        window = gray[r0:r1, c0:c1].astype(np.float32)
        if min(window.shape) < 5:
            return None
        resid, noise = _above_background(window)
        weights = np.maximum(resid - max(3.0 * noise, 1.0), 0.0).astype(np.float32)
        m = cv2.moments(weights)
        if m["m00"] <= 0:
            return blob
        centre = np.array([c0 + m["m10"] / m["m00"], r0 + m["m01"] / m["m00"]])
        cov = np.array([[m["mu20"], m["mu11"]], [m["mu11"], m["mu02"]]]) / m["m00"]
        low, high = np.linalg.eigvalsh(cov)
        peak = float(cv2.blur(resid, (3, 3)).max())  # a 3 x 3 mean: a noise pixel does not pass for a spot
        blob = Blob(centre, float(np.sqrt(max(high, 0.0) / max(low, 1e-12))), peak / 255.0,
                    int(np.count_nonzero((window >= saturation) & (weights > 0))), on_border)
    return blob


def _above_background(window: np.ndarray) -> tuple[np.ndarray, float]:
    """The window minus a plane fitted to its 2-pixel border, and the border's robust noise σ [grey levels]."""
    rows, cols = np.indices(window.shape)
    ring = np.zeros(window.shape, bool)
    ring[:2], ring[-2:], ring[:, :2], ring[:, -2:] = True, True, True, True
    a = np.stack([np.ones(ring.sum()), cols[ring], rows[ring]], axis=1)
    coef, *_ = np.linalg.lstsq(a, window[ring], rcond=None)
    plane = coef[0] + coef[1] * cols + coef[2] * rows
    resid = window - plane
    ring_resid = resid[ring]
    noise = 1.4826 * float(np.median(np.abs(ring_resid - np.median(ring_resid))))
    return resid, noise
