"""The error-augmented Pinocchio model: tool-frame placements and Jac1 (eqs. 5-7).

Each joint origin is split into elementary factors, one per error kind, and a
selected error parameter becomes a virtual 1-DOF joint right after its factor.
The world Jacobian of the tools' joint then yields Jac1 of eq. (7) for all
parameters: the columns of the virtual joints. Unselected errors are folded
into the factors. The two error models (:mod:`calib.model.parameters`):

* ``"euler"``: ``Trans(x, y, z) · Rx(alpha) · Ry(beta) · Rz(theta)`` is split into
  its six factors; ``Px(dx)`` follows the translation, ``Rx(dalpha)`` follows
  ``Rx(alpha)``, and so on. Because ``Rx(alpha) · Rx(dalpha) = Rx(alpha + dalpha)``,
  the virtual joints reproduce the additive-Euler perturbation exactly.
* ``"local"``: the whole nominal origin ``N`` comes first, then ``Px, Py, Pz,
  Rx, Ry, Rz``: ``N · Trans(dx, dy, dz) · Rx(dalpha) · Ry(dbeta) · Rz(dtheta)``
  exactly, with no singularity at any nominal orientation.

Every pose is evaluated at once (:class:`_BatchChain`): the virtual joints have
the same value in every pose, so the joints' placements at rest (what one
``pin.forwardKinematics`` gives, bit for bit: :mod:`calib.model.rest_placements`) give the
placements between actuated joints and the rest is a few (3n x 6)(6 x 6)
products per actuated joint. One ``pin.computeJointJacobians`` per pose
(:meth:`KinematicModel.reference_placements_and_joint_jacobian`) is the reference
it is tested against.

The model never changes after construction; its ``pin.Data`` is scratch space.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from calib.model.parameters import ParameterSet
from calib.model.rest_placements import RestPlacements
from calib.model.transforms import ORIGIN_KINDS, homogeneous, origin_matrix, origin_parameters, rot

_VIRTUAL = {
    "x": pin.JointModelPX, "y": pin.JointModelPY, "z": pin.JointModelPZ,
    "alpha": pin.JointModelRX, "beta": pin.JointModelRY, "theta": pin.JointModelRZ,
}
_AXES = {(1.0, 0.0, 0.0): "X", (0.0, 1.0, 0.0): "Y", (0.0, 0.0, 1.0): "Z"}
_EYE4 = np.eye(4)
_EYE4.flags.writeable = False  # the identity placement of the model's construction: only ever read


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
        reversed: The chain crosses the joint child to parent: it contributes ``(origin · motion(q))⁻¹``,
            with its errors still on its URDF origin.
    """

    joint: str
    nominal: np.ndarray
    motion: str
    axis: np.ndarray
    placement: np.ndarray | None = None
    reversed: bool = False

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
        ("y", _EYE4),
        ("z", _EYE4),
        ("alpha", homogeneous(rot("x", alpha), np.zeros(3))),
        ("beta", homogeneous(rot("y", beta), np.zeros(3))),
        ("theta", homogeneous(rot("z", theta), np.zeros(3))),
    ]


def _motion_joint(origin: Origin, axis: np.ndarray):
    key = tuple(np.round(axis, 12))
    if origin.motion == "revolute":
        if key in _AXES:
            return getattr(pin, f"JointModelR{_AXES[key]}")()
        return pin.JointModelRevoluteUnaligned(*axis)
    if key in _AXES:
        return getattr(pin, f"JointModelP{_AXES[key]}")()
    return pin.JointModelPrismaticUnaligned(*axis)


def _virtual_joint(kind: str, sign: float):
    """The 1-DOF joint of an error ``kind``; ``sign = -1`` moves by ``-dk`` (an origin crossed child to parent)."""
    if sign > 0:
        return _VIRTUAL[kind]()
    axis = -np.eye(3)[_KIND_AXIS[kind]]
    if kind in ("x", "y", "z"):
        return pin.JointModelPrismaticUnaligned(*axis)
    return pin.JointModelRevoluteUnaligned(*axis)


