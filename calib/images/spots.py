"""Laser spots in an image: bright blobs above the local background, refined to sub-pixel.

Candidates. The image averaged over 2 x 2 blocks (or, for an odd shrink
factor, blurred 3 x 3) is max-pooled over the blocks of the shrunk image
(``cv2.dilate``), so a small spot keeps its peak wherever it falls
relative to the block grid (a block mean would dilute a σ = 1.5 px spot to a
fifth of its peak). A candidate is a connected region of the search mask where
that peak exceeds the local background by half ``min_contrast``. The
background is the morphological opening of the pooled peaks by a square four
times the largest spot radius: it removes anything smaller (the spots) and
keeps the level of every larger region, so neither the board beside the dark
arm, a marker or a darker wall (a lowered mean would lift it) nor the blocks
astride such an edge (whose peak is the board's) pass for a spot. Only the search mask is looked at: the screen area
mapped into the image, off the markers (:mod:`calib.images.search`).

Refinement, on the full-resolution image, in a ``(2 half + 1)`` square window:
a plane fitted to the window's 2-pixel border is the local background, and the
centroid of the intensity above it (minus three times the border's noise,
which keeps the weights symmetric about the spot) is the spot
(``cv2.moments``); re-centred twice. The second moments give the elongation.
The border's RMS residual about the plane (:attr:`Blob.background_rms`) says
whether that background model holds: an edge, a marker or the arm in the
window leave a step the plane cannot follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Blob:
    """One bright blob.

    Attributes:
        centre_px: (2,) intensity-weighted centroid (u, v) in the observed image [px].
        elongation: Ratio of the long to the short axis (sqrt of the second moments' eigenvalues).
        contrast: Peak (3 x 3 mean) above the local background [full scale].
        saturated_pixels: Pixels of the blob at or above the saturation level.
        on_border: The blob's window is cut by the image border.
        background_rms: RMS residual of the window's border about the fitted plane [grey levels].
        noise: Robust noise of the window's border, from differences of neighbouring pixels [grey levels].
    """

    centre_px: np.ndarray
    elongation: float
    contrast: float
    saturated_pixels: int
    on_border: bool
    background_rms: float = 0.0
    noise: float = 0.0

    def flat(self, tolerance: float) -> bool:
        """True when the border's residual is within ``tolerance`` times its noise (plus 1 grey level and 2 %
        of the spot's peak, what quantisation and the spot's own tail leave)."""
        return self.background_rms <= tolerance * self.noise + 1.0 + 0.02 * self.contrast * 255.0


@dataclass(frozen=True)
class Candidate:
    """A connected region of the candidate mask.

    Attributes:
        centre_px: (2,) its centroid in the full image [px].
        box_px: (4, 2) corners of its bounding box in the full image [px].
    """

    centre_px: np.ndarray
    box_px: np.ndarray


def local_peaks(gray: np.ndarray, factor: int, roi: tuple[int, int, int, int], half: np.ndarray | None = None
                ) -> np.ndarray:
    """The brightest small neighbourhood of each ``factor x factor`` block of ``roi``.

    With an even ``factor`` and ``half`` (the image averaged over 2 x 2 blocks), the max of ``half`` over each
    block (a 2 x 2 mean keeps at least 0.8 of a σ = 1.5 px spot's peak); otherwise the max of the 3 x 3-blurred
    image (at least 0.69).

    Args:
        gray: (H, W) uint8 image.
        factor: Block side [px].
        roi: (x, y, w, h) in blocks (pixels of the shrunk image).
        half: ``gray`` averaged over 2 x 2 blocks, or None.

    Returns:
        (h, w) uint8.
    """
    import cv2  # heavy optional dependency

    x, y, w, h = roi
    if half is not None and factor % 2 == 0:
        source, step = half, factor // 2
        crop = source[y * step:(y + h) * step, x * step:(x + w) * step]
    else:
        step = factor
        crop = cv2.blur(gray[y * step:(y + h) * step, x * step:(x + w) * step], (3, 3))
    if step == 1:
        return np.ascontiguousarray(crop)
    pooled = cv2.dilate(crop, np.ones((step, step), np.uint8), anchor=(0, 0))
    return np.ascontiguousarray(pooled[::step, ::step][:h, :w])


def find_candidates(gray: np.ndarray, factor: int, search: np.ndarray, *, min_contrast: float,
                    spot_radius_px: float, half: np.ndarray | None = None) -> list[Candidate]:
    """Connected regions of ``search`` that are brighter than their surroundings.

    Args:
        gray: (H, W) uint8 image.
        factor: The shrink factor.
        search: Bool mask of ``small``'s shape, True where spots are looked for.
        min_contrast: Smallest spot peak above the background [full scale].
        spot_radius_px: Largest spot radius expected [px]; the background box is four times larger.
        half: ``gray`` averaged over 2 x 2 blocks, if at hand (:func:`local_peaks`).
    """
    import cv2  # heavy optional dependency

    if not search.any():
        return []
    x, y, w, h = cv2.boundingRect(search.astype(np.uint8))
    h = min(h, gray.shape[0] // factor - y)
    w = min(w, gray.shape[1] // factor - x)
    peaks = local_peaks(gray, factor, (x, y, w, h), half)
    k = 2 * int(np.ceil(2 * spot_radius_px / factor)) + 1
    background = cv2.morphologyEx(peaks, cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
    peaks = peaks.astype(np.int16)
    mask = (peaks - background > 0.5 * min_contrast * 255) & search[y:y + h, x:x + w]
    n, _, stats, centroids = cv2.connectedComponentsWithStatsWithAlgorithm(mask.astype(np.uint8), 8, cv2.CV_32S,
                                                                          cv2.CCL_GRANA)
    out = []
    for i in range(1, n):
        c0, r0, cw, ch = (int(v) for v in stats[i, :4])
        corners = np.array([[c0, r0], [c0 + cw, r0], [c0 + cw, r0 + ch], [c0, r0 + ch]], float) + [x, y]
        out.append(Candidate((centroids[i] + [x, y]) * factor + (factor - 1) / 2, corners * factor - 0.5))
    return out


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
        resid, noise, rms = _above_background(window)
        weights = np.maximum(resid - max(3.0 * noise, 1.0), 0.0).astype(np.float32)
        m = cv2.moments(weights)
        if m["m00"] <= 0:
            return blob
        centre = np.array([c0 + m["m10"] / m["m00"], r0 + m["m01"] / m["m00"]])
        cov = np.array([[m["mu20"], m["mu11"]], [m["mu11"], m["mu02"]]]) / m["m00"]
        low, high = np.linalg.eigvalsh(cov)
        peak = float(cv2.blur(resid, (3, 3)).max())  # a 3 x 3 mean: a noise pixel does not pass for a spot
        blob = Blob(centre, float(np.sqrt(max(high, 0.0) / max(low, 1e-12))), peak / 255.0,
                    int(np.count_nonzero((window >= saturation) & (weights > 0))), on_border, rms, noise)
    return blob


def _ring(shape: tuple[int, int]) -> np.ndarray:
    ring = np.zeros(shape, bool)
    ring[:2], ring[-2:], ring[:, :2], ring[:, -2:] = True, True, True, True
    return ring


def _above_background(window: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The window minus a plane fitted to its 2-pixel border; the border's noise σ and RMS residual [grey levels].

    The noise comes from the differences between the border's two rows (columns), robustly (MAD): a step
    across the border changes few of them, so it shows in the RMS residual and not in the noise.
    """
    rows, cols = np.indices(window.shape)
    ring = _ring(window.shape)
    a = np.stack([np.ones(ring.sum()), cols[ring], rows[ring]], axis=1)
    coef, *_ = np.linalg.lstsq(a, window[ring], rcond=None)
    plane = coef[0] + coef[1] * cols + coef[2] * rows
    resid = window - plane
    pairs = np.concatenate([window[0] - window[1], window[-1] - window[-2], window[:, 0] - window[:, 1],
                            window[:, -1] - window[:, -2]])
    noise = 1.4826 * float(np.median(np.abs(pairs - np.median(pairs)))) / np.sqrt(2.0)
    return resid, noise, float(np.sqrt(np.mean(resid[ring] ** 2)))
