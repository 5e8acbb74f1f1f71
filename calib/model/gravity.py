"""Gravity torques of the robot's joints at a pose, for joint elasticity.

The whole URDF (with its inertias) is loaded by Pinocchio on a free flyer. The robot is held at the chain's
base link (a fixed arm's root, a humanoid's sole) and nowhere else: in static equilibrium the base's contact
wrench ``f`` balances gravity, ``g(q)[:6] = J_baseᵀ[:6] f``, and the joints hold
``τ = g(q)[6:] - J_baseᵀ[6:] f``, with ``g`` Pinocchio's ``computeGeneralizedGravity`` and ``J_base`` the base
link's frame Jacobian (``pin.LOCAL``). For a base at the URDF root ``J_base`` does not depend on the joints and
``τ`` is the fixed-base generalized gravity. Gravity is given in the base frame (``[chain] gravity``).

Joints of the URDF off the chain (the other arm, the head) are at Pinocchio's neutral configuration.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from calib.errors import UrdfError


class GravityModel:
    """Holding torques of chosen joints under gravity, the robot held at ``base``.

    Args:
        urdf: The URDF file (its ``<inertial>`` elements are used).
        base: The link the robot is held at (the chain's base).
        joints: The URDF joints whose values are given, in column order.
        gravity: (3,) gravity in the base frame [m/s²].

    Raises:
        UrdfError: Pinocchio cannot load the URDF, or a joint or the base is not in its model.
    """

    def __init__(self, urdf: str | Path, base: str, joints: tuple[str, ...], gravity: np.ndarray) -> None:
        try:
            self.model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
        except (RuntimeError, ValueError) as e:
            raise UrdfError(f"Pinocchio cannot load the URDF for its inertias: {e}", path=urdf) from e
        self.data = self.model.createData()
        self.base = self.model.getFrameId(base)
        if self.base >= self.model.nframes:
            raise UrdfError(f"link '{base}' is not in the model Pinocchio loaded.", path=urdf)
        self.gravity_base = np.asarray(gravity, dtype=float)
        self.columns = []
        for name in joints:
            jid = self.model.getJointId(name)
            if jid >= self.model.njoints or self.model.joints[jid].nq != 1:
                raise UrdfError(f"joint '{name}' is not a 1-DOF joint of the model Pinocchio loaded.", path=urdf)
            self.columns.append((self.model.joints[jid].idx_q, self.model.joints[jid].idx_v))

    def torques(self, q: np.ndarray) -> np.ndarray:
        """(n, n_joints) holding torques [Nm, or N for prismatic joints] at joint values ``q`` (n, n_joints)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        model, data = self.model, self.data
        iq = np.array([c[0] for c in self.columns], dtype=int)
        iv = np.array([c[1] for c in self.columns], dtype=int)
        out = np.empty(q.shape)
        for i in range(len(q)):
            config = pin.neutral(model)
            config[iq] = q[i]
            pin.framesForwardKinematics(model, data, config)
            world_R_base = data.oMf[self.base].rotation
            model.gravity.linear = world_R_base @ self.gravity_base
            g = pin.computeGeneralizedGravity(model, data, config)
            J = pin.computeFrameJacobian(model, data, config, self.base, pin.LOCAL)  # (6, nv)
            f = np.linalg.solve(J[:, :6].T, g[:6])  # the base's contact wrench, in its frame
            out[i] = (g - J.T @ f)[iv]
        return out


__all__ = ["GravityModel"]
