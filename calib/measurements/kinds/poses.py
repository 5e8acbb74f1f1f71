"""Full poses of a tool-side frame, measured in a base-side frame: a tracked rigid body, or a camera on the
flange seeing a fixed board.

File: header ``<joint columns>,x,y,z,qx,qy,qz,qw``: the measured frame's position [m] and unit quaternion
in the measuring frame (:mod:`calib.measurements.table_file`).

Setup::

    [measurement]
    kind = "poses"
    tool_link = "tool0"          # the link the measured frame is fixed to
    sigma = 0.0001               # [m] per position coordinate (optional)
    sigma_angle = 0.0005         # [rad] per rotation coordinate (optional)
    tracker = { xyz = [2.0, 0.0, 0.5], rpy = [0.0, 0.0, 3.141593] }  # simulation only: root_M_base
    tool = { xyz = [0.0, 0.0, 0.0], rpy = [0.0, 0.0, 0.0] }          # simulation only: link_M_tool

Unknowns besides ``dk``: the base-side transform, the measuring frame in the root frame
(``base.x, y, z, alpha, beta, theta``), and the tool-side transform, the measured frame in
``tool_link`` (``tool.x, y, z, alpha, beta, theta``); each rotation is ``R0 · Rx · Ry · Rz`` about a
reference from a rigid fit, so that its angles stay small.

Residual per pose, in the root frame, with ``A = root_M_base · measured`` and
``B = root_M_link(dk) · link_M_tool``: ``p_A - p_B`` (3) and ``w · log(R_A R_Bᵀ)`` (3), where
``w = sigma / sigma_angle`` [m/rad] puts both in metres of equal noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from calib.measurements.records import PoseRecords
from calib.errors import MeasurementFileError, SetupError
from calib.measurements.kinds.base import FileLayout, Nuisance, check_table_keys, gauss_newton_nuisance, small_rotation, vee
from calib.measurements.kinds.instrument import placement
from calib.measurements.kinds.points import rigid_fit
from calib.measurements.table_file import read_table, table_csv
from calib.measurements.units import check_positions
from calib.model.chain import point_velocities
from calib.model.rig import Rig
from calib.measurements.kinds.marks import (AXES, Lines, Model, SceneOptions, Spheres, Triads, View,
                                            point_error_scale, rms_3d, root_view)

NAME = "poses"
MEASURED = "the tool poses"
"""What the kind measures, in messages (``calib analyze``: "moves the tool poses like ...")."""
CHAIN_END = "tool_link"
"""The ``[measurement]`` key that names the link the tracked tool is fixed to: the end of the chain."""
GAUGE = "base"
"""The base-side transform absorbs a rigid motion of the base (:func:`calib.analysis.gauge.gauge_names`)."""
DEFAULT_SELECTION = "all"
COLUMNS = ("x", "y", "z", "qx", "qy", "qz", "qw")
UNIT_TOLERANCE = 1e-3
"""A quaternion whose norm differs from 1 by more than this is refused."""
_KEYS = ("tool_link", "sigma", "sigma_angle", "tracker", "tool")
STARTER = """sigma = 0.0001                          # position noise per coordinate [m]
sigma_angle = 0.0005                    # rotation noise per coordinate [rad]"""
"""``calib init --kind poses``: the kind's keys after its measured link, with comments."""
_NAMES = ("x", "y", "z", "alpha", "beta", "theta")


@dataclass(frozen=True)
class PoseOptions:
    """The kind's setup keys: ``sigma`` [m] and ``sigma_angle`` [rad]."""

    sigma: float = 0.0001
    sigma_angle: float = 0.0005

    @property
    def weight(self) -> float:
        """``sigma / sigma_angle`` [m/rad]: the rotation residual's weight."""
        return self.sigma / self.sigma_angle


