"""The calibration problem every estimator solves: residuals and Jacobian of
eq. (15), optionally with a Gaussian prior (MAP)."""

from __future__ import annotations


import numpy as np

from calib.measurements.stack import observe  # one set's kind, or several sets stacked
from calib.measurements.kinds.base import residual_of, scaled_normal_equations
from calib.model.rig import Rig
from calib.model.prior import Prior  # noqa: F401  (the estimators' prior; defined with the model)


class Problem:
    """Stacked residuals ``e`` (m,) and Jacobian ``J`` (m, p + k) of a data set of any kind.

    The unknowns are ``x = [dk; nu]``: the rig's selected errors (p,) and the
    kind's nuisance parameters (k,; none for laser spots). ``e = measured -
    predicted(x)`` and ``J = d predicted / d x``, so that a Gauss-Newton step
    solves ``J · step = e`` (eq. 14). With a prior, ``p`` rows
    ``sigma_noise · R (mean - dk)`` are appended (on ``dk`` only; ``R = diag(1 / sigma_prior)`` for a prior
    on the physical errors, the root of the marginal information on a base set), which makes least
    squares the MAP estimate.

    Args:
        rig: The rig.
        data: The calibration poses and their measurements (a data set of the rig's kind).
        prior: Optional prior on ``dk``.
        sigma: Noise standard deviation per coordinate [m]; needed with a prior.
        observation: ``observe(rig, data)`` when already built (it keeps its kinematics cache).
    """

    def __init__(self, rig: Rig, data, prior: Prior | None = None, sigma: float | None = None,
                 observation=None) -> None:
        if prior is not None and not (sigma and sigma > 0):
            raise ValueError("a prior needs the noise standard deviation sigma > 0 to weigh it against the data")
        self.rig, self.data, self.prior, self.sigma = rig, data, prior, sigma
        self.observation = observe(rig, data) if observation is None else observation
        self.n_data = self.observation.n_data
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._residual_cache: tuple[np.ndarray, np.ndarray] | None = None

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

    def residual(self, x: np.ndarray) -> np.ndarray:
        """(m,) ``e`` at ``x``; m = the data rows, plus p with a prior. Kept for the last ``x`` (an estimator's
        last residual is asked again for its result); the caller gets a copy."""
        if self._residual_cache is None or not np.array_equal(self._residual_cache[0], x):
            dk, nu = self.split(x)
            e = self._with_prior(residual_of(self.observation, dk, nu, lambda: self.evaluate(x)[0]), dk)
            self._residual_cache = (np.array(x, dtype=float), e)
        return self._residual_cache[1].copy()

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``e`` (m,) and ``J`` (m, p + k) at ``x``, cached for the last ``x``."""
        if self._cache is not None and np.array_equal(self._cache[0], x):
            return self._cache[1], self._cache[2]
        dk, nu = self.split(x)
        e, J = self.observation.evaluate(dk, nu)
        if self.prior is not None:
            e = self._with_prior(e, dk)
            rows = np.zeros((self.n_robot, J.shape[1]))
            rows[:, : self.n_robot] = self._prior_weight()
            J = np.vstack([J, rows])
        self._cache = (np.array(x, dtype=float), e, J)
        return e, J

    def normal_equations(self, x: np.ndarray, scale: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """The cost ``e·e``, ``H = AᵀA`` and ``g = Aᵀe`` of the column-scaled ``A = J · diag(scale)`` at ``x``.

        From the observation's own ``normal_equations`` when it has one (without building ``J``), else from
        its ``evaluate``; the prior's rows (:meth:`prior_normal_equations`) are added as the block they are.

        Args:
            x: (p + k,) the unknowns.
            scale: (p + k,) the column scale [m, rad].
        """
        cost, H, g = self.data_normal_equations(x, scale)
        if self.prior is not None:
            cost_p, H_p, g_p = self.prior_normal_equations(self.split(x)[0], scale[: self.n_robot])
            H[: self.n_robot, : self.n_robot] += H_p
            g[: self.n_robot] += g_p
            cost += cost_p
        return cost, H, g

    def data_normal_equations(self, x: np.ndarray, scale: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """:meth:`normal_equations` of the measurement rows alone (no prior)."""
        dk, nu = self.split(x)
        return scaled_normal_equations(self.observation, dk, nu, scale)

    def prior_normal_equations(self, dk: np.ndarray, scale: np.ndarray, sigma: float | None = None
                               ) -> tuple[float, np.ndarray, np.ndarray]:
        """Cost, ``H`` (p, p) and ``g`` (p,) of the prior's rows, column-scaled by ``scale`` (p,).

        Args:
            dk: (p,) the robot errors [m, rad].
            scale: (p,) the column scale of ``dk`` [m, rad].
            sigma: The noise σ that weighs the prior [m]; None = the problem's.
        """
        W = self._prior_weight() if sigma is None else self._prior_weight() * (sigma / self.sigma)
        r = W @ (self.prior.mean - dk) if sigma is not None else self._prior_rows(dk)
        return float(r @ r), (W.T @ W) * np.outer(scale, scale), (W.T @ r) * scale

    def with_sigma(self, sigma: float) -> "Problem":
        """The same problem (the same observation and its caches), the prior weighed with ``sigma`` [m]."""
        return Problem(self.rig, self.data, self.prior, sigma, observation=self.observation)

    def _with_prior(self, e: np.ndarray, dk: np.ndarray) -> np.ndarray:
        if self.prior is None:
            return e
        return np.concatenate([e, self._prior_rows(dk)])

    def _prior_weight(self) -> np.ndarray:
        """(p, p) ``sigma · R``: the prior's rows per unit of ``mean - dk``."""
        if self.prior.root is None:
            return np.diag(self.sigma / self.prior.sigma)
        return self.sigma * self.prior.root

    def _prior_rows(self, dk: np.ndarray) -> np.ndarray:
        """(p,) the prior's residual rows ``sigma · R (mean - dk)``."""
        if self.prior.root is None:
            return self.sigma * (self.prior.mean - dk) / self.prior.sigma
        return self.sigma * self.prior.root @ (self.prior.mean - dk)

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        """The measurement part of a stacked residual, in the kind's shape ((n, L, 2) for spots)."""
        return self.observation.data_residual(e[: self.n_data])

    def prior_information(self) -> np.ndarray:
        """(p + k, p + k) prior information in units of the noise: ``sigma² Rᵀ R`` on ``dk``, or zeros."""
        info = np.zeros((self.n_parameters, self.n_parameters))
        if self.prior is not None:
            W = self._prior_weight()
            info[: self.n_robot, : self.n_robot] = W.T @ W
        return info
