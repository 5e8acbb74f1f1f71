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
        q: Process noise added per pose, ``Q = q I``; 0 for constant errors (:func:`online_ekf` only).
        std_threshold_length: Stop collecting when every length sigma is below it [m] (:func:`online_ekf` only).
        std_threshold_angle: ... and every angle sigma below this [rad].
        relinearise: :func:`online_ekf_rows` (``calib run``): every update relinearises the poses already in;
            False = the classical filter, which freezes each pose at the linearisation of its time.
        tolerance: :func:`online_ekf_rows`: the Newton decrement of the MAP cost [σ] below which an update stops
            iterating and the end counts as converged.
        final_iterations: :func:`online_ekf_rows`: at most this many Gauss-Newton steps at the last pose.
    """

    iterations_per_pose: int = 3
    q: float = 0.0
    std_threshold_length: float | None = None
    std_threshold_angle: float | None = None
    relinearise: bool = True
    tolerance: float = 1e-3
    final_iterations: int = 50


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
    parameters. Each pose's rows (those of ``problem.data_residual``, in pose order) are one update with
    ``R = sigma² I``; the rows that belong to no single pose (a sockets placement's distances) are one last update.
    The problem's own prior rows are not used: ``P0`` carries the prior.

    **The update relinearises the poses already in** (``options.relinearise``, the default). Each of its
    ``iterations_per_pose`` iterations is a Gauss-Newton step of the MAP cost of the poses so far,
    ``|e|² / σ² + (x - x0)ᵀ P0⁻¹ (x - x0)``, every one of their rows linearised at the current estimate and the
    step halved while it raises that cost; the iterations stop early once the step's Newton decrement
    ``sqrt(gᵀ A⁻¹ g)`` (``A = JᵀJ / σ² + P0⁻¹``, ``g`` the cost's half gradient) is below
    ``options.tolerance`` σ, and ``P = A⁻¹``. With the previous poses at their MAP, the first iteration is the
    Kalman update of the new rows (information form). The classical filter (``relinearise=False``: an iterated
    EKF on the new rows alone, Joseph-form covariance) freezes every pose at the linearisation of its time; with
    tracker noise of 0.1 mm against errors of 10 mm / 1 deg those frozen linearisations leave its end many σ
    from the MAP estimate (docs/estimators.md). After the last pose the relinearised filter iterates until the
    decrement is below the tolerance (at most ``options.final_iterations``).

    ``converged`` says whether the end is the MAP estimate of every pose: the Newton decrement of the full MAP
    cost at the returned estimate is below ``options.tolerance`` σ (it bounds every parameter's distance to the
    MAP estimate in units of its σ, to first order); otherwise the message gives that distance.

    With ``passes > 1``, once every pose is in, up to ``passes - 1`` more Gauss-Newton steps of the full MAP cost
    are taken (the same step and halving; they stop when the estimate moves by less than ``tol``, relative).

    Each update evaluates the whole observation and uses the rows of the poses so far: O(n²) kinematics for n
    poses, for correctness on every kind rather than speed.

    Args:
        problem: Residuals and Jacobian of any kind (its prior, if any, is ignored: pass it as ``prior``).
        prior: Prior on ``dk``; None = the setup's on the physical errors.
        sigma: Noise per residual coordinate [m].
        options: Iterations per update, relinearisation and tolerance (process noise and thresholds are not
            used here).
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
    history, start_x = [], x.copy()
    info0 = np.linalg.inv(P)
    gn = _MapSteps(obs, p, sigma, info0, start_x)
    seen = np.zeros(0, dtype=int)
    evaluations = 0
    for g, rows in enumerate(groups):
        seen = np.concatenate([seen, rows])
        if options.relinearise:
            last = g == len(groups) - 1
            x, state = gn.iterate(x, seen, options.final_iterations if last else options.iterations_per_pose,
                                  options.tolerance)
            P = state.covariance()
            evaluations += state.evaluations
        else:
            x_prior = x.copy()
            for _ in range(max(1, options.iterations_per_pose)):
                e, J = obs.evaluate(x[:p], x[p:])
                e, J = e[rows], J[rows]
                # iterated EKF: e = measured - predicted at x; the innovation about x_prior adds J (x - x_prior)
                y = e + J @ (x - x_prior)
                S = J @ P @ J.T + sigma**2 * np.eye(len(rows))
                K = scipy.linalg.solve(S, J @ P, assume_a="pos").T
                x = x_prior + K @ y
                evaluations += 1
            I_KJ = np.eye(p + k) - K @ J
            P = I_KJ @ P @ I_KJ.T + sigma**2 * K @ K.T  # Joseph form
        history.append(x.copy())
    everything = np.arange(obs.n_data)
    state = gn.at(x, everything)  # the full MAP cost at the end: its decrement says whether this is its minimum
    evaluations += state.evaluations
    done = 1
    while done < passes:  # relinearise every row at the last estimate: Gauss-Newton steps of the MAP cost
        x_bar = x
        x, state = gn.iterate(x, everything, 1, 0.0)
        P = state.covariance()
        evaluations += state.evaluations
        done += 1
        history.append(x.copy())
        if np.linalg.norm(x - x_bar) <= tol * np.linalg.norm(x):
            break
    decrement = state.decrement
    converged = bool(decrement <= options.tolerance)
    plain = Problem(problem.rig, problem.data, observation=obs)
    message = "all poses used" + (f", {done} passes" if done > 1 else "")
    if converged:
        stop = R.TOLERANCE
        message += f"; within {decrement:.2g} σ of the MAP estimate of every pose"
    else:
        stop = R.MAX_ITERATIONS
        message += (f"; the estimate is {decrement:.3g} σ from the MAP estimate of every pose (one Gauss-Newton step "
                    f"away; the tolerance is {options.tolerance:g} σ): not converged")
    result = R.finish(plain, "online-ekf", x, sigma=sigma, iterations=evaluations,
                      wall_time=time.perf_counter() - start, converged=converged, stop_reason=stop,
                      message=message, cost_history=[float(np.sum(plain.residual(x) ** 2))],
                      extra={"history": np.array(history), "poses_used": n, "passes": done, "P": P,
                             "map_decrement": decrement})
    return dataclasses.replace(result, covariance=P)


@dataclass(frozen=True)
class _MapState:
    """The MAP cost's linearisation at one estimate: ``A = JᵀJ / σ² + P0⁻¹`` and its Cholesky factor, the cost's
    half gradient ``g = Jᵀe / σ² + P0⁻¹ (x0 - x)``, the Gauss-Newton step ``A⁻¹ g`` and its Newton decrement
    ``sqrt(g · step)`` [σ], the cost, and the evaluations it took."""

    A: np.ndarray
    g: np.ndarray
    factor: tuple
    step: np.ndarray
    decrement: float
    cost: float
    evaluations: int

    def covariance(self) -> np.ndarray:
        import scipy.linalg
        return scipy.linalg.cho_solve(self.factor, np.eye(len(self.step)))


class _MapSteps:
    """Damped Gauss-Newton (Levenberg-Marquardt) on the MAP cost ``|e_rows|² / σ² + (x - x0)ᵀ P0⁻¹ (x - x0)`` of
    some of an observation's rows.

    The damping is in the prior's metric, ``(A + μ P0⁻¹) δ = g``: a step along a direction the rows so far hardly
    see is bounded by the prior's σ there, which keeps the first updates, whose rows see few directions, from
    jumping along a nonlinear valley (a joint's θ and the tool offset it turns). ``μ`` is carried from one update
    to the next (Nielsen's rule: a step is taken when the cost falls by at least a quarter of what the linearisation
    predicts, and μ shrinks; otherwise μ grows).
    """

    def __init__(self, obs, p: int, sigma: float, info0: np.ndarray, x0: np.ndarray, mu: float = 1e-3) -> None:
        self.obs, self.p, self.sigma, self.info0, self.x0 = obs, p, sigma, info0, x0
        self.mu, self.nu = mu, 2.0

    def _cost(self, x: np.ndarray, e: np.ndarray) -> float:
        d = x - self.x0
        return float(e @ e) / self.sigma**2 + float(d @ self.info0 @ d)

    def _state(self, x: np.ndarray, e: np.ndarray, J: np.ndarray, evaluations: int) -> _MapState:
        import scipy.linalg
        A = J.T @ J / self.sigma**2 + self.info0
        factor = scipy.linalg.cho_factor(A)
        g = J.T @ e / self.sigma**2 + self.info0 @ (self.x0 - x)
        step = scipy.linalg.cho_solve(factor, g)
        return _MapState(A, g, factor, step, float(np.sqrt(max(float(g @ step), 0.0))), self._cost(x, e),
                         evaluations)

    def _evaluate(self, x: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        e, J = self.obs.evaluate(x[: self.p], x[self.p:])
        return e[rows], J[rows]

    def at(self, x: np.ndarray, rows: np.ndarray) -> _MapState:
        """The linearisation at ``x`` (one evaluation)."""
        return self._state(x, *self._evaluate(x, rows), 1)

    def iterate(self, x: np.ndarray, rows: np.ndarray, steps: int, tolerance: float) -> tuple[np.ndarray, _MapState]:
        """At most ``steps`` damped steps from ``x`` (each retried with more damping, up to 30 times, until it
        lowers the cost as the linearisation predicts); stops once the undamped step's decrement is at most
        ``tolerance`` [σ] or no damping helps. Returns the estimate and its linearisation (evaluations counted)."""
        import scipy.linalg
        state = self.at(x, rows)
        evaluations = 1
        for _ in range(max(1, steps)):
            if state.decrement <= tolerance:
                break
            for _ in range(30):
                step = scipy.linalg.solve(state.A + self.mu * self.info0, state.g, assume_a="pos")
                predicted = 2 * float(state.g @ step) - float(step @ state.A @ step)
                trial = x + step
                e, J = self._evaluate(trial, rows)
                evaluations += 1
                cost = self._cost(trial, e)
                rho = (state.cost - cost) / predicted if predicted > 0 else -1.0
                if rho >= 0.25:
                    self.mu *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
                    self.nu = 2.0
                    break
                self.mu *= self.nu
                self.nu *= 2
            else:
                break  # no damping lowers the cost: keep x
            x, state = trial, self._state(trial, e, J, 0)
        return x, dataclasses.replace(state, evaluations=evaluations)
