"""The calibration problem every estimator solves: residuals and Jacobian of
eq. (15), optionally with a Gaussian prior (MAP)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.errors import SetupError, suggest
from calib.measurements.dataset import MeasurementSet
from calib.model.rig import Rig
from calib.model.setup_file import PriorSpec


@dataclass(frozen=True)
class Prior:
    """Independent Gaussian prior on each error parameter.

    Attributes:
        mean: (p,) prior mean [m, rad] (usually 0: the nominal robot).
        sigma: (p,) prior standard deviation [m, rad].
    """

    mean: np.ndarray
    sigma: np.ndarray

    @classmethod
    def from_spec(cls, rig: Rig, spec: PriorSpec | None = None) -> "Prior":
        """The setup's prior (default: 10 mm on lengths, 1 deg on angles) for the rig's selection.

        ``[prior.sigma]`` overrides of parameters the selection does not
        estimate are ignored (one setup can serve several selections); a name
        that is not a parameter of the chain at all is a typo and raises.

        Raises:
            SetupError: an override names no parameter of the chain.
        """
        spec = rig.setup.prior if spec is None else spec
        sigma = rig.parameters.scale(spec.length_sigma, spec.angle_sigma)
        known = rig.parameter_set("full").names
        for name, value in spec.overrides.items():
            if name not in known:
                raise SetupError(f"'prior.sigma.{name}' names no parameter of this chain.{suggest(name, known)}",
                                 path=rig.setup.path, key=f"prior.sigma.{name}",
                                 hint="Names are <joint>.<kind> with kind x, y, z, alpha, beta or theta.")
            if name in rig.parameters:
                sigma[rig.parameters.index(name)] = value
        return cls(np.zeros(len(sigma)), sigma)


class Problem:
    """Stacked residuals ``e`` (6n,) and Jacobian ``J`` (6n, p) of a data set.

    ``e = measured - predicted(dk)`` and ``J = d predicted / d dk``, so that a
    Gauss-Newton step solves ``J · step = e`` (eq. 14). With a prior, ``p``
    rows ``sigma_noise · (mean - dk) / sigma_prior`` are appended, which makes
    least squares the MAP estimate.

    Args:
        rig: The rig.
        data: The calibration poses and their measured spots.
        prior: Optional prior.
        sigma: Noise standard deviation per coordinate [m]; needed with a prior.
    """

    def __init__(self, rig: Rig, data: MeasurementSet, prior: Prior | None = None, sigma: float | None = None) -> None:
        if prior is not None and not (sigma and sigma > 0):
            raise ValueError("a prior needs the noise standard deviation sigma > 0 to weigh it against the data")
        self.rig, self.data, self.prior, self.sigma = rig, data, prior, sigma
        self.n_data = data.spots.size
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def n_parameters(self) -> int:
        return len(self.rig.parameters)

    def spots(self, dk: np.ndarray) -> np.ndarray:
        """(n, L, 2) predicted spots [m]."""
        return self.rig.spots(self.data.q, dk, check=False)

    def residual(self, dk: np.ndarray) -> np.ndarray:
        """(m,) ``e`` at ``dk``; m = 6n, plus p with a prior."""
        e = (self.data.spots - self.spots(dk)).ravel()
        return self._with_prior(e, dk)

    def evaluate(self, dk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``e`` (m,) and ``J`` (m, p) at ``dk``, cached for the last ``dk``."""
        if self._cache is not None and np.array_equal(self._cache[0], dk):
            return self._cache[1], self._cache[2]
        spots, J = self.rig.spots_and_jacobian(self.data.q, dk)
        e = (self.data.spots - spots).ravel()
        J = J.reshape(-1, J.shape[-1])
        if self.prior is not None:
            e = self._with_prior(e, dk)
            J = np.vstack([J, np.diag(self.sigma / self.prior.sigma)])
        self._cache = (np.array(dk, dtype=float), e, J)
        return e, J

    def _with_prior(self, e: np.ndarray, dk: np.ndarray) -> np.ndarray:
        if self.prior is None:
            return e
        return np.concatenate([e, self.sigma * (self.prior.mean - dk) / self.prior.sigma])

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        """The measurement part of a stacked residual, reshaped (n, L, 2)."""
        return e[: self.n_data].reshape(self.data.spots.shape)

    def prior_information(self) -> np.ndarray:
        """(p, p) prior information in units of the noise: ``diag(sigma² / sigma_prior²)``, or zeros."""
        if self.prior is None:
            return np.zeros((self.n_parameters, self.n_parameters))
        return np.diag((self.sigma / self.prior.sigma) ** 2)
