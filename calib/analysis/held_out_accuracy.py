"""The Cramér–Rao prediction of a held-out figure, for any measurement kind.

A calibration's estimate ``x = [dk; nu]`` has the covariance ``C`` (p + k, p + k) of its result. On held-out
poses the residual is ``e = n + J δx`` to first order, with the noise ``n`` (σ per coordinate) and the estimate's
error ``δx`` (covariance ``C``), independent of each other. Two held-out figures exist:

* every estimate fixed (the nuisance included: a tracker's pose, a plane): ``e = n + J_x δx``, so
  ``E ||e||² = σ² m + tr(J_x C J_xᵀ)``;
* the held-out set's own nuisance refitted with the robot fixed (other socket placements: their centres):
  ``e = (I - P)(n + J_dk δdk)`` with ``P`` the projector on the held-out nuisance columns, so
  ``E ||e||² = σ² (m - k) + tr((I - P) J_dk C_dk J_dkᵀ (I - P))``.

Both go through the kind's ``data_residual`` (linear in ``e``), which keeps the rows a figure is made of and puts
them in the figure's units. The predicted RMS item length is ``sqrt(E ||e||² / items)``, the items being the
figure's (:func:`calib.runs.kinds.item_distances`: the beams of the spots, the markers, or the poses).
"""

from __future__ import annotations

import numpy as np


def figure_rows_map(observation, m: int) -> np.ndarray:
    """(r, m) the linear map ``data_residual`` applies to the residual rows (r: the figure's coordinates)."""
    columns = [np.asarray(observation.data_residual(col), dtype=float).ravel() for col in np.eye(m)]
    return np.stack(columns, axis=1)


def predicted_rms(observation, dk: np.ndarray, nu: np.ndarray, covariance: np.ndarray, sigma: float,
                  items: int, refit: bool) -> float:
    """Predicted RMS item residual length of held-out data [m] (the held-out figure's ``rms``).

    Args:
        observation: The held-out observation (its nuisance the training's, or its own with ``refit``).
        dk: (p,) the estimated robot errors [m, rad].
        nu: (k,) its nuisance values: the training estimate, or (``refit``) its own fitted with ``dk`` fixed.
        covariance: (p + k_train, p + k_train) the estimate's covariance over ``[dk; nu_train]``; its infinite
            entries (directions neither the data nor the prior see, :func:`calib.estimators.result.covariance`)
            count as zero: re-parameterisations of the kinematics that no pose of the same chain sees either.
        sigma: Noise per coordinate [m].
        items: Number of items the figure averages over.
        refit: True when the figure refits the held-out nuisance with the robot fixed.
    """
    covariance = np.where(np.isfinite(covariance), covariance, 0.0)  # unseen directions: the kinematics' own
    e, J = observation.evaluate(np.asarray(dk, dtype=float), np.asarray(nu, dtype=float))
    m, p = len(e), len(dk)
    L = figure_rows_map(observation, m)
    if refit:
        C = covariance[:p, :p]
        Jx = J[:, :p]
        Q = np.linalg.qr(J[:, p:])[0] if J.shape[1] > p else np.zeros((m, 0))
        A = L - (L @ Q) @ Q.T  # L (I - P)
    else:
        C, Jx, A = covariance, J, L
    B = A @ Jx
    total = sigma**2 * float(np.sum(A * A)) + float(np.sum((B @ C) * B))
    return float(np.sqrt(max(total, 0.0) / max(items, 1)))


__all__ = ["predicted_rms", "figure_rows_map"]