def options(rig: Rig) -> PoseOptions:
    """Parse the ``[measurement]`` keys of a poses setup.

    Raises:
        SetupError: an unknown key, or a ``sigma`` / ``sigma_angle`` that is not positive.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    table, path = rig.setup.measurement.options, rig.setup.path
    check_table_keys(rig.setup.measurement, _KEYS, path)
    values = {}
    for key, default, limit in (("sigma", 0.0001, 0.1), ("sigma_angle", 0.0005, 0.5)):
        v = table.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < limit) or not math.isfinite(v):
            raise SetupError(f"'{where}.{key}' must be a positive number below {limit}, not {v!r}.", path=path,
                             key=f"{where}.{key}")
        values[key] = float(v)
    return PoseOptions(**values)


@dataclass(frozen=True)
class PoseSet(PoseRecords):
    """Joint values and measured poses.

    Attributes:
        joint_names: Column names of ``q``.
        q: (n, n_joints) joint values [rad or m].
        poses: (n, 4, 4) measured frames in the measuring frame [m].
        source: The file, if any.
        lines: (n,) line of each pose in ``source`` (0 when not from a file).
    """

    joint_names: tuple[str, ...]
    q: np.ndarray
    poses: np.ndarray
    source: Path | None = None
    lines: np.ndarray | None = None

    PER_POSE = ("q", "poses", "lines")

    def to_csv(self, comments: tuple[str, ...] = ()) -> str:
        quats = np.array([pin.Quaternion(M[:3, :3]).coeffs() for M in self.poses])  # x, y, z, w
        columns = {"x": self.poses[:, 0, 3], "y": self.poses[:, 1, 3], "z": self.poses[:, 2, 3],
                   **{c: quats[:, i] for i, c in enumerate(("qx", "qy", "qz", "qw"))}}
        return table_csv(self.joint_names, self.q, columns, {}, comments)


DATA = PoseSet
LAYOUT = FileLayout(COLUMNS)
"""The file's columns besides the joints: :data:`COLUMNS`."""


def read(path: str | Path, rig: Rig) -> PoseSet:
    """Read a poses file for ``rig``.

    Raises:
        MeasurementFileError: see :func:`calib.measurements.table_file.read_table`; also a quaternion whose
            norm is not 1 within :data:`UNIT_TOLERANCE` (naming its line), and positions that look like
            millimetres (:func:`calib.measurements.units.check_positions`).
    """
    options(rig)
    table = read_table(path, rig, COLUMNS)
    xyz, quat = table.values[:, :3], table.values[:, 3:]
    norms = np.linalg.norm(quat, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > UNIT_TOLERANCE)
    if bad.size:
        i = int(bad[0])
        raise MeasurementFileError(f"the quaternion (qx, qy, qz, qw) has norm {norms[i]:.6g}, not 1.", path=table.path,
                                   line=int(table.lines[i]), column="qw",
                                   hint="Write unit quaternions in the order qx, qy, qz, qw.")
    nominal = rig.model.tool_placements(table.q, np.zeros(len(rig.parameters)))[:, 0, :3, 3]
    check_positions(xyz[:, None], nominal[:, None], table.path, int(table.lines[0]), "x")
    poses = np.tile(np.eye(4), (len(xyz), 1, 1))
    for i, (p, qv) in enumerate(zip(xyz, quat)):
        poses[i, :3, :3] = pin.Quaternion(np.array(qv) / np.linalg.norm(qv)).toRotationMatrix()
        poses[i, :3, 3] = p
    return PoseSet(rig.joint_names, table.q, poses, table.path, table.lines)


