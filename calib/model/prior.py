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
