"""Distance statistics of the paper's tables, and the accuracy the parameter
covariance predicts (the Cramér-Rao prediction).

For a calibrated model with estimation error ``d ~ N(0, C)``, the spot error of
beam l at pose q is ``J_l(q) d``, Gaussian with 2 x 2 covariance
``S = J_l C J_lᵀ``. Its expected length, with ``a² >= b²`` the eigenvalues of S,
is ``sqrt(2/π) · a · E(1 - b²/a²)``, E the complete elliptic integral of the
second kind. Averaged over a set of poses, that is the mean distance error a
calibration with covariance C should show there: no extra test poses needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.rig import Rig


@dataclass(frozen=True)
class DistanceStats:
    """Per-beam statistics of spot distances, as in Tables II and IV.

    Attributes:
        lasers: Beam names.
        mean: (L,) mean distance [m].
        std: (L,) standard deviation of the distance [m] (ddof = 0).
        max: (L,) largest distance [m].
        n: Number of poses.
    """

    lasers: tuple[str, ...]
    mean: np.ndarray
    std: np.ndarray
    max: np.ndarray
    n: int

    def as_dict(self, unit: float = 1e-3) -> dict[str, dict[str, float]]:
        """``{laser: {mean, std, max}}`` in ``unit`` (default mm)."""
        return {l: {"mean": float(self.mean[i] / unit), "std": float(self.std[i] / unit),
                    "max": float(self.max[i] / unit)} for i, l in enumerate(self.lasers)}


def distance_stats(spots_a: np.ndarray, spots_b: np.ndarray, lasers: tuple[str, ...]) -> DistanceStats:
    """Mean, STD and max over poses of the per-beam distance between two spot sets.

    Args:
        spots_a: (n, L, 2) [m].
        spots_b: (n, L, 2) [m].
        lasers: The L beam names.
    """
    d = np.linalg.norm(np.asarray(spots_a) - np.asarray(spots_b), axis=-1)
    if d.shape[0] == 0:
        nan = np.full(len(lasers), np.nan)
        return DistanceStats(lasers, nan, nan, nan, 0)
    return DistanceStats(lasers, d.mean(axis=0), d.std(axis=0), d.max(axis=0), d.shape[0])


def expected_norm(S: np.ndarray) -> np.ndarray:
    """E||x|| for x ~ N(0, S), S (..., 2, 2) [m²] -> (...) [m]."""
    import scipy.special  # here, not at the top: 0.1 s of import that a run of another kind skips

    lam = np.linalg.eigvalsh(S)
    lam = np.clip(lam, 0.0, None)
    a2, b2 = lam[..., 1], lam[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        m = np.where(a2 > 0, 1.0 - b2 / a2, 0.0)
    return np.sqrt(2.0 / np.pi) * np.sqrt(a2) * scipy.special.ellipe(m)


def predicted_distances(rig: Rig, q: np.ndarray, dk: np.ndarray, covariance: np.ndarray,
                        noise_sigma: float = 0.0) -> np.ndarray:
    """Expected spot error (n, L) [m] at poses q of a model estimated with ``covariance``.

    Args:
        rig: The rig.
        q: (n, n_joints) poses.
        dk: (p,) the estimate (where the Jacobian is evaluated) [m, rad].
        covariance: (p, p) covariance of the estimate.
        noise_sigma: Add independent noise of this standard deviation per
            coordinate [m]: the expected distance to *measured* (new, noisy) spots.
    """
    if not np.all(np.isfinite(covariance)):
        return np.full((len(q), len(rig.frame_names)), np.inf)
    _, J = laser_screen(rig).spots_and_jacobian(q, dk)
    J = J.reshape(len(q), len(rig.frame_names), 2, -1)
    S = J @ covariance @ np.swapaxes(J, -1, -2) + noise_sigma**2 * np.eye(2)
    return expected_norm(S)


def predicted_mean(rig: Rig, q: np.ndarray, dk: np.ndarray, covariance: np.ndarray,
                   noise_sigma: float = 0.0) -> np.ndarray:
    """(L,) predicted mean distance error per beam over the poses q [m] (see :func:`predicted_distances`)."""
    if len(q) == 0:
        return np.full(len(rig.frame_names), np.nan)
    return predicted_distances(rig, q, dk, covariance, noise_sigma).mean(axis=0)
