"""The calibration problem every estimator solves: residuals and Jacobian of
eq. (15), optionally with a Gaussian prior (MAP)."""

from __future__ import annotations


import numpy as np

from calib.measurements.kinds import observe
from calib.model.rig import Rig
from calib.model.prior import Prior  # noqa: F401  (the estimators' prior; defined with the model)


class Problem:
    """Stacked residuals ``e`` (m,) and Jacobian ``J`` (m, p + k) of a data set of any kind.

    The unknowns are ``x = [dk; nu]``: the rig's selected errors (p,) and the
    kind's nuisance parameters (k,; none for laser spots). ``e = measured -
    predicted(x)`` and ``J = d predicted / d x``, so that a Gauss-Newton step
    solves ``J · step = e`` (eq. 14). With a prior, ``p`` rows
    ``sigma_noise · (mean - dk) / sigma_prior`` are appended (on ``dk`` only),
    which makes least squares the MAP estimate.

    Args:
        rig: The rig.
        data: The calibration poses and their measurements (a data set of the rig's kind).
        prior: Optional prior on ``dk``.
        sigma: Noise standard deviation per coordinate [m]; needed with a prior.
    """

    def __init__(self, rig: Rig, data, prior: Prior | None = None, sigma: float | None = None) -> None:
        if prior is not None and not (sigma and sigma > 0):
            raise ValueError("a prior needs the noise standard deviation sigma > 0 to weigh it against the data")
        self.rig, self.data, self.prior, self.sigma = rig, data, prior, sigma
        self.observation = observe(rig, data)
        self.n_data = self.observation.n_data
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def nuisance(self):
        """The kind's nuisance parameters (:class:`calib.measurements.kinds.base.Nuisance`)."""
        return self.observation.nuisance

    @property
    def n_robot(self) -> int:
        """p: the rig's selected errors, the first entries of ``x``."""
        return len(self.rig.parameters)

    @property
    def n_parameters(self) -> int:
        """p + k: every unknown."""
        return self.n_robot + len(self.nuisance)

    @property
    def names(self) -> tuple[str, ...]:
        """(p + k,) the unknowns' names: the rig's parameters, then the nuisance parameters."""
        return self.rig.parameters.names + self.nuisance.names

    @property
    def x0(self) -> np.ndarray:
        """(p + k,) the starting point: the nominal robot and the kind's initial nuisance values."""
        return np.concatenate([np.zeros(self.n_robot), self.nuisance.initial])

    def scale(self, length: float, angle: float) -> np.ndarray:
        """(p + k,) ``length`` [m] for every length unknown, ``angle`` [rad] for every angle."""
        return np.concatenate([self.rig.parameters.scale(length, angle), self.nuisance.scale(length, angle)])

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(dk, nu)`` of an ``x`` (p + k,)."""
        x = np.asarray(x, dtype=float)
        return x[: self.n_robot], x[self.n_robot:]

    def spots(self, dk: np.ndarray) -> np.ndarray:
        """(n, L, 2) predicted spots [m] (laser spots only)."""
        return self.rig.spots(self.data.q, dk, check=False)

    def residual(self, x: np.ndarray) -> np.ndarray:
        """(m,) ``e`` at ``x``; m = the data rows, plus p with a prior."""
        dk, nu = self.split(x)
        if hasattr(self.observation, "residual"):
            e = self.observation.residual(dk, nu)
        else:
            e = self.evaluate(x)[0][: self.n_data]
        return self._with_prior(e, dk)

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``e`` (m,) and ``J`` (m, p + k) at ``x``, cached for the last ``x``."""
        if self._cache is not None and np.array_equal(self._cache[0], x):
            return self._cache[1], self._cache[2]
        dk, nu = self.split(x)
        e, J = self.observation.evaluate(dk, nu)
        if self.prior is not None:
            e = self._with_prior(e, dk)
            rows = np.zeros((self.n_robot, J.shape[1]))
            rows[:, : self.n_robot] = np.diag(self.sigma / self.prior.sigma)
            J = np.vstack([J, rows])
        self._cache = (np.array(x, dtype=float), e, J)
        return e, J

    def normal_equations(self, x: np.ndarray, scale: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """The cost ``e·e``, ``H = AᵀA`` and ``g = Aᵀe`` of the column-scaled ``A = J · diag(scale)`` at ``x``.

        From the observation's own ``normal_equations`` when it has one (without building ``J``), else from
        :meth:`evaluate`; the prior's rows are added as the diagonal they are.

        Args:
            x: (p + k,) the unknowns.
            scale: (p + k,) the column scale [m, rad].
        """
        if not hasattr(self.observation, "normal_equations"):
            e, J = self.evaluate(x)
            A = J * scale
            return float(e @ e), A.T @ A, A.T @ e
        dk, nu = self.split(x)
        e, H, g = self.observation.normal_equations(dk, nu)
        cost = float(e @ e)
        if self.prior is not None:
            w = self.sigma / self.prior.sigma
            r = w * (self.prior.mean - dk)
            H[np.diag_indices(self.n_robot)] += w**2
            g[: self.n_robot] += w * r
            cost += float(r @ r)
        return cost, H * np.outer(scale, scale), g * scale

    def _with_prior(self, e: np.ndarray, dk: np.ndarray) -> np.ndarray:
        if self.prior is None:
            return e
        return np.concatenate([e, self.sigma * (self.prior.mean - dk) / self.prior.sigma])

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        """The measurement part of a stacked residual, in the kind's shape ((n, L, 2) for spots)."""
        return self.observation.data_residual(e[: self.n_data])

    def prior_information(self) -> np.ndarray:
        """(p + k, p + k) prior information in units of the noise: ``diag(sigma² / sigma_prior²)`` on ``dk``, or zeros."""
        info = np.zeros((self.n_parameters, self.n_parameters))
        if self.prior is not None:
            info[: self.n_robot, : self.n_robot] = np.diag((self.sigma / self.prior.sigma) ** 2)
        return info
