"""Inverse kinematics for simulated contacts: joint values that put a point or a face where a kind needs it.

A kind that measures a contact (a ball in a socket, a point on a plane, a face flush on a plane) gives a
residual ``r(q)`` (m, k) that vanishes at contact; :func:`solve` drives it to zero by damped least squares
on every joint, from many starting poses at once. Random starts within the sampling ranges give spread
tool orientations. The Jacobian with respect to ``q`` is by central differences (``2 n_joints`` batched
forward kinematics per step).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from calib.errors import SetupError

STEP = 1e-7
"""Finite-difference step [rad or m]."""
TOLERANCE = 1e-12
"""A contact is reached when every residual is below this [m, or unit vector components]."""


def solve(residual: Callable[[np.ndarray, np.ndarray], np.ndarray], q0: np.ndarray, lower: np.ndarray, upper: np.ndarray,
          iterations: int = 60, damping: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Damped least squares from every start, ``dq = Jᵀ (J Jᵀ + λ² I)⁻¹ (-r)``, the step capped at 0.5 rad.

    Args:
        residual: ``(q, rows)`` -> (len(rows), k) residuals, zero at contact, of the poses ``q`` (len(rows),
            n_joints) that are rows ``rows`` of the batch (for per-pose targets).
        q0: (m, n_joints) starting poses.
        lower, upper: (n_joints,) bounds the solution must respect [rad or m].
        iterations: Steps at most.
        damping: ``λ`` [residual units].

    Returns:
        q: (m, n_joints) the last iterates.
        ok: (m,) True where the residual is below :data:`TOLERANCE` and ``q`` within the bounds.
    """
    q = np.array(q0, dtype=float)
    m, nq = q.shape
    active = np.ones(m, dtype=bool)
    for _ in range(iterations):
        idx = np.flatnonzero(active)
        r = residual(q[active], idx)
        done = np.all(np.abs(r) < TOLERANCE, axis=1)
        active[idx[done]] = False
        if not active.any():
            break
        qa, r, idx = q[active], r[~done], idx[~done]
        J = np.empty(r.shape + (nq,))
        for j in range(nq):
            h = np.zeros(nq)
            h[j] = STEP
            J[..., j] = (residual(qa + h, idx) - residual(qa - h, idx)) / (2 * STEP)
        A = J @ np.swapaxes(J, 1, 2) + damping**2 * np.eye(r.shape[1])
        dq = -np.einsum("mkj,mk->mj", J, np.linalg.solve(A, r[..., None])[..., 0])
        size = np.abs(dq).max(axis=1, keepdims=True)
        q[active] = qa + dq * np.minimum(1.0, 0.5 / np.maximum(size, 1e-300))
    ok = np.all(np.abs(residual(q, np.arange(m))) < TOLERANCE, axis=1) & np.all((q >= lower) & (q <= upper), axis=1)
    return q, ok


def reach_targets(rig, residual_of: Callable[[int], Callable[[np.ndarray, np.ndarray], np.ndarray]], n_targets: int, n: int,
                  rng: np.random.Generator, what: Callable[[int], str], key: str,
                  ranges: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``n`` poses in contact, target ``k`` taking poses ``k, k + n_targets, ...`` (round robin), from random
    starts within the sampling ranges.

    Args:
        rig: The rig.
        residual_of: ``k`` -> the residual function of target ``k`` (see :func:`solve`).
        n_targets: Number of targets.
        n: Number of poses.
        rng: The only source of randomness (the starting poses).
        what: ``k`` -> a description of target ``k`` for the error message.
        key: The setup key that places the targets, for the error message.
        ranges: (n_joints, 2) where starts are drawn; default the sampling ranges.

    Returns:
        q: (n, n_joints) joint values [rad or m].
        target: (n,) the target of each pose.

    Raises:
        SetupError: a target that fewer than one in 20 starts reach within the joint limits.
    """
    ranges = rig.sampling_ranges if ranges is None else ranges
    lo, hi = ranges.T
    target = np.arange(n) % n_targets
    q = np.empty((n, len(lo)))
    for k in range(n_targets):
        rows = np.flatnonzero(target == k)
        if not len(rows):
            continue
        found: list[np.ndarray] = []
        tried = 0
        while sum(len(f) for f in found) < len(rows):
            batch = max(8, 2 * (len(rows) - sum(len(f) for f in found)))
            if tried + batch > 20 * len(rows) + 40:
                raise SetupError(f"{what(k)} is out of reach: {sum(len(f) for f in found)} of {tried} random starts "
                                 f"reached it within the joint limits.", path=rig.setup.path, key=key,
                                 hint="Move it within the arm's reach (`calib show` displays the rig), or widen "
                                      "[sampling] ranges.")
            tried += batch
            qk, ok = solve(residual_of(k), rng.uniform(lo, hi, (batch, len(lo))), rig.lower, rig.upper)
            found.append(qk[ok])
        q[rows] = np.concatenate(found)[: len(rows)]
    return q, target


def resolve(rig, residual: Callable[[np.ndarray, np.ndarray], np.ndarray], q: np.ndarray, what: str, key: str) -> np.ndarray:
    """``q`` (n, n_joints) moved to where ``residual`` vanishes, from ``q`` itself (a small correction, as for
    noise added to a contact).

    Raises:
        SetupError: a pose that does not converge (naming ``what`` and ``key``).
    """
    out, ok = solve(residual, q, rig.lower - 1e-9, rig.upper + 1e-9)
    if not ok.all():
        raise SetupError(f"{what}: {int((~ok).sum())} of {len(q)} poses did not converge.", path=rig.setup.path,
                         key=key)
    return out
