"""The error-augmented Pinocchio model: tool-frame placements and Jac1 (eqs. 5-7).

Each joint origin is split into elementary factors, one per error kind, and a
selected error parameter becomes a virtual 1-DOF joint right after its factor.
One ``computeJointJacobians`` call per pose then yields Jac1 of eq. (7) for all
parameters: the columns of the virtual joints. Unselected errors are folded
into the factors. The two error models (:mod:`calib.model.parameters`):

* ``"euler"``: ``Trans(x, y, z) · Rx(alpha) · Ry(beta) · Rz(theta)`` is split into
  its six factors; ``Px(dx)`` follows the translation, ``Rx(dalpha)`` follows
  ``Rx(alpha)``, and so on. Because ``Rx(alpha) · Rx(dalpha) = Rx(alpha + dalpha)``,
  the virtual joints reproduce the additive-Euler perturbation exactly.
* ``"local"``: the whole nominal origin ``N`` comes first, then ``Px, Py, Pz,
  Rx, Ry, Rz``: ``N · Trans(dx, dy, dz) · Rx(dalpha) · Ry(dbeta) · Rz(dtheta)``
  exactly, with no singularity at any nominal orientation.

The model never changes after construction; its ``pin.Data`` is scratch space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from calib.model.parameters import ParameterSet
from calib.model.transforms import ORIGIN_KINDS, homogeneous, origin_matrix, origin_parameters, rot

_VIRTUAL = {
    "x": pin.JointModelPX, "y": pin.JointModelPY, "z": pin.JointModelPZ,
    "alpha": pin.JointModelRX, "beta": pin.JointModelRY, "theta": pin.JointModelRZ,
}
_AXES = {(1.0, 0.0, 0.0): "X", (0.0, 1.0, 0.0): "Y", (0.0, 0.0, 1.0): "Z"}


@dataclass(frozen=True)
class Origin:
    """One parameterised joint origin on the chain.

    Attributes:
        joint: URDF joint name (or ``"module"`` for a laser module given in the setup).
        nominal: (6,) nominal ``x, y, z`` [m], ``alpha, beta, theta`` [rad].
        motion: ``"revolute"``, ``"prismatic"`` or ``"fixed"``: the joint after the origin.
        axis: (3,) unit motion axis in the joint frame.
        placement: (4, 4) the nominal origin as given (exact for the
            ``"local"`` error model); None = rebuilt from ``nominal``.
    """

    joint: str
    nominal: np.ndarray
    motion: str
    axis: np.ndarray
    placement: np.ndarray | None = None

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) the nominal origin."""
        return origin_matrix(self.nominal) if self.placement is None else self.placement


def _factors(origin: Origin, offset: np.ndarray, error_model: str) -> list[tuple[str, np.ndarray]]:
    """The elementary factors of an origin with ``offset`` (6,) folded in, with the kind each one is followed by."""
    if error_model == "local":
        dx, dy, dz, da, db, dt = offset
        return [("x", origin.matrix @ homogeneous(np.eye(3), [dx, 0.0, 0.0])),
                ("y", homogeneous(np.eye(3), [0.0, dy, 0.0])), ("z", homogeneous(np.eye(3), [0.0, 0.0, dz])),
                ("alpha", homogeneous(rot("x", da), np.zeros(3))), ("beta", homogeneous(rot("y", db), np.zeros(3))),
                ("theta", homogeneous(rot("z", dt), np.zeros(3)))]
    x, y, z, alpha, beta, theta = origin.nominal + offset
    return [
        ("x", homogeneous(np.eye(3), [x, y, z])),
        ("y", np.eye(4)),
        ("z", np.eye(4)),
        ("alpha", homogeneous(rot("x", alpha), np.zeros(3))),
        ("beta", homogeneous(rot("y", beta), np.zeros(3))),
        ("theta", homogeneous(rot("z", theta), np.zeros(3))),
    ]


def _motion_joint(origin: Origin):
    key = tuple(np.round(origin.axis, 12))
    if origin.motion == "revolute":
        if key in _AXES:
            return getattr(pin, f"JointModelR{_AXES[key]}")()
        return pin.JointModelRevoluteUnaligned(*origin.axis)
    if key in _AXES:
        return getattr(pin, f"JointModelP{_AXES[key]}")()
    return pin.JointModelPrismaticUnaligned(*origin.axis)


