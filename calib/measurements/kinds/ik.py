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
          iterations: int = 40, damping: float = 1e-3, give_up: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Damped least squares from every start, ``dq = Jᵀ (J Jᵀ + λ² I)⁻¹ (-r)``, the step capped at 0.5 rad and the
    iterate clipped to the bounds.

    Args:
        residual: ``(q, rows)`` -> (len(rows), k) residuals, zero at contact, of the poses ``q`` (len(rows),
            n_joints) that are rows ``rows`` of the batch (for per-pose targets).
        q0: (m, n_joints) starting poses.
        lower, upper: (n_joints,) bounds the solution must respect [rad or m].
        iterations: Steps at most.
        damping: ``λ`` [residual units].
        give_up: After this many steps, starts whose residual still exceeds 1 cm (or 0.01) are dropped.

    Returns:
        q: (m, n_joints) the last iterates.
        ok: (m,) True where the residual is below :data:`TOLERANCE` and ``q`` within the bounds.
    """
    q = np.array(q0, dtype=float)
    m, nq = q.shape
    active = np.ones(m, dtype=bool)
    for step in range(iterations):
        idx = np.flatnonzero(active)
        r = residual(q[active], idx)
        done = np.all(np.abs(r) < TOLERANCE, axis=1)
        if step >= give_up:
            done |= np.abs(r).max(axis=1) > 0.01  # far from converging: not worth more steps
        active[idx[done]] = False
        if not active.any():
            break
        qa, r, idx = q[active], r[~done], idx[~done]
        h = STEP * np.eye(nq)
        shifted = np.concatenate([qa[None] + h[:, None], qa[None] - h[:, None]]).reshape(-1, nq)  # one call
        rs = residual(shifted, np.tile(idx, 2 * nq)).reshape(2, nq, len(qa), -1)
        J = np.moveaxis((rs[0] - rs[1]) / (2 * STEP), 0, -1)  # (m, k, nq)
        A = J @ np.swapaxes(J, 1, 2) + damping**2 * np.eye(r.shape[1])
        dq = -np.einsum("mkj,mk->mj", J, np.linalg.solve(A, r[..., None])[..., 0])
        size = np.abs(dq).max(axis=1, keepdims=True)
        q[active] = np.clip(qa + dq * np.minimum(1.0, 0.5 / np.maximum(size, 1e-300)), lower, upper)  # projected
    ok = np.all(np.abs(residual(q, np.arange(m))) < TOLERANCE, axis=1) & np.all((q >= lower) & (q <= upper), axis=1)
    return q, ok


def reach_targets(rig, residual: Callable[[np.ndarray, np.ndarray], np.ndarray], n_targets: int, n: int,
                  rng: np.random.Generator, what: Callable[[int], str], key: str,
                  hint: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``n`` poses in contact, target ``k`` taking poses ``k, k + n_targets, ...`` (round robin), from random
    starts within the sampling ranges (all targets solved in one batch; a pose that fails is drawn again).

    Args:
        rig: The rig.
        residual: ``(q, targets)`` -> (m, k): the residual of poses ``q`` (m, n_joints) to their targets (m,).
        n_targets: Number of targets.
        n: Number of poses.
        rng: The only source of randomness (the starting poses).
        what: ``k`` -> a description of target ``k`` for the error message.
        key: The setup key that places the targets, for the error message.
        hint: The error's fix; default: move the target within reach, or widen the sampling ranges.

    Returns:
        q: (n, n_joints) joint values [rad or m].
        target: (n,) the target of each pose.

    Raises:
        SetupError: a target that fewer than one in 20 starts reach within the joint limits.
    """
    lo, hi = rig.sampling_ranges.T
    target = np.arange(n) % n_targets
    q = np.empty((n, len(lo)))
    pending = np.arange(n)
    tries = np.zeros(n_targets, dtype=int)
    wanted = np.bincount(target, minlength=n_targets)
    while len(pending):
        need = np.bincount(target[pending], minlength=n_targets)
        over = np.flatnonzero((tries > 20 * wanted + 40) & (need > 0))
        if len(over):
            k = int(over[0])
            raise SetupError(f"{what(k)} is out of reach: {wanted[k] - need[k]} of {tries[k]} random starts reached "
                             f"it within the joint limits, {wanted[k]} were needed.", path=rig.setup.path, key=key,
                             hint=hint or "Move it within the arm's reach (`calib show` displays the rig), or widen "
                                          "[sampling] ranges.")
        rows = np.repeat(pending, 2)  # two starts per missing pose
        tries += np.bincount(target[rows], minlength=n_targets)
        qk, ok = solve(lambda qq, r: residual(qq, target[rows][r]), rng.uniform(lo, hi, (len(rows), len(lo))),
                       rig.lower, rig.upper)
        for i in pending.copy():
            hit = np.flatnonzero(ok & (rows == i))
            if len(hit):
                q[i] = qk[hit[0]]
                pending = pending[pending != i]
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
