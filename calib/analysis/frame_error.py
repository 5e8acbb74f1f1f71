"""How far a calibrated robot's tool frames are from the true robot's, measured and predicted.

The measured error is plain forward kinematics of two robots (:meth:`calib.model.rig.Rig.perturbed_model`),
the calibrated and the true one, at poses of one's choosing (fresh poses, not the calibration's). The
prediction is the Cramér-Rao one: an estimate ``dk ~ N(true, C)`` moves frame ``f`` at pose ``q`` by
``G_f(q) d``, ``G`` the (3, p) Jacobian of its position, so the expected squared distance is
``tr(G C Gᵀ)``; :func:`predicted_frame_error` is the root of its mean over poses and frames.
"""

from __future__ import annotations

import numpy as np

from calib.model.chain import point_velocities
from calib.model.rig import Rig


def frame_positions(rig: Rig, q: np.ndarray, dk: np.ndarray) -> np.ndarray:
    """(n, T, 3) positions of the rig's tool frames (the lasers for spots, the measured link otherwise) by plain
    forward kinematics of the robot with errors ``dk`` (p,) [m, rad], in the rig's world frame [m]."""
    model = rig.perturbed_model(dk)
    return model.tool_placements(np.atleast_2d(q), np.zeros(0))[..., :3, 3]


def frame_error(rig: Rig, q: np.ndarray, dk: np.ndarray, dk_true: np.ndarray) -> float:
    """RMS over poses and frames of the distance between the tool frames of ``dk`` and of ``dk_true`` [m].

    Args:
        rig: The rig (its selection is the layout of both vectors).
        q: (n, n_joints) poses [rad or m].
        dk: (p,) the calibrated errors [m, rad].
        dk_true: (p,) the true errors [m, rad].
    """
    d = frame_positions(rig, q, dk) - frame_positions(rig, q, dk_true)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=-1))))


def predicted_frame_error(rig: Rig, q: np.ndarray, dk: np.ndarray, covariance: np.ndarray) -> float:
    """The RMS frame error :func:`frame_error` should show for an estimate of covariance ``covariance`` [m].

    Args:
        rig: The rig.
        q: (n, n_joints) poses [rad or m].
        dk: (p,) the estimate (where the Jacobian is taken) [m, rad].
        covariance: (p, p) its covariance [m², rad², m·rad].
    """
    oMf, J_joint = rig.model.tool_placements_and_joint_jacobian(np.atleast_2d(q), np.asarray(dk, dtype=float))
    G = point_velocities(oMf[..., :3, 3], J_joint)  # (n, T, 3, p)
    squared = np.einsum("ntip,pq,ntiq->nt", G, np.asarray(covariance, dtype=float), G)
    return float(np.sqrt(np.mean(squared)))


__all__ = ["frame_error", "frame_positions", "predicted_frame_error"]
