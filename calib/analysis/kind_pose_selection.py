"""Pose selection for a measurement kind with nuisance parameters (sockets, points, poses, plane, flush).

The pool is the kind's own valid poses (:func:`calib.analysis.kind_analysis.sample_design_data`: a ball in a
socket, a point on a plane, ...). A pose's rows of the kind's Jacobian over ``[dk; nu]`` (gauge dropped, robot
columns in the prior's scaled units, nuisance columns in the same length and angle units, rows divided by the
kind's σ) are its information block ``G_i``; rows that belong to no pose (sockets' known distances) are counted in
``Λ`` with a ridge ``ε I``. The design must make a file the kind's reader accepts (a socket needs two poses, a
plane four): the search starts from the greedy design when it does, else from the pool's first poses (round robin
over the targets), and the exchange keeps it so. The criterion is Ds-optimality, ``log det M - log det M_nn``: the determinant of the
robot block's information once the nuisance is estimated beside it (what :mod:`calib.analysis.kind_analysis`
projects out), searched by the greedy + exchange of :mod:`calib.analysis.exchange`.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.analysis import exchange as _design
from calib.analysis.gauge import gauge_names
from calib.analysis.pose_selection import SelectionOptions
from calib.errors import InputError
from calib.measurements.stack import observe
from calib.model.prior import Prior
from calib.model.rig import Rig
from calib.threads import single_threaded


@dataclass(frozen=True)
class KindPoseSelection:
    """The chosen poses of a kind's pool.

    Attributes:
        index: (N,) rows of the pool, in the order chosen.
        log_det: Ds value ``log det M - log det M_nn`` of the design [log of 1/scaled unit²].
        greedy_log_det: The same of the greedy design (which may not make a complete file).
        exchanges: Accepted swaps.
        stop_reason: ``"no_improvement"``, ``"max_passes"`` or ``"greedy_only"``.
        wall_time: Seconds spent.
    """

    index: np.ndarray
    log_det: float
    greedy_log_det: float
    exchanges: int
    stop_reason: str
    wall_time: float


def information_blocks(rig: Rig, data, options: SelectionOptions = SelectionOptions()
                       ) -> tuple[np.ndarray, np.ndarray, int]:
    """Per-pose information blocks of a data set of the rig's kind.

    Returns:
        G: (n, rows per pose, p_free + k) [1/scaled unit].
        fixed: (p_free + k, p_free + k) information of the rows that belong to no pose.
        p_free: Robot columns (the first of ``G``), gauge dropped.
    """
    observation = observe(rig, data)  # one set's kind, or several sets stacked
    p = len(rig.parameters)
    _, J = observation.evaluate(np.zeros(p), observation.nuisance.initial)
    gauge = set(gauge_names(rig))
    keep = [i for i, name in enumerate(rig.parameters.names) if name not in gauge]
    scale = np.concatenate([rig.parameters.scale(options.length_scale, options.angle_scale)[keep],
                            observation.nuisance.scale(options.length_scale, options.angle_scale)])
    A = np.hstack([J[:, keep], J[:, p:]]) * scale / float(observation.sigma)
    n = len(data)
    per_pose = observation.data_residual(np.zeros(observation.n_data)).size // n
    rest = A[n * per_pose:]
    return A[: n * per_pose].reshape(n, per_pose, -1), rest.T @ rest, len(keep)


def readable(rig: Rig, data) -> bool:
    """True when ``data`` written as the kind's file reads back (a socket with two poses, a plane with four, ...)."""
    from calib.measurements.kinds import read_data

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "design.csv"
        path.write_text(data.to_csv(), encoding="utf-8")
        try:
            read_data(path, rig)
        except InputError:
            return False
    return True


@single_threaded
def select_kind_poses(rig: Rig, pool, count: int, options: SelectionOptions = SelectionOptions(), *,
                      prior: Prior | None = None) -> KindPoseSelection:
    """Choose ``count`` poses of ``pool`` (a data set of the rig's kind) by Ds-optimality (module docstring).

    Args:
        rig: The rig; its selection (gauge dropped) is what the poses must determine.
        pool: The candidates, valid for the kind.
        count: Poses to choose, ``1..len(pool)``.
        options: Scales, ridge and exchange passes (``criterion`` must be ``d`` or ``o1``).
        prior: Add this prior's information on the robot errors (Bayesian design).

    Raises:
        InputError: ``count`` out of range, or a criterion other than ``d`` / ``o1``.
    """
    start = time.perf_counter()
    if options.criterion not in ("d", "o1"):
        raise InputError(f"--criterion {options.criterion} is for laser spots; a measurement kind with nuisance "
                         "parameters is designed by d (Ds-optimality: the robot's errors, the nuisance estimated "
                         "beside them).", key="--criterion")
    if not 1 <= count <= len(pool):
        raise InputError(f"count must be between 1 and the pool size {len(pool)}, not {count}.", key="count")
    G, fixed, p = information_blocks(rig, pool, options)
    Lam = fixed + options.regularization * np.eye(G.shape[-1])
    if prior is not None:
        gauge = set(gauge_names(rig))
        keep = [i for i, name in enumerate(rig.parameters.names) if name not in gauge]
        scale = rig.parameters.scale(options.length_scale, options.angle_scale)[keep]
        Lam[:p, :p] += np.diag((scale / np.asarray(prior.sigma, dtype=float)[keep]) ** 2)
    criterion = _design.DsOptimal(p)
    greedy = _design.greedy(G, count, Lam, criterion)

    def valid(design: list[int]) -> bool:
        return readable(rig, pool.subset(np.array(design)))

    start_design = greedy if valid(greedy) else list(range(count))  # the pool's first poses: round robin, valid
    if not valid(start_design):
        raise InputError(f"{count} poses cannot make a complete file of measurement kind {rig.kind} (see its "
                         "reader's rule: a socket needs two poses, a plane four).", key="--count",
                         hint="Choose more poses (--count).")
    design, history, swaps, reason = _design.exchange(G, start_design, Lam, criterion, options.max_passes,
                                                      options.tol, valid)
    if options.max_passes == 0:
        reason = "greedy_only"
    return KindPoseSelection(np.array(design, dtype=int), history[-1],
                             criterion.score(_design.information(G, np.array(greedy), Lam)), swaps, reason,
                             time.perf_counter() - start)