class KinematicModel:
    """Tool-frame placements and their Jacobians for a chain, a parameter selection and fixed offsets.

    Tool frames are named frames fixed to the chain's last origin: the lasers
    of a laser module, a ball in a socket, a tracker marker, a camera. The
    model knows nothing about what measures them.

    Args:
        origins: The joint origins on the chain, root first; the last one is the
            tool's fixed joint (a laser module, a ball, a flange).
        tools: ``(name, last_M_tool)`` for each tool frame; ``last_M_tool`` is
            (4, 4), its placement in the frame after the last origin.
        world_M_root: (4, 4) placement of the URDF root in the world frame of the
            measurement (the screen frame for laser spots).
        parameters: The selected error parameters: the layout of ``dk``.
        offsets: (n_origins, 6) errors folded into the placements (not estimated).

    Attributes:
        model: The augmented ``pin.Model``; its universe is the world frame.
        actuated: Names of the chain's actuated joints, in ``q`` column order.
        tool_names: Names of the tool frames, in the order of every ``T`` axis.
    """

    def __init__(self, origins: tuple[Origin, ...], tools: tuple[tuple[str, np.ndarray], ...],
                 world_M_root: np.ndarray, parameters: ParameterSet, offsets: np.ndarray | None = None) -> None:
        self.origins = origins
        self.parameters = parameters
        offsets = np.zeros((len(origins), 6)) if offsets is None else np.asarray(offsets, dtype=float)
        selected = {(p.origin, p.kind): i for i, p in enumerate(parameters)}
        model = pin.Model()
        model.name = "calib_augmented"
        parent, pending = 0, np.asarray(world_M_root, dtype=float)
        virtual_joint = np.empty(len(parameters), dtype=int)
        actuated, actuated_joint = [], []
        for o_idx, origin in enumerate(origins):
            for kind, factor in _factors(origin, offsets[o_idx], parameters.error_model):
                pending = pending @ factor
                if (o_idx, kind) in selected:
                    parent = model.addJoint(parent, _VIRTUAL[kind](), pin.SE3(pending), f"d:{origin.joint}.{kind}")
                    virtual_joint[selected[(o_idx, kind)]] = parent
                    pending = np.eye(4)
            if origin.motion != "fixed":
                parent = model.addJoint(parent, _motion_joint(origin), pin.SE3(pending), origin.joint)
                actuated.append(origin.joint)
                actuated_joint.append(parent)
                pending = np.eye(4)
        self.tool_names = tuple(name for name, _ in tools)
        self.frame_ids = tuple(
            model.addFrame(pin.Frame(name, parent, pin.SE3(pending @ M), pin.FrameType.OP_FRAME)) for name, M in tools)
        self._parent = parent
        self._jMf = np.array([model.frames[f].placement.homogeneous for f in self.frame_ids]).reshape(-1, 4, 4)
        self.model = model
        self.data = model.createData()
        self.actuated = tuple(actuated)
        self._dk_cols = np.array([model.joints[int(j)].idx_v for j in virtual_joint], dtype=int)
        self._dk_q = np.array([model.joints[int(j)].idx_q for j in virtual_joint], dtype=int)
        self._q_cols = np.array([model.joints[j].idx_q for j in actuated_joint], dtype=int)

    @property
    def n_tools(self) -> int:
        return len(self.frame_ids)

    @property
    def laser_names(self) -> tuple[str, ...]:
        """The tool names (the lasers, for a laser module)."""
        return self.tool_names

    @property
    def n_lasers(self) -> int:
        return self.n_tools

    def configurations(self, q: np.ndarray, dk: np.ndarray) -> np.ndarray:
        """(n, nq) augmented configurations from joint values (n, n_joints) and ``dk`` (p,)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        Q = np.zeros((q.shape[0], self.model.nq))
        Q[:, self._q_cols] = q
        Q[:, self._dk_q] = np.asarray(dk, dtype=float)
        return Q

    def last_placements(self, q: np.ndarray, dk: np.ndarray) -> np.ndarray:
        """(n, 4, 4) world placement of the frame after the last origin (the tools' parent joint)."""
        model, data, parent = self.model, self.data, self._parent
        Q = self.configurations(q, dk)
        oMi = np.empty((Q.shape[0], 4, 4))
        placements, forward = data.oMi, pin.forwardKinematics
        for i, qa in enumerate(Q):
            forward(model, data, qa)
            oMi[i] = placements[parent].homogeneous
        return oMi

    def last_placements_and_joint_jacobian(self, q: np.ndarray, dk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`last_placements`, plus the tools' common joint Jacobian in ``pin.WORLD``.

        One ``pin.computeJointJacobians`` per pose. All tools hang on the same
        joint, whose world Jacobian gives, per error parameter, the spatial
        velocity ``(v_O, w)``: the velocity of the point at the world origin and
        the angular velocity, both in the world frame.

        Returns:
            oMi: (n, 4, 4) placements.
            J: (n, 6, p) rows ``v_O``, then ``w``, columns the selected parameters.
        """
        model, data, parent = self.model, self.data, self._parent
        Q = self.configurations(q, dk)
        n = Q.shape[0]
        oMi = np.empty((n, 4, 4))
        J_world = np.empty((n, 6, model.nv))
        placements, J_live = data.oMi, data.J  # looked up once: J_live views data.J, which each call overwrites
        joint_jacobians = pin.computeJointJacobians
        for i, qa in enumerate(Q):
            joint_jacobians(model, data, qa)
            oMi[i] = placements[parent].homogeneous
            J_world[i] = J_live
        return oMi, J_world[:, :, self._dk_cols]

    def tool_placements(self, q: np.ndarray, dk: np.ndarray) -> np.ndarray:
        """(n, T, 4, 4) world placements of the tool frames."""
        return self.last_placements(q, dk)[:, None] @ self._jMf[None]

    def tool_placements_and_joint_jacobian(self, q: np.ndarray, dk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, T, 4, 4) tool placements and the (n, 6, p) joint Jacobian of :meth:`last_placements_and_joint_jacobian`."""
        oMi, J = self.last_placements_and_joint_jacobian(q, dk)
        return oMi[:, None] @ self._jMf[None], J

    def _laser_poses(self, oMi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Laser origins and directions (n, L, 3) from the (n, 4, 4) placements of their parent joint."""
        oMf = oMi[:, None] @ self._jMf[None]  # (n, L, 4, 4)
        return oMf[..., :3, 3], oMf[..., :3, 2]

    def beams(self, q: np.ndarray, dk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Laser origins and beam directions in the screen frame (eq. 5): the tools' origins and z axes.

        Args:
            q: (n, n_joints) joint values [rad or m].
            dk: (p,) errors of the selected parameters [m, rad].

        Returns:
            p: (n, n_lasers, 3) laser origins [m].
            z: (n, n_lasers, 3) unit beam directions.
        """
        return self._laser_poses(self.last_placements(q, dk))

    def beams_and_joint_jacobian(self, q: np.ndarray, dk: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Like :meth:`beams`, plus the joint Jacobian of :meth:`last_placements_and_joint_jacobian`.

        Returns:
            p: (n, n_lasers, 3) laser origins [m].
            z: (n, n_lasers, 3) unit beam directions.
            J: (n, 6, p) rows ``v_O``, then ``w``, columns the selected parameters.
        """
        oMi, J = self.last_placements_and_joint_jacobian(q, dk)
        p, z = self._laser_poses(oMi)
        return p, z, J

    def beams_and_jac1(self, q: np.ndarray, dk: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Like :meth:`beams`, plus Jac1 of eq. (7) for every laser.

        The frame Jacobian of laser l in ``pin.LOCAL_WORLD_ALIGNED`` is
        ``v_l = v_O + w x p_l`` from the joint Jacobian: exactly what
        ``pin.getFrameJacobian`` computes (the tests check it), for all poses at once.

        Returns:
            p: (n, n_lasers, 3) laser origins [m].
            z: (n, n_lasers, 3) unit beam directions.
            jac1: (n, n_lasers, 6, p) d(v, w)/d(dk) of each laser frame, with
                ``v`` the origin's velocity and ``w`` the angular velocity, both
                in the screen frame.
        """
        p, z, J = self.beams_and_joint_jacobian(q, dk)
        return p, z, frame_jacobians(p, J)


def point_velocities(p: np.ndarray, J: np.ndarray) -> np.ndarray:
    """d p / d dk of world points rigidly attached to the tools' joint.

    Args:
        p: (n, T, 3) world positions of the points [m].
        J: (n, 6, p) joint Jacobian ``(v_O; w)`` in ``pin.WORLD``.

    Returns:
        (n, T, 3, p) ``v_O + w x p`` per point and parameter.
    """
    return J[:, None, :3] - skew(p) @ J[:, None, 3:]


def frame_jacobians(p: np.ndarray, J: np.ndarray) -> np.ndarray:
    """(n, T, 6, p) ``(v, w)`` of frames with origins ``p`` (n, T, 3), in ``pin.LOCAL_WORLD_ALIGNED``."""
    v, w = J[:, None, :3], J[:, None, 3:]  # (n, 1, 3, p)
    jac1 = np.empty((J.shape[0], p.shape[1], 6, J.shape[-1]))
    jac1[:, :, :3] = v - skew(p) @ w  # v + w x p
    jac1[:, :, 3:] = w
    return jac1


def skew(p: np.ndarray) -> np.ndarray:
    """(..., 3, 3) cross-product matrices: ``skew(p) @ w = p x w``."""
    S = np.zeros(p.shape + (3,))
    S[..., 0, 1], S[..., 0, 2] = -p[..., 2], p[..., 1]
    S[..., 1, 0], S[..., 1, 2] = p[..., 2], -p[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -p[..., 1], p[..., 0]
    return S


def origin_of(joint_name: str, origin_M: np.ndarray, motion: str, axis: np.ndarray) -> Origin:
    """An :class:`Origin` from a joint's (4, 4) origin, decomposed in the paper's convention."""
    origin_M = np.array(origin_M, dtype=float)
    return Origin(joint=joint_name, nominal=origin_parameters(origin_M), motion=motion,
                  axis=np.asarray(axis, dtype=float), placement=origin_M)


def actual_placement(origin: Origin, offset: np.ndarray, error_model: str) -> np.ndarray:
    """(4, 4) the origin with its errors ``offset`` (6,) [m, rad] applied in ``error_model``.

    ``"euler"``: ``origin_matrix(nominal + offset)``; ``"local"``:
    ``N · origin_matrix(offset)``. Both are the product of :func:`_factors`.
    """
    if error_model == "local":
        return origin.matrix @ origin_matrix(offset)
    return origin_matrix(origin.nominal + np.asarray(offset, dtype=float))


__all__ = ["KinematicModel", "Origin", "actual_placement", "origin_of", "ORIGIN_KINDS", "frame_jacobians",
           "point_velocities", "skew"]
