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

from calib.errors import InputError
from calib.measurements.dataset import MeasurementSet
from calib.measurements.kinds.base import pose_groups_of
from calib.measurements.kinds.laser_screen import laser_screen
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
        p, m = len(rig.parameters), 2 * len(rig.frame_names)
        self.rig, self.options = rig, options
        self.x = np.array(prior.mean, dtype=float)
        self.P = np.diag(np.asarray(prior.sigma, dtype=float) ** 2)
        self.Q = options.q * np.eye(p)
        self.R = sigma**2 * np.eye(m)
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.y, self.K = np.zeros(m), np.zeros((p, m))

    def update(self, q: np.ndarray, spots: np.ndarray) -> None:
        """Fold in one pose: joint values (n_joints,) and measured spots (L, 2) [m]."""
        import scipy.linalg  # here, not at the top: a run that never calls it skips 0.2 s of import
        self.x_prior, P = self.x.copy(), self.P + self.Q
        self.P_prior = P
        z = np.asarray(spots, dtype=float).ravel()
        x = self.x_prior
        for _ in range(max(1, self.options.iterations_per_pose)):
            pred, J = laser_screen(self.rig).spots_and_jacobian(q[None], x)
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


def online_ekf_rows(problem: Problem, prior: Prior | None, sigma: float, options: OnlineOptions = OnlineOptions(),
                    nuisance_sigma: tuple[float, float] = (10.0, 1.0), passes: int = 1, tol: float = 1e-12
                    ) -> R.CalibrationResult:
    """The online EKF over ``x = [dk; nuisance]`` of any measurement kind, one pose's rows at a time.

    The state starts at ``problem.x0`` with covariance ``P0``: the prior's on ``dk`` (its full covariance, so a
    base set's correlated prior too; 10 mm / 1 deg without one) and ``nuisance_sigma²`` on the nuisance
    parameters. Each pose's rows (those of ``problem.data_residual``, in pose order) are one iterated update
    with ``R = sigma² I``; the rows that belong to no single pose (a sockets placement's distances) are one
    last update. The problem's own prior rows are not used: ``P0`` carries the prior.

    With ``passes > 1``, once every pose is in, every row is relinearised at the last estimate and the
    linearised problem is solved again from ``P0``: what a Kalman pass over the same rows gives, computed in
    information form (``(JᵀJ / σ² + P0⁻¹) δ = Jᵀe / σ² + P0⁻¹ (x0 - x)``, without the pass's rounding). A pass is
    one Gauss-Newton step of the MAP problem, halved while it raises the MAP cost; the passes stop when the
    estimate moves by less than ``tol`` (relative). One pass is the online estimate; the later ones relinearise the early poses, whose first
    linearisation was far from the final estimate.

    Each update evaluates the whole observation and uses its pose's rows: O(n²) kinematics for n poses, for
    correctness on every kind rather than speed.

    Args:
        problem: Residuals and Jacobian of any kind (its prior, if any, is ignored: pass it as ``prior``).
        prior: Prior on ``dk``; None = the setup's on the physical errors.
        sigma: Noise per residual coordinate [m].
        options: Relinearisations per update (process noise and thresholds are not used here).
        nuisance_sigma: Initial standard deviation of the nuisance lengths [m] and angles [rad].
    """
    import scipy.linalg  # here, not at the top: a run that never calls it skips 0.2 s of import

    start = time.perf_counter()
    p, k = problem.n_robot, len(problem.nuisance)
    prior = Prior.from_spec(problem.rig) if prior is None else prior
    P = np.zeros((p + k, p + k))
    P[:p, :p] = np.linalg.inv(prior.information)
    P[p:, p:] = np.diag(problem.nuisance.scale(*nuisance_sigma) ** 2)
    x = problem.x0.copy()
    x[:p] = prior.mean
    obs = problem.observation
    n = len(problem.data)
    groups = pose_groups_of(obs, n)  # several sets: each set's poses in turn
    history, P0, start_x = [], P.copy(), x.copy()
    for rows in groups:
        x_prior = x.copy()
        for _ in range(max(1, options.iterations_per_pose)):
            e, J = obs.evaluate(x[:p], x[p:])
            e, J = e[rows], J[rows]
            # iterated EKF: e = measured - predicted at x; the innovation about x_prior adds J (x - x_prior)
            y = e + J @ (x - x_prior)
            S = J @ P @ J.T + sigma**2 * np.eye(len(rows))
            K = scipy.linalg.solve(S, J @ P, assume_a="pos").T
            x = x_prior + K @ y
        I_KJ = np.eye(p + k) - K @ J
        P = I_KJ @ P @ I_KJ.T + sigma**2 * K @ K.T  # Joseph form
        history.append(x.copy())
    done = 1
    info0 = np.linalg.inv(P0)

    def map_cost(x: np.ndarray, e: np.ndarray) -> float:
        d = x - start_x
        return float(e @ e) / sigma**2 + float(d @ info0 @ d)

    e_all, J_all = obs.evaluate(x[:p], x[p:])
    while done < passes:  # relinearise every row at the last estimate: the linearised problem, solved at once
        x_bar, cost = x, map_cost(x, e_all)
        A = J_all.T @ J_all / sigma**2 + info0
        factor = scipy.linalg.cho_factor(A)
        step = scipy.linalg.cho_solve(factor, J_all.T @ e_all / sigma**2 + info0 @ (start_x - x_bar))
        for _ in range(30):  # halve a step that raises the MAP cost (a nonlinear valley)
            x = x_bar + step
            e_new, J_new = obs.evaluate(x[:p], x[p:])
            if map_cost(x, e_new) <= cost:
                break
            step = step / 2
        else:
            x, e_new, J_new = x_bar, e_all, J_all
        e_all, J_all = e_new, J_new
        P = scipy.linalg.cho_solve(factor, np.eye(p + k))
        done += 1
        history.append(x.copy())
        if np.linalg.norm(x - x_bar) <= tol * np.linalg.norm(x):
            break
    plain = Problem(problem.rig, problem.data, observation=obs)
    message = "all poses used" + (f", {done} passes" if done > 1 else "")
    result = R.finish(plain, "online-ekf", x, sigma=sigma, iterations=done * len(groups),
                      wall_time=time.perf_counter() - start, converged=True, stop_reason=R.TOLERANCE,
                      message=message, cost_history=[float(np.sum(plain.residual(x) ** 2))],
                      extra={"history": np.array(history), "poses_used": n, "passes": done, "P": P})
    return dataclasses.replace(result, covariance=P)