def _placement(values: np.ndarray, R0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R, dR = small_rotation(R0, values[3:])
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, values[:3]
    return M, dR


class PoseObservation:
    """Measured poses, mapped to the root frame, against the tool frame's forward kinematics."""

    def __init__(self, rig: Rig, data: PoseSet, references: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.rig, self.data = rig, data
        self.options = options(rig)
        self.sigma = self.options.sigma
        self.n_data = 6 * len(data)
        oMl = rig.model.tool_placements(data.q, np.zeros(len(rig.parameters)))[:, 0]
        if references is None:
            R_base, t_base = rigid_fit(data.poses[:, :3, 3], oMl[:, :3, 3])
            rel = np.einsum("nji,njk->nik", oMl[:, :3, :3], np.einsum("ij,njk->nik", R_base, data.poses[:, :3, :3]))
            U, _, Vt = np.linalg.svd(rel.sum(axis=0))
            R_tool = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
        else:
            (R_base, R_tool), t_base = references, np.zeros(3)
        self.references = (R_base, R_tool)
        names = tuple(f"base.{k}" for k in _NAMES) + tuple(f"tool.{k}" for k in _NAMES)
        units = ("m",) * 3 + ("rad",) * 3 + ("m",) * 3 + ("rad",) * 3
        self.nuisance = Nuisance(names, units, np.concatenate([t_base, np.zeros(9)]), {"base": (0, 6), "tool": (6, 12)})

    def evaluate(self, dk: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``e`` (6n,) and ``J`` (6n, p + 12): position rows, then weighted rotation rows, per pose."""
        n, n_dk, w = len(self.data), len(dk), self.options.weight
        base, dR_base = _placement(nu[:6], self.references[0])
        tool, dR_tool = _placement(nu[6:], self.references[1])
        oMl, J_joint = self.rig.model.tool_placements_and_joint_jacobian(self.data.q, dk)
        oMl = oMl[:, 0]
        A = base @ self.data.poses
        B = oMl @ tool
        E = A[:, :3, :3] @ B[:, :3, :3].transpose(0, 2, 1)
        log = np.array([pin.log3(e) for e in E])
        Jlog = np.array([pin.Jlog3(e) for e in E])  # d log(E Exp(d)) / d d
        e = np.concatenate([A[:, :3, 3] - B[:, :3, 3], w * log], axis=1)
        J = np.zeros((n, 6, n_dk + 12))
        # predicted side B: link twist, tool offset and tool angles
        J[:, :3, :n_dk] = point_velocities(B[:, None, :3, 3], J_joint)[:, 0]
        J[:, 3:, :n_dk] = w * Jlog @ J_joint[:, 3:]
        J[:, :3, n_dk + 6: n_dk + 9] = oMl[:, :3, :3]
        for k in range(3):
            omega = vee(oMl[:, :3, :3] @ dR_tool[k] @ tool[:3, :3].T @ oMl[:, :3, :3].transpose(0, 2, 1))
            J[:, 3:, n_dk + 9 + k] = w * np.einsum("nij,nj->ni", Jlog, omega)
        # measured side A: base offset and base angles (J = -de/dx)
        J[:, :3, n_dk: n_dk + 3] = -np.eye(3)
        ET = E.transpose(0, 2, 1)
        for k in range(3):
            J[:, :3, n_dk + 3 + k] = -(self.data.poses[:, :3, 3] @ dR_base[k].T)
            omega = vee(dR_base[k] @ base[:3, :3].T)
            J[:, 3:, n_dk + 3 + k] = -w * np.einsum("nij,njk,k->ni", Jlog, ET, omega)
        return e.ravel(), J.reshape(6 * n, -1)

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        """(n, 6) position [m] and weighted rotation [m] residuals."""
        return e[: self.n_data].reshape(-1, 6)

    def held_out(self, data: PoseSet) -> "PoseObservation":
        """The observation of held-out ``data`` whose nuisance values mean what this one's do."""
        return PoseObservation(self.rig, data, references=self.references)

    def fixed_links(self, nu: np.ndarray) -> list[tuple[str, str, np.ndarray]]:
        """The measured frame as a fixed link, at its estimated placement in ``tool_link``."""
        return fixed_links(self.rig, nu, self.references)

    def fit_nuisance(self, dk: np.ndarray) -> np.ndarray:
        """(12,) base-side and tool-side transforms that best fit the data for fixed ``dk``."""
        return gauss_newton_nuisance(self, dk, self.nuisance.initial)


TOOL_FRAME = "tracked_frame"
"""Name of the fixed link the calibrated URDF gets for the measured frame."""


def fixed_links(rig: Rig, nu: np.ndarray, references: tuple[np.ndarray, np.ndarray]) -> list[tuple[str, str, np.ndarray]]:
    """The measured (tool-side) frame as a fixed link, at its estimated placement in ``tool_link``."""
    return [(TOOL_FRAME, rig.setup.measurement.link, _placement(nu[6:], references[1])[0])]


def observe(rig: Rig, data: PoseSet) -> PoseObservation:
    return PoseObservation(rig, data)



def view(models: tuple[Model, ...], data: PoseSet, options: SceneOptions, fitted, simulated_seed=None) -> View:
    """The measured and predicted tool frames of the current pose as triads, and the origins of every pose with
    magnified error lines.

    Args:
        models: The models; the last is drawn.
        data: The poses data set.
        options: Sizes, colours and error scale.
        fitted: ``fitted()`` is the drawn model's measuring-frame and tool placements.
        simulated_seed: The seed when ``data`` were simulated, for the summary.
    """
    model, geo = models[-1], fitted()
    oMl = model.rig.model.tool_placements(data.q, model.dk)[:, 0]
    predicted = oMl @ geo.link_M_tool
    measured = geo.root_M_base @ data.poses
    a, b = predicted[:, :3, 3], measured[:, :3, 3]
    scale = point_error_scale(b - a, options)
    pal, color = options.palette, getattr(options.palette, model.name)
    marks = [Triads("poses/measured", measured, options.frame_length, options.line_width, AXES),
             Triads(f"poses/{model.name}", predicted, 0.8 * options.frame_length, 1.5 * options.line_width,
                    (color,) * 3),
             Spheres("poses/origins/measured", b, options.point_radius, pal.measured),
             Spheres(f"poses/origins/{model.name}", a, 0.7 * options.point_radius, color),
             Lines("poses/errors", a, a + scale * (b - a), options.line_width, pal.error)]
    colours = (f"measured triads x/y/z #ff0000/#00a000/#0000ff, {model.name} triads #{color:06x}, error lines "
               f"#{pal.error:06x}")
    return root_view(NAME, models, data, marks, rms_3d(b - a), geo, "RMS tool-frame position error", colours, scale,
                     simulated_seed=simulated_seed)


def simulate(rig: Rig, q: np.ndarray, dk: np.ndarray, root_M_base: np.ndarray, link_M_tool: np.ndarray,
             rng: np.random.Generator, sigma: float = 0.0, sigma_angle: float = 0.0) -> PoseSet:
    """Measured poses of the actual robot's tool frame in the base-side frame, with Gaussian noise.

    Args:
        rig: The rig.
        q: (n, n_joints) poses.
        dk: (p,) the actual robot's errors [m, rad].
        root_M_base: (4, 4) the actual measuring frame in the root frame.
        link_M_tool: (4, 4) the actual measured frame in the tool link.
        rng: The only source of randomness.
        sigma: Position noise per coordinate [m].
        sigma_angle: Rotation noise per axis [rad].
    """
    oMl = rig.model.tool_placements(q, dk)[:, 0]
    poses = np.linalg.inv(root_M_base) @ oMl @ link_M_tool
    if sigma or sigma_angle:
        for M in poses:
            M[:3, 3] += rng.normal(0, sigma, 3)
            M[:3, :3] = M[:3, :3] @ pin.exp3(rng.normal(0, sigma_angle, 3))
    return PoseSet(rig.joint_names, np.asarray(q, dtype=float), poses)


def sample_poses(rig: Rig, n: int, rng: np.random.Generator, dk: np.ndarray | None = None) -> np.ndarray:
    """(n, n_joints) poses uniform in the sampling ranges (the tracker's line of sight is not modelled)."""
    lo, hi = rig.sampling_ranges.T
    return rng.uniform(lo, hi, (n, len(lo)))


def simulate_set(rig: Rig, q: np.ndarray, dk: np.ndarray, rng: np.random.Generator, noise: bool = True
                 ) -> tuple[PoseSet, dict]:
    """The actual robot's tool frame ``measurement.tool`` (default: ``tool_link`` itself) seen from the measuring
    frame ``measurement.tracker`` (default :data:`calib.measurements.kinds.points.DEFAULT_TRACKER`), with the
    setup's ``sigma`` and ``sigma_angle`` when ``noise``.

    Returns:
        The set, and its truth: ``root_M_base`` and ``link_M_tool`` (4, 4), ``noise``.
    """
    from calib.measurements.kinds.points import DEFAULT_TRACKER

    opts = options(rig)
    base, tool = placement(rig, "tracker", DEFAULT_TRACKER), placement(rig, "tool", np.eye(4))
    data = simulate(rig, q, dk, base, tool, rng, opts.sigma if noise else 0.0, opts.sigma_angle if noise else 0.0)
    truth = {"root_M_base": base.tolist(), "link_M_tool": tool.tolist(),
             "noise": f"gauss:{opts.sigma:g}, angle gauss:{opts.sigma_angle:g}" if noise else "none"}
    return data, truth
