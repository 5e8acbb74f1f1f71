"""The Gaussian prior on the error parameters: the setup's ``[prior]`` for a rig's selection.

The estimators weigh it against the data (MAP); the identifiability analysis and
the pose selection use it as prior information.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.errors import SetupError, suggest
from calib.model.rig import Rig
from calib.model.setup_file import PriorSpec


@dataclass(frozen=True)
class Prior:
    """Gaussian prior on the estimated parameters, ``dk ~ N(mean, (rootᵀ root)⁻¹)``.

    On the physical errors it is independent per parameter (``root = diag(1 / sigma)``). On a base set it is
    the marginal of that physical prior (:func:`calib.analysis.gauge.base_prior`): a base parameter is a
    combination of physical errors, so its prior is correlated and ``root`` is a full matrix.

    Attributes:
        mean: (p,) prior mean [m, rad] (usually 0: the nominal robot).
        sigma: (p,) prior standard deviation of each parameter [m, rad] (the marginal one when ``root`` is full).
        root: (p, p) square root of the prior information [1/m, 1/rad], or None for ``diag(1 / sigma)``.
    """

    mean: np.ndarray
    sigma: np.ndarray
    root: np.ndarray | None = None

    @property
    def root_matrix(self) -> np.ndarray:
        """(p, p) ``R`` with ``Rᵀ R`` the prior information: the prior's residual rows are ``R (mean - dk)``."""
        return np.diag(1.0 / self.sigma) if self.root is None else self.root

    @property
    def information(self) -> np.ndarray:
        """(p, p) the prior information ``Rᵀ R`` [1/m², 1/rad², ...]."""
        R = self.root_matrix
        return R.T @ R

    def scaled(self, factor: float) -> "Prior":
        """The same prior with every standard deviation ``factor`` times larger (``factor`` > 0)."""
        return Prior(self.mean, self.sigma * factor, None if self.root is None else self.root / factor)

    @classmethod
    def from_covariance(cls, covariance: np.ndarray) -> "Prior":
        """A zero-mean prior of covariance ``covariance`` (p, p), positive definite [m², rad², m·rad]."""
        C = np.asarray(covariance, dtype=float)
        L = np.linalg.cholesky(C)  # C = L Lᵀ, so C⁻¹ = L⁻ᵀ L⁻¹ and the root is L⁻¹
        return cls(np.zeros(len(C)), np.sqrt(np.diag(C)), np.linalg.inv(L))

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
        known = rig.parameter_set("full").names if spec.overrides else ()  # only to check the overrides' names
        for name, value in spec.overrides.items():
            if name not in known:
                raise SetupError(f"'prior.sigma.{name}' names no parameter of this chain.{suggest(name, known)}",
                                 path=rig.setup.path, key=f"prior.sigma.{name}",
                                 hint="Names are <joint>.<kind> with kind x, y, z, alpha, beta or theta.")
            if name in rig.parameters:
                sigma[rig.parameters.index(name)] = value
        return cls(np.zeros(len(sigma)), sigma)
