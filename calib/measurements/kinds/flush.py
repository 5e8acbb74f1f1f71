"""A flat face of the tool pressed flush on a plane, like a gripper's fingertips on a table.

File: header ``<joint columns>,plane``: one row per pose, ``plane`` a label
(:mod:`calib.measurements.table_file`).

Setup::

    [measurement]
    kind = "flush"
    contact_link = "gripper_left_base_link"   # the link the flat face is fixed to
    offset = [0.0, 0.0, -0.12]                # [m] the contact frame's origin in that link (fixed)
    sigma = 0.001                             # [m] of height (optional)
    sigma_angle = 0.001                       # [rad] of roll and pitch (optional)
    planes = { table = { normal = [0.0, 0.0, 1.0], d = 0.72 } }  # known planes (optional)

The contact frame is ``C = contact_link · Trans(offset) · Rx(cx) · Ry(cy)``: its z axis is the face's
normal. The two tilts ``contact.cx, contact.cy`` [rad] are nuisance; the offset is fixed, because its
component along the normal is the gauge of the plane distance and its in-plane part is unobservable.
Each plane has a unit normal ``n = normalise(n0 + a u + b v)`` about a reference ``n0`` (the contact
frames' mean z axis) and a distance ``d`` [m], in the chain's base frame (``n · p = d``):
``plane.<label>.a, b`` [rad], ``plane.<label>.d`` [m].

Residuals per pose, with ``n_C = R_Cᵀ n``: the height ``n · p_C - d`` [m], the roll
``atan2(n_C,y, n_C,z)`` and the pitch ``-asin(n_C,x)`` [rad], each 0 when flush. The angles are
weighed by ``w = sigma / sigma_angle`` [m/rad], so that every row is in metres of equal noise.

A plane named in ``planes`` is known, as for the ``plane`` kind (:func:`calib.measurements.kinds.plane.known_planes`):
fixed, or estimated with a prior (``sigma_d`` [m], ``sigma_normal`` [rad]) whose rows follow the poses' rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.errors import SetupError
from calib.measurements.kinds import ik
from calib.measurements.kinds.base import FileLayout, check_table_keys, gauss_newton_nuisance
from calib.measurements.kinds.instrument import planes as setup_or_default_planes
# the plane kind's gauge rule is the flush kind's too (module attribute: gauge), and its rank-rule hint (planes_fix)
from calib.measurements.kinds.plane import (KnownPlane, Planes, PlaneSet, gauge, known_planes, plane_basis,
                                            planes_fix, read_plane_poses, scale_symmetry, setup_offset)
from calib.model.chain import point_velocities, skew
from calib.model.rig import Rig
from calib.model.transforms import rot
from calib.measurements.kinds.marks import (AXES, PAIRED, Marker, Model, SceneOptions, Spheres, Triads, View,
                                            node_label, plane_patch, root_view)

NAME = "flush"
MEASURED = "the contacts"
"""What the kind measures, in messages (``calib analyze``: "moves the contacts like ...")."""
CHAIN_END = "contact_link"
"""The ``[measurement]`` key that names the link whose face lies flush: the end of the chain."""
GAUGE = "base"
"""The planes absorb the base motions a flush contact cannot see (:func:`calib.analysis.gauge.gauge_names`),
unless the setup knows one (:func:`gauge`, the plane kind's rule)."""
DEFAULT_SELECTION = "all"
_KEYS = ("contact_link", "offset", "sigma", "sigma_angle", "planes")
STARTER = """offset = [0.0, 0.0, 0.0]                # the contact frame in its link [m]
sigma = 0.0001                          # height noise [m]
sigma_angle = 0.0005                    # tilt noise [rad]
# planes = { table = { normal = [0.0, 0.0, 1.0], d = 0.72 } }  # known planes [m]: their distances see the scale"""
"""``calib init --kind flush``: the kind's keys after its measured link, with comments."""
CONTACT_FRAME = "flush_contact"
"""Name of the fixed link the calibrated URDF gets for the contact frame."""


@dataclass(frozen=True)
class FlushOptions:
    """The kind's setup keys.

    Attributes:
        offset: (3,) the contact frame's origin in ``contact_link`` [m].
        sigma: Noise of the height [m].
        sigma_angle: Noise of the roll and the pitch [rad].
    """

    offset: np.ndarray
    sigma: float = 0.001
    sigma_angle: float = 0.001

    @property
    def weight(self) -> float:
        """``sigma / sigma_angle`` [m/rad]: the angle rows' weight."""
        return self.sigma / self.sigma_angle


def options(rig: Rig) -> FlushOptions:
    """Parse the ``[measurement]`` keys of a flush setup.

    Raises:
        SetupError: an unknown key, an ``offset`` that is not 3 numbers, or a bad ``sigma`` / ``sigma_angle``.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    table, path = rig.setup.measurement.options, rig.setup.path
    check_table_keys(rig.setup.measurement, _KEYS, path)
    offset = setup_offset(table, path, rig.setup.measurement.table)
    values = {}
    for key, default, limit, unit in (("sigma", 0.001, 0.1, "metres"), ("sigma_angle", 0.001, 0.5, "radians")):
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 < value < limit) \
                or not math.isfinite(value):
            raise SetupError(f"'{where}.{key}' must be a positive number of {unit} below {limit:g}, not "
                             f"{value!r}.", path=path, key=f"{where}.{key}")
        values[key] = float(value)
    return FlushOptions(np.array(offset, dtype=float), **values)


@dataclass(frozen=True)
class FlushSet(PlaneSet):
    """Joint values of poses with the tool's face flush on a plane: the fields, labels and CSV of
    :class:`calib.measurements.kinds.plane.PlaneSet`."""


DATA = FlushSet
LAYOUT = FileLayout(("plane",))
"""The file's columns besides the joints: the plane's label (a plane file's layout)."""


def read(path: str | Path, rig: Rig) -> FlushSet:
    """Read a flush file for ``rig``.

    Raises:
        MeasurementFileError: see :func:`calib.measurements.kinds.plane.read_plane_poses`.
    """
    options(rig)
    return read_plane_poses(path, rig, FlushSet)


def _drot(axis: str, angle: float) -> np.ndarray:
    """d rot(axis, angle) / d angle (3, 3)."""
    K = skew(np.eye(3)["xyz".index(axis)])
    return rot(axis, angle) @ K


@dataclass(frozen=True)
class FlushFigures:
    """How flush a set of poses is.

    Attributes:
        poses: Number of poses.
        height_rms: RMS of the heights [m].
        roll_rms: RMS of the rolls [rad].
        pitch_rms: RMS of the pitches [rad].
        height_max: Largest absolute height [m].
    """

    poses: int
    height_rms: float
    roll_rms: float
    pitch_rms: float
    height_max: float

    @classmethod
    def of(cls, residual: np.ndarray) -> "FlushFigures":
        """From the (n, 3) heights [m], rolls and pitches [rad] of :meth:`FlushObservation.data_residual`."""
        r = np.asarray(residual, dtype=float).reshape(-1, 3)
        rms = np.sqrt(np.mean(r**2, axis=0)) if len(r) else np.zeros(3)
        return cls(len(r), float(rms[0]), float(rms[1]), float(rms[2]),
                   float(np.abs(r[:, 0]).max()) if len(r) else 0.0)

    def as_dict(self) -> dict:
        """Heights in mm, angles in degrees: the figures a FIGAROH user compares first."""
        return {"poses": self.poses, "height_rms_mm": 1e3 * self.height_rms, "height_max_mm": 1e3 * self.height_max,
                "roll_rms_deg": math.degrees(self.roll_rms), "pitch_rms_deg": math.degrees(self.pitch_rms)}


class FlushObservation:
    """Heights, rolls and pitches of the contact frame against its plane.

    Args:
        rig: The rig.
        data: The poses.
        like: A calibration's observation whose plane references (and so nuisance layout) this one shares;
            ``data``'s labels must be among its planes.
    """

    def __init__(self, rig: Rig, data: FlushSet, like: "FlushObservation | None" = None,
                 known: dict[str, KnownPlane] | None = None) -> None:
        self.rig, self.data = rig, data
        self.options = options(rig)
        self.sigma = self.options.sigma
        known = known_planes(rig) if known is None else known
        labels = data.planes if like is None else like.labels
        unknown = sorted(set(data.plane.tolist()) - set(labels))
        if unknown:
            raise ValueError(f"planes {unknown} are not among the calibration's {list(labels)}")
        self.labels = labels
        self.index = np.array([labels.index(label) for label in data.plane], dtype=int)
        if like is not None:
            self.planes, self.nuisance = like.planes, like.nuisance
        else:
            R, p = self._contact(np.zeros(len(rig.parameters)), np.zeros(2))
            frames, fitted = [], []
            for k, label in enumerate(labels):
                at = self.index == k
                n0 = R[at][:, :, 2].mean(axis=0)
                n0 = known[label].normal if label in known else n0 / np.linalg.norm(n0)
                frames.append((n0, *plane_basis(n0)))
                fitted.append(float(np.mean(p[at] @ n0)))
            self.planes = Planes(labels, frames, known, 2)
            self.nuisance = self.planes.nuisance(["contact.cx", "contact.cy"], ["rad", "rad"], [np.zeros(2)],
                                                 {"contact": (0, 2)}, fitted)
        self.n_data = 3 * len(data) + self.planes.n_prior
        """Rows of :meth:`evaluate`: three per pose, then the known planes' prior rows."""

    @property
    def frames(self) -> list:
        """``(n0, u, v)`` of each plane (:class:`calib.measurements.kinds.plane.Planes`)."""
        return self.planes.frames

    def _contact(self, dk: np.ndarray, tilts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3, 3) ``R_C`` and (n, 3) ``p_C`` of the contact frames in the base frame."""
        oMl = self.rig.model.tool_placements(self.data.q, dk)[:, 0]
        return oMl[:, :3, :3] @ rot("x", tilts[0]) @ rot("y", tilts[1]), oMl[:, :3, :3] @ self.options.offset + \
            oMl[:, :3, 3]

    def contact_frames(self, dk: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """(n, 4, 4) the contact frames in the base frame."""
        R, p = self._contact(dk, nu[:2])
        M = np.zeros((len(p), 4, 4))
        M[:, :3, :3], M[:, :3, 3], M[:, 3, 3] = R, p, 1.0
        return M

    def normals(self, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(planes, 3) unit normals and (planes, 3, 2) their derivatives with respect to ``a, b``."""
        return self.planes.normals(nu)

    def distances(self, nu: np.ndarray) -> np.ndarray:
        """(planes,) the planes' distances ``d`` [m]."""
        return self.planes.distances(nu)

    def predicted(self, dk: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """(n, 3) height [m], roll and pitch [rad] of each pose's contact frame against its plane."""
        R, p = self._contact(dk, nu[:2])
        n = self.normals(nu)[0][self.index]
        n_C = np.einsum("nji,nj->ni", R, n)
        height = np.einsum("ni,ni->n", n, p) - self.distances(nu)[self.index]
        return np.column_stack([height, np.arctan2(n_C[:, 1], n_C[:, 2]),
                                -np.arcsin(np.clip(n_C[:, 0], -1.0, 1.0))])

    def evaluate(self, dk: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``e`` (3n,) rows height, w·roll, w·pitch per pose, and ``J`` (3n, p + 2 + 3 planes)."""
        n_dk, N, w = len(dk), len(self.data), self.options.weight
        oMl, J_joint = self.rig.model.tool_placements_and_joint_jacobian(self.data.q, dk)
        R_l = oMl[:, 0, :3, :3]
        Rx, Ry = rot("x", nu[0]), rot("y", nu[1])
        R = R_l @ Rx @ Ry
        p = R_l @ self.options.offset + oMl[:, 0, :3, 3]
        normals, d_normals = self.normals(nu)
        n, dn = normals[self.index], d_normals[self.index]  # (N, 3), (N, 3, 2)
        n_C = np.einsum("nji,nj->ni", R, n)
        height = np.einsum("ni,ni->n", n, p) - self.distances(nu)[self.index]
        roll = np.arctan2(n_C[:, 1], n_C[:, 2])
        pitch = -np.arcsin(np.clip(n_C[:, 0], -1.0, 1.0))
        # d(roll, pitch) / d n_C: (N, 2, 3)
        yz = n_C[:, 1] ** 2 + n_C[:, 2] ** 2
        D = np.zeros((N, 2, 3))
        D[:, 0, 1], D[:, 0, 2] = n_C[:, 2] / yz, -n_C[:, 1] / yz
        D[:, 1, 0] = -1.0 / np.sqrt(np.maximum(1.0 - n_C[:, 0] ** 2, 1e-300))
        J = np.zeros((N, 3, n_dk + len(nu)))
        # robot errors: dp = v_O + w x p, d n_C = R_Cᵀ (n x w) for the angular velocity w
        J[:, 0, :n_dk] = np.einsum("ni,nip->np", n, point_velocities(p[:, None], J_joint)[:, 0])
        dnC_dk = np.einsum("nji,njk,nkp->nip", R, skew(n), J_joint[:, 3:])
        J[:, 1:, :n_dk] = np.einsum("nai,nip->nap", D, dnC_dk)
        # tilts: d n_C = (dR_C)ᵀ n
        for c, dR in enumerate((R_l @ _drot("x", nu[0]) @ Ry, R_l @ Rx @ _drot("y", nu[1]))):
            J[:, 1:, n_dk + c] = np.einsum("nai,nji,nj->na", D, dR, n)
        # planes: dh = dn · p - dd, d n_C = R_Cᵀ dn
        rows = np.flatnonzero(self.planes.cols[self.index] >= 0)
        cols = n_dk + self.planes.cols[self.index[rows]]
        for c in range(2):
            J[rows, 0, cols + c] = np.einsum("ni,ni->n", dn[rows, :, c], p[rows])
            J[rows, 1:, cols + c] = np.einsum("nai,nji,nj->na", D[rows], R[rows], dn[rows, :, c])
        J[rows, 0, cols + 2] = -1.0
        J[:, 1:] *= w
        predicted = np.column_stack([height, w * roll, w * pitch])
        e, J = -predicted.ravel(), J.reshape(3 * N, -1)
        if self.planes.n_prior:
            e_p, J_p = self.planes.prior_rows(nu, self.sigma, J.shape[1], n_dk)
            e, J = np.concatenate([e, e_p]), np.vstack([J, J_p])
        return e, J

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        """(n, 3) height [m], roll and pitch [rad] of each pose, signs flipped (``0 - predicted``)."""
        r = np.array(e[: 3 * len(self.data)], dtype=float).reshape(len(self.data), 3)
        r[:, 1:] /= self.options.weight
        return r

    def noise_residual(self, e: np.ndarray) -> np.ndarray:
        """(n, 3) height, ``w`` · roll and ``w`` · pitch of each pose [m of equal noise, ``w = sigma / sigma_angle``]:
        the rows σ is estimated from and outliers are measured in (:func:`calib.measurements.kinds.base.noise_residual_of`)."""
        return np.array(e[: 3 * len(self.data)], dtype=float).reshape(len(self.data), 3)

    def figures(self, dk: np.ndarray, nu: np.ndarray) -> FlushFigures:
        """Height, roll and pitch RMS of these poses at ``(dk, nu)``."""
        return FlushFigures.of(self.predicted(dk, nu))

    def held_out(self, data: FlushSet) -> "FlushObservation":
        """The observation of held-out ``data`` on this one's planes (its labels must be among them)."""
        return FlushObservation(self.rig, data, like=self)

    def held_out_scores(self, test: FlushSet, dk: np.ndarray, nu: np.ndarray) -> dict[str, dict]:
        """FIGAROH's two held-out figures of ``test``, robot errors and contact tilts fixed.

        ``"transfer"``: the training planes kept, on the test poses whose label is a training plane;
        ``"re-registered"``: the planes refitted on the test poses (optimistic: the planes absorb part of
        the error). Heights in mm, angles in degrees.
        """
        scores: dict[str, dict] = {}
        known = np.isin(test.plane, self.labels)
        if known.any():
            figures = self.held_out(test.subset(known)).figures(dk, nu)
            scores["transfer"] = {**figures.as_dict(), "poses_without_a_training_plane": int((~known).sum())}
        own = FlushObservation(self.rig, test)
        nu_test = _refit_planes(own, dk, nu[:2])
        scores["re-registered"] = {**own.figures(dk, nu_test).as_dict(), "optimistic": True}
        return scores

    def fixed_links(self, nu: np.ndarray) -> list[tuple[str, str, np.ndarray]]:
        """The contact frame as a fixed link of ``contact_link``, with its estimated tilts."""
        return [(CONTACT_FRAME, self.rig.setup.measurement.link, link_M_contact(self.options.offset, nu[:2]))]

    def fit_nuisance(self, dk: np.ndarray) -> np.ndarray:
        """(2 + 3 planes,) contact tilts and planes that best fit the data for fixed ``dk``."""
        return gauss_newton_nuisance(self, dk, self.nuisance.initial)


def _refit_planes(observation: FlushObservation, dk: np.ndarray, tilts: np.ndarray) -> np.ndarray:
    """The observation's nuisance with ``tilts`` fixed and its planes fitted by Gauss-Newton (dk fixed)."""
    nu = np.array(observation.nuisance.initial, dtype=float)
    nu[:2] = tilts
    p = len(dk)
    for _ in range(30):  # a known plane with a σ keeps its prior rows; a fixed one has no columns
        e, J = observation.evaluate(dk, nu)
        step = np.linalg.lstsq(J[:, p + 2:], e, rcond=None)[0] if J.shape[1] > p + 2 else np.zeros(0)
        nu[2:] += step
        if np.linalg.norm(step) < 1e-13:
            break
    return nu


def link_M_contact(offset: np.ndarray, tilts: np.ndarray) -> np.ndarray:
    """(4, 4) ``Trans(offset) · Rx(cx) · Ry(cy)``: the contact frame in ``contact_link``."""
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = rot("x", tilts[0]) @ rot("y", tilts[1]), offset
    return M


def symmetries(rig: Rig, observation: FlushObservation) -> np.ndarray:
    """(k, p + nuisance) motions of ``[dk; nuisance]`` that multiply every height by one factor and keep every
    tilt (k = 0 or 1): the arm's scale, as for the plane kind (:func:`calib.measurements.kinds.plane.scale_symmetry`).

    The fixed offset does not grow with the arm, but at a flush contact its part along the plane's normal is the
    same at every pose, ``(Rx(cx) Ry(cy) e_z) · offset``, and the planes take it; the angles do not change. So flush
    contacts on planes of unknown distance do not see the arm's size either, nor those on one known table about
    whose point on the first joint's axis the arm can grow (tests/test_plane_rank.py).
    """
    inner = getattr(observation, "inner", observation)  # an elastic observation's kind's own
    tilts = inner.nuisance.initial[:2]
    normal = rot("x", tilts[0]) @ rot("y", tilts[1]) @ np.array([0.0, 0.0, 1.0])
    return scale_symmetry(rig, observation, float(normal @ inner.options.offset))


def observe(rig: Rig, data: FlushSet) -> FlushObservation:
    return FlushObservation(rig, data)


def unseen_fix(rig: Rig, data: FlushSet | None = None, directions: tuple = ()) -> str:
    """What a flush set can add to see the directions it does not: the plane kind's fixes
    (:func:`calib.measurements.kinds.plane.planes_fix`), its planes at the nominal robot's estimate."""
    return planes_fix(rig, None if data is None else FlushObservation(rig, data), directions)



def view(models: tuple[Model, ...], data: FlushSet, options: SceneOptions, fitted, simulated_seed=None) -> View:
    """The contact frame of every pose as a triad, its origin coloured by plane, and a patch of each plane.

    Args:
        models: The models; the last is drawn.
        data: The flush data set.
        options: Sizes and colours.
        fitted: ``fitted()`` is the drawn model's contact frame and planes.
        simulated_seed: The seed when ``data`` were simulated, for the summary.
    """
    model, geo = models[-1], fitted()
    obs = FlushObservation(model.rig, data)
    oMl = model.rig.model.tool_placements(data.q, model.dk)[:, 0]
    frames = oMl @ geo.link_M_tool  # (n, 4, 4) the contact frames in the base frame
    p = frames[:, :3, 3]
    marks = [Triads(f"flush/{model.name}", frames, options.frame_length, options.line_width, AXES)]
    heights = np.empty(len(p))
    for k, label in enumerate(obs.labels):
        color = PAIRED[(2 * k + 1) % len(PAIRED)]
        at = data.plane == label
        normal, d = geo.planes[label]
        heights[at] = p[at] @ normal - d
        marks.append(Spheres(f"flush/{node_label(label)}/contacts", p[at], options.point_radius, color))
        marks.append(plane_patch(f"flush/{node_label(label)}/patch", p[at], normal, d, color))
    marks.append(Marker("flush/current", p, 1.6 * options.point_radius, options.palette.error))
    return root_view(NAME, models, data, marks, float(np.sqrt(np.mean(heights**2))), geo,
                     "RMS height of the contact frames above their plane",
                     "contact frames x/y/z #ff0000/#00a000/#0000ff, their origins and plane patches by plane; "
                     f"current pose #{options.palette.error:06x}", simulated_seed=simulated_seed)


def simulate(rig: Rig, q: np.ndarray, dk: np.ndarray, tilts: np.ndarray, planes: dict[str, tuple[np.ndarray, float]],
             labels: np.ndarray) -> tuple[FlushSet, np.ndarray]:
    """Poses of the actual robot and how far from flush each is, for planes ``n · p = d`` in the base frame.

    A real flush contact is the robot's posture that puts the face on the plane; a simulation gives the
    poses and the residual they have (to be zero for a perfect contact, within the arm's compliance for
    a real one). Use with :func:`flush_poses` to move poses onto their planes.

    Args:
        rig: The rig.
        q: (n, n_joints) poses.
        dk: (p,) the actual robot's errors [m, rad].
        tilts: (2,) the actual contact tilts ``cx, cy`` [rad].
        planes: ``{label: (unit normal (3,), d [m])}``.
        labels: (n,) the plane of each pose.

    Returns:
        The set, and (n, 3) its heights [m], rolls and pitches [rad] on the actual robot.
    """
    data = FlushSet(rig.joint_names, np.asarray(q, dtype=float), np.asarray(labels).astype(str))
    observation = FlushObservation(rig, data, known={})  # every plane a nuisance, set to the given one below
    nu = np.array(observation.nuisance.initial, dtype=float)
    nu[:2] = tilts
    normals = np.array([planes[label][0] for label in observation.labels], dtype=float)
    for k, (n0, u, v) in enumerate(observation.frames):
        n = normals[k] / np.linalg.norm(normals[k])
        if n @ n0 < 0:
            raise ValueError(f"plane '{observation.labels[k]}': its normal points away from the contact frames' z")
        m = n / (n @ n0)  # n0 + a u + b v, normalised to n
        nu[2 + 3 * k: 5 + 3 * k] = [m @ u, m @ v, planes[observation.labels[k]][1]]
    return data, observation.predicted(dk, nu)


def flush_poses(rig: Rig, q: np.ndarray, dk: np.ndarray, tilts: np.ndarray,
                planes: dict[str, tuple[np.ndarray, float]], labels: np.ndarray, joints: tuple[int, int, int],
                rng: np.random.Generator, sigma: float = 0.0, sigma_angle: float = 0.0) -> FlushSet:
    """Poses moved onto their planes: three joints of each pose solved so that height, roll and pitch vanish.

    Args:
        rig: The rig.
        q: (n, n_joints) starting poses.
        dk: (p,) the actual robot's errors [m, rad].
        tilts: (2,) the actual contact tilts [rad].
        planes: ``{label: (unit normal (3,), d [m])}`` in the base frame.
        labels: (n,) the plane of each pose.
        joints: The three columns of ``q`` moved (Newton's method, numerical Jacobian).
        rng: The only source of randomness.
        sigma: The contact is off by ``N(0, sigma)`` of height [m] ...
        sigma_angle: ... and ``N(0, sigma_angle)`` of roll and pitch [rad].

    Returns:
        The poses that reach flush contact within 1e-12 (the others are left out).
    """
    q = np.array(q, dtype=float)
    target = np.column_stack([rng.normal(0, sigma, len(q)) if sigma else np.zeros(len(q)),
                              rng.normal(0, sigma_angle, (len(q), 2)) if sigma_angle else np.zeros((len(q), 2))])
    cols = list(joints)

    def gap(qq: np.ndarray) -> np.ndarray:
        return simulate(rig, qq, dk, tilts, planes, labels)[1] - target

    for _ in range(50):
        g = gap(q)
        if np.abs(g).max() < 1e-13:
            break
        A = np.empty((len(q), 3, 3))
        for c, j in enumerate(cols):
            h = np.zeros_like(q)
            h[:, j] = 1e-7
            A[:, :, c] = (gap(q + h) - gap(q - h)) / 2e-7
        step = np.linalg.lstsq(A.reshape(-1, 3, 3)[0], g[0], rcond=None)[0] if len(q) == 1 else \
            np.array([np.linalg.lstsq(A[i], g[i], rcond=None)[0] for i in range(len(q))])
        q[:, cols] -= np.atleast_2d(step)
    ok = np.all(np.abs(gap(q)) < 1e-12, axis=1) & np.all((q >= rig.lower - 1e-9) & (q <= rig.upper + 1e-9), axis=1)
    return FlushSet(rig.joint_names, q[ok], np.asarray(labels).astype(str)[ok])


def _contact_gap(rig: Rig, dk: np.ndarray, offset: np.ndarray, normals: np.ndarray, d: np.ndarray,
                 targets: np.ndarray):
    """The residual of :mod:`calib.measurements.kinds.ik` (4 rows, untilted contact frame): the height minus its
    target, and ``R_Cᵀ n`` minus the unit vector of the target roll and pitch; ``targets`` (n, 3) [m, rad]."""
    h, roll, pitch = targets.T
    m = np.column_stack([-np.sin(pitch), np.cos(pitch) * np.sin(roll), np.cos(pitch) * np.cos(roll)])

    def gap(q: np.ndarray, rows: np.ndarray) -> np.ndarray:
        oMl = rig.model.tool_placements(q, dk)[:, 0]
        p = oMl[:, :3, :3] @ offset + oMl[:, :3, 3]
        n = normals[rows]
        height = np.einsum("ni,ni->n", n, p) - d[rows] - h[rows]
        return np.column_stack([height, np.einsum("nji,nj->ni", oMl[:, :3, :3], n) - m[rows]])
    return gap


def _planes(rig: Rig) -> tuple[list[str], np.ndarray, np.ndarray]:
    planes = setup_or_default_planes(rig, options(rig).offset)
    labels = list(planes)
    return labels, np.array([planes[k][0] for k in labels]), np.array([planes[k][1] for k in labels])


def sample_poses(rig: Rig, n: int, rng: np.random.Generator, dk: np.ndarray | None = None) -> np.ndarray:
    """(n, n_joints) poses with the contact frame (of the actual robot ``dk``, else the nominal one; no tilt)
    flush on the setup's ``planes`` (default :func:`calib.measurements.kinds.instrument.default_planes`): on the
    plane, its z axis along the normal; round robin, by inverse kinematics from random starts.

    Raises:
        SetupError: fewer than :data:`calib.measurements.kinds.plane.MIN_POSES` poses per plane, or a plane out
            of reach.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    from calib.measurements.kinds.plane import MIN_POSES

    labels, normals, d = _planes(rig)
    if n < MIN_POSES * len(labels):
        raise SetupError(f"{n} poses give a plane fewer than {MIN_POSES}: the {len(labels)} planes need at least "
                         f"{MIN_POSES * len(labels)}.", path=rig.setup.path, key=f"{where}.planes")
    dk = np.zeros(len(rig.parameters)) if dk is None else np.asarray(dk, dtype=float)
    offset = options(rig).offset

    gap = _contact_gap(rig, dk, offset, normals, d, np.zeros((len(labels), 3)))

    q, _ = ik.reach_targets(rig, gap, len(labels), n, rng, lambda k: f"plane '{labels[k]}' (flush)",
                            f"{where}.planes")
    return q


def simulate_set(rig: Rig, q: np.ndarray, dk: np.ndarray, rng: np.random.Generator, noise: bool = True
                 ) -> tuple[FlushSet, dict]:
    """Each pose on its nearest plane (the actual robot's contact frame, tilts zero), moved off flush by
    ``N(0, sigma)`` of height and ``N(0, sigma_angle)`` of roll and pitch when ``noise``.

    Returns:
        The set, and its truth: ``tilts`` [rad] (zero), ``planes`` {label: {"normal": [..], "d": ..}} in the
        chain's base frame, ``noise``.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    opts = options(rig)
    labels, normals, d = _planes(rig)
    oMl = rig.model.tool_placements(q, dk)[:, 0]
    p = oMl[:, :3, :3] @ opts.offset + oMl[:, :3, 3]
    nearest = np.argmin(np.abs(p @ normals.T - d) + np.linalg.norm(oMl[:, None, :3, 2] - normals[None], axis=2),
                        axis=1)
    q = np.array(q, dtype=float)
    if noise:
        targets = np.column_stack([rng.normal(0, opts.sigma, len(q)), rng.normal(0, opts.sigma_angle, (len(q), 2))])
        q = ik.resolve(rig, _contact_gap(rig, dk, opts.offset, normals[nearest], d[nearest], targets), q,
                       "the noisy flush poses", f"{where}.sigma")
    data = FlushSet(rig.joint_names, q, np.array(labels)[nearest])
    truth = {"tilts": [0.0, 0.0], "planes": {k: {"normal": n.tolist(), "d": float(v)} for k, n, v in
                                              zip(labels, normals, d)},
             "noise": f"gauss:{opts.sigma:g}, angle gauss:{opts.sigma_angle:g}" if noise else "none"}
    return data, truth
