"""Online EKF: calibrate while poses are still being collected.

The error vector is the (constant) state; each pose is a measurement of its
2L spot coordinates. Every update relinearises at the current estimate and
iterates (an iterated EKF), which keeps the first, far-from-truth updates from
locking in linearisation error. The covariance update is the Joseph form,
``P = (I - KJ) P (I - KJ)ᵀ + K R Kᵀ``, which stays symmetric and positive
definite under rounding where the short form ``(I - KJ) P`` does not.

The API follows filterpy's ExtendedKalmanFilter: ``x``, ``P``, ``Q``, ``R`` are
plain attributes and ``update`` keeps the prior, the innovation and the gain
for inspection.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from calib.errors import InputError
from calib.measurements.dataset import MeasurementSet
from calib.model.rig import Rig
from . import result as R
from .problem import Prior, Problem


@dataclass(frozen=True)
class OnlineOptions:
    """Options of :func:`online_ekf`.

    Attributes:
        iterations_per_pose: Relinearisations per update (1 = plain EKF).
        q: Process noise added per pose, ``Q = q I``; 0 for constant errors.
        std_threshold_length: Stop collecting when every length sigma is below it [m].
        std_threshold_angle: ... and every angle sigma below this [rad].
    """

    iterations_per_pose: int = 3
    q: float = 0.0
    std_threshold_length: float | None = None
    std_threshold_angle: float | None = None


class OnlineEKF:
    """A Kalman filter on the error vector, fed one pose at a time.

    Args:
        rig: The rig.
        prior: Initial estimate and its standard deviations (``x = mean``, ``P = diag(sigma²)``).
        sigma: Camera noise standard deviation per coordinate [m]: ``R = sigma² I``.
        options: Iterations per update and process noise.

    Attributes:
        x: (p,) current estimate [m, rad].
        P: (p, p) its covariance.
        Q: (p, p) process noise added before each update.
        R: (2L, 2L) measurement noise of one pose.
        x_prior, P_prior: State before the last update.
        y: (2L,) innovation of the last update [m].
        K: (p, 2L) gain of the last update.
    """

    def __init__(self, rig: Rig, prior: Prior, sigma: float, options: OnlineOptions = OnlineOptions()) -> None:
        p, m = len(rig.parameters), 2 * rig.n_lasers
        self.rig, self.options = rig, options
        self.x = np.array(prior.mean, dtype=float)
        self.P = np.diag(np.asarray(prior.sigma, dtype=float) ** 2)
        self.Q = options.q * np.eye(p)
        self.R = sigma**2 * np.eye(m)
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.y, self.K = np.zeros(m), np.zeros((p, m))

    def update(self, q: np.ndarray, spots: np.ndarray) -> None:
        """Fold in one pose: joint values (n_joints,) and measured spots (L, 2) [m]."""
        self.x_prior, P = self.x.copy(), self.P + self.Q
        self.P_prior = P
        z = np.asarray(spots, dtype=float).ravel()
        x = self.x_prior
        for _ in range(max(1, self.options.iterations_per_pose)):
            pred, J = self.rig.spots_and_jacobian(q[None], x)
            J = J[0]
            # iterated EKF: linearise at x, correct the innovation for x != x_prior
            y = z - pred.ravel() - J @ (self.x_prior - x)
            S = J @ P @ J.T + self.R
            K = scipy.linalg.solve(S, J @ P, assume_a="pos").T
            x = self.x_prior + K @ y
        I_KJ = np.eye(len(x)) - K @ J
        self.P = I_KJ @ P @ I_KJ.T + K @ self.R @ K.T  # Joseph form: stays symmetric positive definite
        self.x, self.y, self.K = x, y, K

    @property
    def std(self) -> np.ndarray:
        """(p,) current standard deviations [m, rad]."""
        return np.sqrt(np.diag(self.P))

    def done(self) -> bool:
        """True when every sigma is below the options' thresholds (if set)."""
        o = self.options
        if o.std_threshold_length is None and o.std_threshold_angle is None:
            return False
        limit = self.rig.parameters.scale(o.std_threshold_length or np.inf, o.std_threshold_angle or np.inf)
        return bool(np.all(self.std < limit))


def online_ekf(rig: Rig, data: MeasurementSet, *, prior: Prior | None = None, sigma: float | None = None,
               options: OnlineOptions = OnlineOptions()) -> R.CalibrationResult:
    """Feed the poses of ``data`` one at a time, in order.

    Args:
        rig: The rig.
        data: Poses in collection order.
        prior: Initial estimate and spread; default the setup's prior (10 mm, 1 deg).
        sigma: Camera noise [m]; default the setup's noise model.
        options: See :class:`OnlineOptions`; with thresholds set, it stops at the
            first pose after which every sigma is below them.

    Returns:
        The result after the last pose used; ``extra["history"]`` (k, p) and
        ``extra["std_history"]`` (k, p) hold the estimate and sigmas after each pose,
        ``extra["poses_used"]`` how many were used.
    """
    start = time.perf_counter()
    prior = Prior.from_spec(rig) if prior is None else prior
    sigma = rig.setup.noise.sigma if sigma is None else sigma
    if not sigma > 0:
        raise InputError("the online EKF needs the camera noise sigma > 0.", key="sigma",
                         hint="Pass sigma=<noise standard deviation per coordinate, m>, or set [noise] in the setup.")
    f = OnlineEKF(rig, prior, sigma, options)
    history, std_history = [], []
    reason, used = R.MAX_ITERATIONS, 0
    for used, (q, spots) in enumerate(zip(data.q, data.spots), start=1):
        f.update(q, spots)
        history.append(f.x.copy())
        std_history.append(f.std)
        if f.done():
            reason = R.STD_BELOW
            break
    else:
        reason = R.TOLERANCE
    problem = Problem(rig, data.subset(np.arange(used)))
    result = R.finish(problem, "online-ekf", f.x, sigma=sigma, iterations=used, wall_time=time.perf_counter() - start,
                      converged=True, stop_reason=reason,
                      message="every sigma below the threshold" if reason == R.STD_BELOW else "all poses used",
                      cost_history=[float(np.sum(problem.residual(f.x) ** 2))],
                      extra={"history": np.array(history), "std_history": np.array(std_history), "poses_used": used,
                             "P": f.P})
    # the filter's own covariance is the right one here: it includes the prior
    return dataclasses.replace(result, covariance=f.P)