def _steps(origin: Origin, offset: np.ndarray, error_model: str) -> list[tuple[str | None, np.ndarray]]:
    """The origin as a sequence of ``(kind, placement)``: the placement, then the virtual joint of ``kind``.

    Forward, the factors of :func:`_factors`, each followed by its error's joint. Crossed child to parent,
    ``(F1 V1 ... F6 V6)⁻¹ = V6⁻¹ F6⁻¹ ... V1⁻¹ F1⁻¹``: each error's (negated) joint first, then the
    inverse factor (``kind`` None: no joint after it).
    """
    factors = _factors(origin, offset, error_model)
    if not origin.reversed:
        return factors
    steps: list[tuple[str | None, np.ndarray]] = []
    for kind, factor in reversed(factors):
        steps += [(kind, _EYE4), (None, np.linalg.inv(factor))]
    return steps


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
        virtual_axis = np.zeros((len(parameters), 3))
        virtual_revolute = np.zeros(len(parameters), dtype=bool)
        actuated_axis, actuated_revolute = [], []

        def add_actuated(parent: int, origin: Origin, axis: np.ndarray, pending: np.ndarray) -> int:
            """Add ``origin``'s motion after the placement ``pending``; return its Pinocchio joint index."""
            joint = model.addJoint(parent, _motion_joint(origin, axis), pin.SE3(pending), origin.joint)
            actuated.append(origin.joint)
            actuated_joint.append(joint)
            actuated_axis.append(axis)
            actuated_revolute.append(origin.motion == "revolute")
            return joint

        for o_idx, origin in enumerate(origins):
            sign = -1.0 if origin.reversed else 1.0
            axis = sign * np.asarray(origin.axis, dtype=float) / max(np.linalg.norm(origin.axis), 1e-300)
            if origin.reversed and origin.motion != "fixed":  # (N · X(q))⁻¹ = X(-q) · N⁻¹: the motion comes first
                parent, pending = add_actuated(parent, origin, axis, pending), _EYE4
            for kind, factor in _steps(origin, offsets[o_idx], parameters.error_model):
                pending = pending @ factor
                if (o_idx, kind) in selected:
                    parent = model.addJoint(parent, _virtual_joint(kind, sign), pin.SE3(pending),
                                            f"d:{origin.joint}.{kind}")
                    i = selected[(o_idx, kind)]
                    virtual_joint[i] = parent
                    virtual_axis[i, _KIND_AXIS[kind]] = sign
                    virtual_revolute[i] = kind in ("alpha", "beta", "theta")
                    pending = _EYE4
            if origin.motion != "fixed" and not origin.reversed:
                parent, pending = add_actuated(parent, origin, axis, pending), _EYE4
        self.tool_names = tuple(name for name, _ in tools)
        self.frame_ids = tuple(
            model.addFrame(pin.Frame(name, parent, pin.SE3(pending @ M), pin.FrameType.OP_FRAME)) for name, M in tools)
        self._parent = parent
        self._nominal: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (q, oMi, J) at dk = 0
        self._nominal_source: tuple[KinematicModel, np.ndarray] | None = None  # a view's source (selecting)
        self._tools, self._world_M_root = tools, np.asarray(world_M_root, dtype=float)
        self._jMf = np.array([model.frames[f].placement.homogeneous for f in self.frame_ids]).reshape(-1, 4, 4)
        self.model = model
        self.actuated = tuple(actuated)
        idx_v, idx_q = model.idx_vs, model.idx_qs  # looked up by index: no copy of each joint model
        self._dk_cols = np.array([idx_v[int(j)] for j in virtual_joint], dtype=int)
        self._dk_q = np.array([idx_q[int(j)] for j in virtual_joint], dtype=int)
        self._q_cols = np.array([idx_q[j] for j in actuated_joint], dtype=int)
        self._batch = _BatchChain(tuple(actuated_joint), np.array(actuated_axis).reshape(-1, 3),
                                  np.array(actuated_revolute, dtype=bool), virtual_joint, virtual_axis,
                                  virtual_revolute, parent, RestPlacements(model, parent, virtual_joint))

    @functools.cached_property
    def data(self) -> pin.Data:
        """Pinocchio's data of :attr:`model`, made on first use (only the reference methods and tests use it).

        ``createData`` allocates second-order tensors of ``nv³`` entries: 0.1 s and 100 MB for the 130 joints
        of a humanoid's full error model, which the batch evaluation does not need.
        """
        return self.model.createData()

    @property
    def n_tools(self) -> int:
        return len(self.frame_ids)

    def configurations(self, q: np.ndarray, dk: np.ndarray) -> np.ndarray:
        """(n, nq) augmented configurations from joint values (n, n_joints) and ``dk`` (p,)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        Q = np.zeros((q.shape[0], self.model.nq))
        Q[:, self._q_cols] = q
        Q[:, self._dk_q] = np.asarray(dk, dtype=float)
        return Q

    def last_placements(self, q: np.ndarray, dk: np.ndarray) -> np.ndarray:
        """(n, 4, 4) world placement of the frame after the last origin (the tools' parent joint)."""
        return self._batch.evaluate(self, q, dk, jacobian=False)[0]

    def last_placements_and_joint_jacobian(self, q: np.ndarray, dk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`last_placements`, plus the tools' common joint Jacobian in ``pin.WORLD``.

        All tools hang on the same joint, whose world Jacobian gives, per error
        parameter, the spatial velocity ``(v_O, w)``: the velocity of the point
        at the world origin and the angular velocity, both in the world frame.
        Computed for all poses at once (:class:`_BatchChain`); equal to
        :meth:`reference_placements_and_joint_jacobian` to rounding.

        The nominal robot's (``dk`` all zero) is kept for the last ``q``: the start of a fit is asked for again by the
        base selection, the rank rule and the observations built on the same data (read-only arrays are returned).

        Returns:
            oMi: (n, 4, 4) placements.
            J: (n, 6, p) rows ``v_O``, then ``w``, columns the selected parameters.
        """
        if np.any(dk):
            return self._batch.evaluate(self, q, dk, jacobian=True)
        kept = self._nominal
        if kept is None or kept[0].shape != np.shape(q) or not np.array_equal(kept[0], q):
            if self._nominal_source is not None:  # a view of a larger selection (selecting): its columns of ours
                source, columns = self._nominal_source
                last, J = source.last_placements_and_joint_jacobian(q, np.zeros(len(source.parameters)))
                J = np.ascontiguousarray(J[:, :, columns])
            else:
                last, J = self._batch.evaluate(self, q, dk, jacobian=True)
            last.flags.writeable = J.flags.writeable = False  # returned as they are, to every caller
            kept = self._nominal = (np.array(q, dtype=float), last, J)
        return kept[1], kept[2]

    def selecting(self, parameters: ParameterSet) -> "KinematicModel":
        """The model of a selection among this one's, made from this model's parts: the same Pinocchio model, whose
        virtual joints of the errors ``parameters`` leaves out stay at zero, and the batch kinematics of the
        selected ones alone. No Pinocchio model is built, and this model's nominal kinematics (``dk`` all zero),
        once computed, serve the new one too (their columns of its selection).

        It is the same chain as a model built for ``parameters`` (:class:`KinematicModel`), with the errors left out
        as joints at zero where that one folds them into the placements: the tool frames' placements and the joint
        Jacobian agree to rounding (the products are grouped otherwise); :meth:`last_placements` are this model's
        last joint's (a model built for fewer errors may end at an earlier joint). Each evaluation still composes
        the joints left out (about 1 µs each in :class:`~calib.model.rest_placements.RestPlacements`).

        Args:
            parameters: The selection, every one of its parameters selected here, in the same error model.

        Raises:
            ValueError: a parameter this model does not select, or another error model.
        """
        where = {(p.origin, p.kind): i for i, p in enumerate(self.parameters)}
        if parameters.error_model != self.parameters.error_model or \
                any((p.origin, p.kind) not in where for p in parameters):
            raise ValueError("selecting needs a selection among this model's parameters, in its error model")
        columns = np.array([where[(p.origin, p.kind)] for p in parameters], dtype=int)
        out = object.__new__(KinematicModel)
        out.__dict__.update({name: value for name, value in self.__dict__.items() if name != "data"})
        out.parameters = parameters
        out._nominal, out._nominal_source = None, (self, columns)
        out._dk_cols, out._dk_q = self._dk_cols[columns], self._dk_q[columns]
        out._batch = self._batch.selecting(columns)
        return out

    def reference_placements_and_joint_jacobian(self, q: np.ndarray, dk: np.ndarray
                                                ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`last_placements_and_joint_jacobian` by one ``pin.computeJointJacobians`` per pose (the reference)."""
        model, data, parent = self.model, self.data, self._parent
        Q = self.configurations(q, dk)
        n = Q.shape[0]
        oMi = np.empty((n, 4, 4))
        J_world = np.empty((n, 6, model.nv))
        placements, joint_jacobians = data.oMi, pin.computeJointJacobians  # looked up once, outside the loop
        for i in range(n):
            J_world[i] = joint_jacobians(model, data, Q[i])  # returns data.J (copied here: each call overwrites it)
            oMi[i] = placements[parent].homogeneous
        return oMi, J_world[:, :, self._dk_cols]

    def tool_placements(self, q: np.ndarray, dk: np.ndarray) -> np.ndarray:
        """(n, T, 4, 4) world placements of the tool frames."""
        return self.last_placements(q, dk)[:, None] @ self._jMf[None]

    def tool_placements_and_joint_jacobian(self, q: np.ndarray, dk: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, T, 4, 4) tool placements and the (n, 6, p) joint Jacobian of :meth:`last_placements_and_joint_jacobian`."""
        oMi, J = self.last_placements_and_joint_jacobian(q, dk)
        return oMi[:, None] @ self._jMf[None], J


_KIND_AXIS = {"x": 0, "y": 1, "z": 2, "alpha": 0, "beta": 1, "theta": 2}


class _BatchChain:
    """The augmented chain's placements and joint Jacobian for all poses at once.

    The virtual joints take the same values (``dk``) in every pose; only the
    actuated joints move. So the chain splits, at its actuated joints, into
    segments whose inner placements are the same for every pose: the placements
    at ``q = 0`` give them (``D_j``, the placement of joint ``j`` in the frame after
    the segment's actuated joint; :class:`~calib.model.rest_placements.RestPlacements`
    computes them as ``pin.forwardKinematics`` does). Then, for
    all ``n`` poses at once, ``T_{k+1} = T_k · D_{a_k} · X_k(q_k)`` with ``X_k``
    the motion of actuated joint ``a_k``, and a virtual joint ``j`` of segment
    ``k`` sits at ``T_k · D_j``: its world column is ``(o x w, w)`` (revolute
    about ``w`` through ``o``) or ``(w, 0)`` (prismatic along ``w``), as in
    ``pin.computeJointJacobians`` with ``pin.WORLD``.
    """

    def __init__(self, actuated_joint: tuple[int, ...], actuated_axis: np.ndarray, actuated_revolute: np.ndarray,
                 virtual_joint: np.ndarray, virtual_axis: np.ndarray, virtual_revolute: np.ndarray,
                 parent: int, rest: RestPlacements) -> None:
        self.actuated_joint, self.actuated_axis = actuated_joint, actuated_axis
        self.actuated_ids = np.array(actuated_joint, dtype=int)
        self.actuated_revolute = actuated_revolute
        K = skew(actuated_axis)  # (K, 3, 3)
        # G · actuated_K[k] is d(G · Ad(X_k)) / dq: diag(K, K) for a revolute joint, [[0, K], [0, 0]] for a prismatic one
        self.actuated_K = np.zeros((len(K), 6, 6))
        rev = np.asarray(actuated_revolute, dtype=bool)
        self.actuated_K[rev, :3, :3] = self.actuated_K[rev, 3:, 3:] = K[rev]
        self.actuated_K[~rev, :3, 3:] = K[~rev]
        ids = np.array(actuated_joint, dtype=int)
        starts = np.array((0, *actuated_joint), dtype=int)  # the joint each segment's placements are relative to
        segment = np.searchsorted(ids, virtual_joint)  # actuated joints before each virtual joint
        self.segments = tuple(np.flatnonzero(segment == k) for k in range(len(ids) + 1))
        self.order = np.concatenate(self.segments).astype(int)  # the parameters, segment by segment
        self.in_order = bool(np.array_equal(self.order, np.arange(len(self.order))))
        self.inverse_order = np.argsort(self.order)
        sizes = np.cumsum([0] + [len(i) for i in self.segments])
        self.bounds = tuple(zip(sizes[:-1].tolist(), sizes[1:].tolist()))  # each segment's slice of the order
        self.starts = tuple(starts.tolist())
        self.virtual_joint, self.virtual_axis = virtual_joint.astype(int), virtual_axis
        self.virtual_revolute = virtual_revolute
        self.revolute_ordered = virtual_revolute[self.order]
        self.parent = parent
        self.parent_is_actuated = parent in actuated_joint
        self._last_q: tuple[np.ndarray, ...] | None = None
        self.rest_placements = rest  # (parent + 1, 4, 4) every joint's placement at q = 0, from dk
        # each joint's segment start: the last actuated joint before it (an actuated joint ends the segment before it)
        self.start_of = starts[np.searchsorted(ids, np.arange(parent + 1), side="left")]

    def selecting(self, columns: np.ndarray) -> "_BatchChain":
        """The same chain with the virtual joints of ``columns`` (indices of this one's parameters) alone as the
        parameters; the others stay at zero (:meth:`KinematicModel.selecting`)."""
        joints = self.virtual_joint[columns]
        return _BatchChain(self.actuated_joint, self.actuated_axis, self.actuated_revolute, joints,
                           self.virtual_axis[columns], self.virtual_revolute[columns], self.parent,
                           self.rest_placements.selecting(joints))

    def evaluate(self, chain: "KinematicModel", q: np.ndarray, dk: np.ndarray, jacobian: bool
                 ) -> tuple[np.ndarray, np.ndarray | None]:
        """``(n, 4, 4)`` placements of the last joint and, with ``jacobian``, the ``(n, 6, p)`` joint Jacobian."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        n = q.shape[0]
        M0 = self.rest_placements(dk)
        Rs, ts = M0[self.start_of, :3, :3], M0[self.start_of, :3, 3]
        R_rel = np.einsum("jki,jkl->jil", Rs, M0[:, :3, :3])  # D_j: the joint in its segment's start frame
        t_rel = np.einsum("jki,jk->ji", Rs, M0[:, :3, 3] - ts)
        if jacobian:
            local = self._local_columns(R_rel, t_rel)
            J = np.empty((n, 6, len(self.virtual_joint)))
        cos, sin, versine = self._trig(q)
        adjoints = _adjoints(R_rel[self.actuated_ids], t_rel[self.actuated_ids])  # (K, 6, 6) each D_a's
        # G = [R | [t]x R] (n, 3, 6): the top rows of the adjoint of each pose's segment frame (R, t)
        G, t = np.zeros((n, 3, 6)), np.zeros((n, 3))
        G[:, :, :3] = np.eye(3)
        for k in range(len(self.starts)):
            if jacobian:
                self._segment_columns(J, G, local, k)
            if k == len(self.actuated_joint):
                break
            a = self.actuated_joint[k]
            t = (G[:, :, :3].reshape(-1, 3) @ t_rel[a]).reshape(n, 3) + t
            G = (G.reshape(-1, 6) @ adjoints[k]).reshape(n, 3, 6)  # at q = 0 its motion is I
            if self.actuated_revolute[k]:  # G Ad(Rot(u, q)) = G + sin(q) G diag(K, K) + (1 - cos(q)) G diag(K, K)²
                GK = (G.reshape(-1, 6) @ self.actuated_K[k]).reshape(n, 3, 6)
                GKK = (GK.reshape(-1, 6) @ self.actuated_K[k]).reshape(n, 3, 6)
                GK *= sin[:, k, None, None]  # in place, the same operations in the same order
                GKK *= versine[:, k, None, None]
                G += GK
                G += GKK
            else:  # G Ad(Trans(q u)) = G + q G [[0, K], [0, 0]]
                t = t + q[:, k, None] * (G[:, :, :3].reshape(-1, 3) @ self.actuated_axis[k]).reshape(n, 3)
                G = G + q[:, k, None, None] * (G.reshape(-1, 6) @ self.actuated_K[k]).reshape(n, 3, 6)
        R = G[:, :, :3]
        last = np.empty((n, 4, 4))
        if self.parent_is_actuated:  # the tools hang on the last actuated joint: its frame is the last one
            last[:, :3, :3], last[:, :3, 3] = R, t
        else:
            last[:, :3, :3] = (R.reshape(-1, 3) @ R_rel[self.parent]).reshape(n, 3, 3)
            last[:, :3, 3] = (R.reshape(-1, 3) @ t_rel[self.parent]).reshape(n, 3) + t
        last[:, 3] = (0.0, 0.0, 0.0, 1.0)
        if not jacobian:
            return last, None
        return last, (J if self.in_order else J[:, :, self.inverse_order])

    def _trig(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``cos(q), sin(q), 1 - cos(q)``, kept for the last ``q`` (an estimator evaluates the same poses again and
        again)."""
        if self._last_q is None or self._last_q[0].shape != q.shape or not np.array_equal(self._last_q[0], q):
            cos = np.cos(q)
            self._last_q = (q.copy(), cos, np.sin(q), 1.0 - cos)
        return self._last_q[1], self._last_q[2], self._last_q[3]

    def _local_columns(self, R_rel: np.ndarray, t_rel: np.ndarray) -> np.ndarray:
        """(6, 2, p) each virtual joint's column in its segment's frame, in :attr:`order`.

        A column is ``(R c1 + t x (R c2), R c2)`` in a segment frame ``(R, t)``: ``c1 = o x a`` and
        ``c2 = a`` for a revolute joint about ``a`` through ``o``, ``c1 = a`` and ``c2 = 0`` for a
        prismatic one.
        """
        vj = self.virtual_joint[self.order]
        axes = np.einsum("pij,pj->pi", R_rel[vj], self.virtual_axis[self.order])
        rev = self.revolute_ordered[:, None]
        c1, c2 = np.where(rev, cross(t_rel[vj].T, axes.T).T, axes), axes * rev
        local = np.zeros((6, 2, len(vj)))  # G @ local[:, 0] = v = R c1 + [t]x R c2, G @ local[:, 1] = w = R c2
        local[:3, 0], local[3:, 0], local[:3, 1] = c1.T, c2.T, c2.T
        return local

    def _segment_columns(self, J: np.ndarray, G: np.ndarray, local, k: int) -> None:
        """Fill the columns of segment ``k`` (contiguous in :attr:`order`) from ``G = [R | [t]x R]`` (n, 3, 6)."""
        lo, hi = self.bounds[k]
        if lo == hi:
            return
        n, m = len(G), hi - lo
        # v = R c1 + [t]x R c2 and w = R c2, both from one product
        out = (G.reshape(-1, 6) @ local[:, :, lo:hi].reshape(6, -1)).reshape(n, 3, 2, m)
        J[:, :3, lo:hi] = out[:, :, 0]
        J[:, 3:, lo:hi] = out[:, :, 1]


def _inverse(M: np.ndarray) -> np.ndarray:
    """(4, 4) the inverse of a rigid placement ``M``."""
    out = np.eye(4)
    out[:3, :3] = M[:3, :3].T
    out[:3, 3] = -M[:3, :3].T @ M[:3, 3]
    return out


def _adjoints(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(K, 6, 6) :func:`_adjoint` of each of ``K`` placements ``R`` (K, 3, 3), ``t`` (K, 3), in one batch."""
    A = np.zeros((len(R), 6, 6))
    A[:, :3, :3] = A[:, 3:, 3:] = R
    A[:, :3, 3:] = skew(t) @ R
    return A


def rigid_motion_columns(p: np.ndarray) -> np.ndarray:
    """(n, 3, 6) velocities of world points ``p`` (n, 3) [m] under a rigid motion ``(v; w)`` of the world:
    ``v + w x p`` per translation and rotation component."""
    out = np.zeros((len(p), 3, 6))
    out[:, :, :3] = np.eye(3)
    out[:, 0, 4], out[:, 0, 5] = p[:, 2], -p[:, 1]  # d(w x p)/dw = -[p]x
    out[:, 1, 3], out[:, 1, 5] = -p[:, 2], p[:, 0]
    out[:, 2, 3], out[:, 2, 4] = p[:, 1], -p[:, 0]
    return out


def point_velocities(p: np.ndarray, J: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """d p / d dk of world points rigidly attached to the tools' joint.

    Args:
        p: (n, T, 3) world positions of the points [m].
        J: (n, 6, p) joint Jacobian ``(v_O; w)`` in ``pin.WORLD``.
        out: (n, T, 3, p) where to write them (a view of a larger array); default a new array.

    Returns:
        (n, T, 3, p) ``v_O + w x p`` per point and parameter (``out`` when given).
    """
    if out is None:
        out = np.empty((J.shape[0], p.shape[1], 3, J.shape[-1]))
    _minus_cross(J[:, None, :3], p[..., None], J[:, None, 3:], out)
    return out


def frame_jacobians(p: np.ndarray, J: np.ndarray) -> np.ndarray:
    """(n, T, 6, p) ``(v, w)`` of frames with origins ``p`` (n, T, 3), in ``pin.LOCAL_WORLD_ALIGNED``."""
    v, w = J[:, None, :3], J[:, None, 3:]  # (n, 1, 3, p)
    jac1 = np.empty((J.shape[0], p.shape[1], 6, J.shape[-1]))
    _minus_cross(v, p[..., None], w, jac1[:, :, :3])  # v + w x p
    jac1[:, :, 3:] = w
    return jac1


def _minus_cross(v: np.ndarray, a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = v - a x b`` along axis -2, broadcast (``v - cross(a, b)``, the same operations in the same order, each
    component written in place: no stacked temporaries)."""
    for i, (j, k) in enumerate(((1, 2), (2, 0), (0, 1))):
        c = a[..., j, :] * b[..., k, :]
        c -= a[..., k, :] * b[..., j, :]
        np.subtract(v[..., i, :], c, out=out[..., i, :])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` along axis -2 (the vectors' axis), broadcast over the others.

    Args:
        a: (..., 3, k) or (..., 3, 1).
        b: (..., 3, k) or (..., 3, 1).

    Returns:
        (..., 3, k) the cross products, column by column (the same as ``skew(a) @ b`` for a (..., 3, 1) ``a``,
        without a batch of small matrix products).
    """
    a0, a1, a2 = a[..., 0, :], a[..., 1, :], a[..., 2, :]
    b0, b1, b2 = b[..., 0, :], b[..., 1, :], b[..., 2, :]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-2)


def skew(p: np.ndarray) -> np.ndarray:
    """(..., 3, 3) cross-product matrices: ``skew(p) @ w = p x w``."""
    S = np.zeros(p.shape + (3,))
    S[..., 0, 1], S[..., 0, 2] = -p[..., 2], p[..., 1]
    S[..., 1, 0], S[..., 1, 2] = p[..., 2], -p[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -p[..., 1], p[..., 0]
    return S


def origin_of(joint_name: str, origin_M: np.ndarray, motion: str, axis: np.ndarray, reversed: bool = False) -> Origin:
    """An :class:`Origin` from a joint's (4, 4) origin, decomposed in the paper's convention; ``reversed``: the
    chain crosses the joint child to parent."""
    origin_M = np.array(origin_M, dtype=float)
    return Origin(joint=joint_name, nominal=origin_parameters(origin_M), motion=motion,
                  axis=np.asarray(axis, dtype=float), placement=origin_M, reversed=reversed)


def actual_placement(origin: Origin, offset: np.ndarray, error_model: str) -> np.ndarray:
    """(4, 4) the origin with its errors ``offset`` (6,) [m, rad] applied in ``error_model``.

    ``"euler"``: ``origin_matrix(nominal + offset)``; ``"local"``:
    ``N · origin_matrix(offset)``. Both are the product of :func:`_factors`.
    """
    if error_model == "local":
        return origin.matrix @ origin_matrix(offset)
    return origin_matrix(origin.nominal + np.asarray(offset, dtype=float))


__all__ = ["KinematicModel", "Origin", "actual_placement", "origin_of", "ORIGIN_KINDS", "cross", "frame_jacobians",
           "point_velocities", "skew"]
