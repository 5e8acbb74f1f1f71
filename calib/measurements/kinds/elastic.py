"""Joint elasticity on top of any kind: each listed joint deflects by its compliance times its gravity torque.

``[parameters] elasticity = ["<joint>", ...]`` gives those joints a compliance ``c_j`` [rad/Nm, or m/N for a
prismatic joint]. The robot's links sit at ``q - c ⊙ τ(q)``, with ``τ`` the holding torques of
:class:`calib.model.gravity.GravityModel` at the recorded joint values ``q`` (the robot held at the chain's base,
gravity ``[chain] gravity`` in the base frame). The compliances are nuisance-like unknowns appended after the
kind's own, estimated with the geometric errors; they go to ``results.json`` and the report, not to the URDF.

The residual is the kind's at the deflected joint values. Its columns for ``dk`` and the kind's nuisance are the
kind's analytic ones; the compliance columns are central differences of the kind's residual along
``-τ_j`` (one joint value per column, step 1e-7 rad/Nm of compliance scaled by the torque).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from calib.errors import SetupError, suggest
from calib.measurements.kinds.base import Nuisance, gauss_newton_nuisance, noise_residual_of
from calib.model.gravity import GravityModel

STEP = 1e-6
"""Step of the central differences along a joint value [rad or m]."""


def compliance_units(rig) -> tuple[str, ...]:
    """``"rad/Nm"`` or ``"m/N"`` per elastic joint."""
    by_name = {j.name: j for j in rig.joints}
    return tuple("m/N" if by_name[name].type == "prismatic" else "rad/Nm" for name in rig.setup.elasticity)


def elastic_columns(rig) -> np.ndarray:
    """Columns of ``q`` of the elastic joints (:class:`SetupError` naming one that is not on the chain)."""
    for name in rig.setup.elasticity:
        if name not in rig.joint_names:
            raise SetupError(f"'parameters.elasticity' names '{name}', which is not an actuated joint of the "
                             f"chain.{suggest(name, rig.joint_names)}", path=rig.setup.path,
                             key="parameters.elasticity", hint=f"Joints of the chain: {', '.join(rig.joint_names)}.")
    return np.array([rig.joint_names.index(name) for name in rig.setup.elasticity], dtype=int)


class ElasticObservation:
    """A kind's observation with compliances appended to its unknowns.

    Args:
        inner: The kind's observation of the recorded poses (its references are kept for every deflection).
        torques: (n, n_elastic) holding torques at the recorded poses [Nm or N]; None = computed.
    """

    def __init__(self, inner, torques: np.ndarray | None = None) -> None:
        if not hasattr(inner, "held_out"):
            raise SetupError(f"'parameters.elasticity' does not go with kind = \"{inner.rig.kind}\".",
                             path=inner.rig.setup.path, key="parameters.elasticity")
        self.inner, self.rig, self.data = inner, inner.rig, inner.data
        self.columns = elastic_columns(self.rig)
        if torques is None:
            gravity = GravityModel(self.rig.robot.path, self.rig.base, self.rig.joint_names,
                                   self.rig.setup.chain.gravity)
            torques = gravity.torques(self.data.q)[:, self.columns]
        self.torques = np.asarray(torques, dtype=float)
        self.n_inner = len(inner.nuisance)
        names = tuple(f"elasticity.{name}" for name in self.rig.setup.elasticity)
        n = inner.nuisance
        k = len(names)
        self.nuisance = Nuisance(n.names + names, n.units + compliance_units(self.rig),
                                 np.concatenate([n.initial, np.zeros(k)]),
                                 {**n.groups, "elasticity": (self.n_inner, self.n_inner + k)})
        self.sigma, self.n_data = inner.sigma, inner.n_data

    def deflected(self, compliance: np.ndarray):
        """The kind's observation at the deflected joint values ``q - c ⊙ τ``."""
        q = np.array(self.data.q, dtype=float)
        q[:, self.columns] -= self.torques * compliance
        return self.inner.held_out(dataclasses.replace(self.data, q=q))

    def evaluate(self, dk: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``e`` and ``J`` over ``[dk; the kind's nuisance; compliances]``."""
        c = nu[self.n_inner:]
        e, J_inner = self.deflected(c).evaluate(dk, nu[: self.n_inner])
        J = np.empty((J_inner.shape[0], J_inner.shape[1] + len(c)))
        J[:, : J_inner.shape[1]] = J_inner
        inner_nu = nu[: self.n_inner]
        for k in range(len(c)):
            h = np.zeros(len(c))
            scale = max(float(np.abs(self.torques[:, k]).max()), 1e-9)
            h[k] = STEP / scale
            plus = self.deflected(c + h).evaluate(dk, inner_nu)[0]
            minus = self.deflected(c - h).evaluate(dk, inner_nu)[0]
            J[:, J_inner.shape[1] + k] = -(plus - minus) / (2 * h[k])  # J = d predicted / dx = -d e / dx
        return e, J

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        return self.inner.data_residual(e)

    def noise_residual(self, e: np.ndarray) -> np.ndarray:
        """The kind's rows in metres of equal noise (:func:`calib.measurements.kinds.base.noise_residual_of`)."""
        return noise_residual_of(self.inner, e)

    def fit_nuisance(self, dk: np.ndarray) -> np.ndarray:
        """The kind's nuisance and the compliances that best fit the data for fixed ``dk``."""
        return gauss_newton_nuisance(self, dk, self.nuisance.initial)

    def figures(self, dk: np.ndarray, nu: np.ndarray):
        """The kind's figures at the deflected poses."""
        inner = self.deflected(nu[self.n_inner:])
        if hasattr(inner, "figures"):
            return inner.figures(dk, nu[: self.n_inner])
        return _Residuals(inner, dk, nu[: self.n_inner])

    def held_out(self, data) -> "ElasticObservation":
        """Held-out ``data`` with the kind's references and these compliances' meaning."""
        return ElasticObservation(self.inner.held_out(data))

    @property
    def held_out_scores(self):
        """The kind's held-out scores of ``test`` deflected by the compliances; absent when the kind has none."""
        if not hasattr(self.inner, "held_out_scores"):
            raise AttributeError("held_out_scores")
        return self._held_out_scores

    def _held_out_scores(self, test, dk: np.ndarray, nu: np.ndarray) -> dict[str, dict]:
        held = self.held_out(test)
        return self.inner.held_out_scores(held.deflected(nu[self.n_inner:]).data, dk, nu[: self.n_inner])

    def fixed_links(self, nu: np.ndarray):
        return self.inner.fixed_links(nu[: self.n_inner]) if hasattr(self.inner, "fixed_links") else []

    def compliances(self, nu: np.ndarray) -> dict[str, float]:
        """``{joint: compliance}`` [rad/Nm or m/N]."""
        return dict(zip(self.rig.setup.elasticity, map(float, nu[self.n_inner:])))


class _Residuals:
    """RMS and largest per-pose residual length [mm] of an observation without figures of its own."""

    def __init__(self, observation, dk: np.ndarray, nu: np.ndarray) -> None:
        e, _ = observation.evaluate(dk, nu)
        self.distance = np.linalg.norm(np.asarray(observation.data_residual(e)).reshape(len(observation.data), -1),
                                       axis=1)

    def as_dict(self) -> dict:
        return {"rms_mm": 1e3 * float(np.sqrt(np.mean(self.distance**2))), "max_mm": 1e3 * float(self.distance.max())}


def with_elasticity(observation):
    """``observation`` with the setup's compliances, or itself when the setup lists none."""
    return ElasticObservation(observation) if observation.rig.setup.elasticity else observation


__all__ = ["ElasticObservation", "compliance_units", "elastic_columns", "with_elasticity"]
