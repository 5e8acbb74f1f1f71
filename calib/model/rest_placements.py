"""The chain's joint placements at rest, bit for bit as ``pin.forwardKinematics`` computes them.

The batch kinematics (:class:`calib.model.chain.KinematicModel`) needs every joint's world placement with the
actuated joints at 0 and the virtual joints of the errors at ``dk``: ``data.oMi`` after one
``pin.forwardKinematics``. A ``pin.Data`` costs 30 ms on MyBot's full error model and 0.3 s (100 MB) on a
humanoid's (it allocates ``nv³`` tensors), and any other product order moves the last bits of every placement:
enough for the paper's EKF, whose stopping rule amplifies rounding, to take a different number of iterations.

So :class:`RestPlacements` repeats Pinocchio's own arithmetic, operation by operation, in Python floats:

- a joint's local placement ``liMi = jointPlacement · X(q)``: for ``RX``/``RY``/``RZ``, Pinocchio's
  ``TransformRevolute`` action (the two columns turned by ``cos``/``sin``, the third their cross product); for
  ``PX``/``PY``/``PZ``, the translation plus the rotation's column times the displacement; for the unaligned
  joints, the product with the axis-angle rotation of ``pinocchio::toRotationMatrix`` or with the translation
  ``axis · q``;
- ``oMi = oMi[parent] · liMi``: Eigen's 3 x 3 products sum rows 0 and 1 as ``(a0 + a1) + a2`` (one SSE2
  packet of two rows) and row 2 as ``a0 + (a1 + a2)`` (its unrolled scalar reduction); the library is built
  without FMA.

``tests/test_rest_placements.py`` checks bit equality with ``pin.forwardKinematics`` on MyBot, the Panda, the
UR10, TIAGo and TALOS (unaligned joints, a chain crossed child to parent), at random errors.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

_KINDS = {"JointModelRX": (0, 0), "JointModelRY": (0, 1), "JointModelRZ": (0, 2),
          "JointModelPX": (1, 0), "JointModelPY": (1, 1), "JointModelPZ": (1, 2),
          "JointModelRevoluteUnaligned": (2, None), "JointModelPrismaticUnaligned": (3, None)}
"""Pinocchio joint model -> (kind: 0 revolute about a frame axis, 1 prismatic along one, 2 revolute about any
axis, 3 prismatic along any axis; the frame axis' index)."""


class RestPlacements:
    """``data.oMi[0 .. last]`` of ``pin.forwardKinematics`` on a chain, the actuated joints at 0.

    Args:
        model: The chain's ``pin.Model`` (joint ``j``'s parent is ``j - 1``).
        last: Index of the last joint needed.
        virtual_joint: (p,) the joint of each error parameter (its ``q`` is ``dk``); every other joint is at 0.
    """

    def __init__(self, model: pin.Model, last: int, virtual_joint: np.ndarray) -> None:
        self.last = last
        self.value_of = [-1] * (last + 1)  # each joint's entry of dk, -1 for an actuated joint (at 0)
        for i, j in enumerate(np.asarray(virtual_joint, dtype=int).tolist()):
            self.value_of[j] = i
        self.joints = []
        for j in range(1, last + 1):
            joint = model.joints[j]
            name = joint.shortname()
            if name not in _KINDS or model.parents[j] != j - 1:
                raise ValueError(f"joint {j} ({name}, parent {model.parents[j]}) is not a 1-DOF joint of a chain")
            kind, axis = _KINDS[name]
            if axis is None:
                axis = tuple(float(a) for a in joint.extract().axis)
            placement = model.jointPlacements[j]
            jp = tuple(placement.rotation.ravel().tolist()) + tuple(placement.translation.tolist())
            self.joints.append((kind, axis, jp))
        self._at_rest = [_local(kind, axis, jp, 0.0) for kind, axis, jp in self.joints]  # liMi at q = 0
        self._identity = [m == _IDENTITY for m in self._at_rest]  # p · I is p: nothing to compose at rest

    def selecting(self, virtual_joint: np.ndarray) -> "RestPlacements":
        """The same chain with ``virtual_joint`` (p',) the joints of the errors ``dk`` holds; every other joint at 0."""
        out = object.__new__(RestPlacements)
        out.last, out.joints, out._at_rest, out._identity = self.last, self.joints, self._at_rest, self._identity
        out.value_of = [-1] * (self.last + 1)
        for i, j in enumerate(np.asarray(virtual_joint, dtype=int).tolist()):
            out.value_of[j] = i
        return out

    def __call__(self, dk: np.ndarray) -> np.ndarray:
        """(last + 1, 4, 4) the world placement of every joint up to ``last`` at ``dk`` (p,) [m, rad]."""
        dk = np.asarray(dk, dtype=float).tolist()
        at_rest, identity, value_of = self._at_rest, self._identity, self.value_of
        rows = [_IDENTITY]
        append = rows.append
        p00, p01, p02, p10, p11, p12, p20, p21, p22, px, py, pz = rows[0]
        for j, (kind, axis, jp) in enumerate(self.joints, start=1):
            v = value_of[j]
            if v < 0 or dk[v] == 0.0:
                if identity[j - 1]:  # p · I = p (Pinocchio's product of it can differ only in the sign of a zero)
                    append(rows[-1])
                    continue
                m = at_rest[j - 1]
            else:
                m = _local(kind, axis, jp, dk[v])
            if j == 1:  # the first joint's parent is the universe: oMi = liMi
                p00, p01, p02, p10, p11, p12, p20, p21, p22, px, py, pz = m
                append(m)
                continue
            m00, m01, m02, m10, m11, m12, m20, m21, m22, mx, my, mz = m
            # _compose(p, m), inlined: one function call per joint was a third of the time
            px, py, pz = (px + (p00 * mx + p01 * my + p02 * mz), py + (p10 * mx + p11 * my + p12 * mz),
                          pz + (p20 * mx + (p21 * my + p22 * mz)))
            p00, p01, p02 = p00 * m00 + p01 * m10 + p02 * m20, p00 * m01 + p01 * m11 + p02 * m21, \
                p00 * m02 + p01 * m12 + p02 * m22
            p10, p11, p12 = p10 * m00 + p11 * m10 + p12 * m20, p10 * m01 + p11 * m11 + p12 * m21, \
                p10 * m02 + p11 * m12 + p12 * m22
            p20, p21, p22 = p20 * m00 + (p21 * m10 + p22 * m20), p20 * m01 + (p21 * m11 + p22 * m21), \
                p20 * m02 + (p21 * m12 + p22 * m22)
            append((p00, p01, p02, p10, p11, p12, p20, p21, p22, px, py, pz))
        flat = np.array(rows)
        out = np.zeros((len(rows), 4, 4))
        out[:, :3, :3] = flat[:, :9].reshape(-1, 3, 3)
        out[:, :3, 3] = flat[:, 9:]
        out[:, 3, 3] = 1.0
        return out


_IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
"""The identity placement (row-major rotation, then translation)."""


def _compose(p: tuple, m: tuple) -> tuple:
    """``p · m`` of two placements (row-major rotation, then translation: 12 floats) in Eigen's order."""
    p00, p01, p02, p10, p11, p12, p20, p21, p22, px, py, pz = p
    m00, m01, m02, m10, m11, m12, m20, m21, m22, mx, my, mz = m
    return (p00 * m00 + p01 * m10 + p02 * m20, p00 * m01 + p01 * m11 + p02 * m21, p00 * m02 + p01 * m12 + p02 * m22,
            p10 * m00 + p11 * m10 + p12 * m20, p10 * m01 + p11 * m11 + p12 * m21, p10 * m02 + p11 * m12 + p12 * m22,
            p20 * m00 + (p21 * m10 + p22 * m20), p20 * m01 + (p21 * m11 + p22 * m21),
            p20 * m02 + (p21 * m12 + p22 * m22),
            px + (p00 * mx + p01 * my + p02 * mz), py + (p10 * mx + p11 * my + p12 * mz),
            pz + (p20 * mx + (p21 * my + p22 * mz)))


def _local(kind: int, axis, jp: tuple, q: float) -> tuple:
    """``jointPlacement · X(q)`` of one joint (12 floats), as Pinocchio's joint model computes it."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz = jp
    if kind == 0:  # TransformRevolute::se3Action: the axis' column kept, one turned, the last their cross product
        s, c = math.sin(q), math.cos(q)
        if axis == 0:
            a0, a1, a2 = r00, r10, r20
            b0, b1, b2 = c * r01 + s * r02, c * r11 + s * r12, c * r21 + s * r22
            x0, x1, x2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
            return (a0, b0, x0, a1, b1, x1, a2, b2, x2, tx, ty, tz)
        if axis == 1:
            a0, a1, a2 = r01, r11, r21
            b0, b1, b2 = c * r02 + s * r00, c * r12 + s * r10, c * r22 + s * r20
            x0, x1, x2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
            return (x0, a0, b0, x1, a1, b1, x2, a2, b2, tx, ty, tz)
        a0, a1, a2 = r02, r12, r22
        b0, b1, b2 = c * r00 + s * r01, c * r10 + s * r11, c * r20 + s * r21
        x0, x1, x2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
        return (b0, x0, a0, b1, x1, a1, b2, x2, a2, tx, ty, tz)
    if kind == 1:  # TransformPrismatic::se3Action: the translation plus the rotation's column times q
        if axis == 0:
            return (r00, r01, r02, r10, r11, r12, r20, r21, r22, tx + r00 * q, ty + r10 * q, tz + r20 * q)
        if axis == 1:
            return (r00, r01, r02, r10, r11, r12, r20, r21, r22, tx + r01 * q, ty + r11 * q, tz + r21 * q)
        return (r00, r01, r02, r10, r11, r12, r20, r21, r22, tx + r02 * q, ty + r12 * q, tz + r22 * q)
    x, y, z = axis
    if kind == 3:  # TransformTranslation::se3Action: the translation plus the rotation times axis · q
        return jp[:9] + _compose(jp, (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, x * q, y * q, z * q))[9:]
    s, c = math.sin(q), math.cos(q)  # pinocchio::toRotationMatrix(axis, cos, sin), then the SE3 product
    sx, sy, sz = s * x, s * y, s * z
    cx, cy, cz = (1.0 - c) * x, (1.0 - c) * y, (1.0 - c) * z
    xy, xz, yz = cx * y, cx * z, cy * z
    return _compose(jp, (cx * x + c, xy - sz, xz + sy, xy + sz, cy * y + c, yz - sx, xz - sy, yz + sx, cz * z + c,
                         0.0, 0.0, 0.0))
