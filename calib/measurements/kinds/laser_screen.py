"""The laser spots' instrument: a laser module's beams and the screen they land on (eqs. 5, 8-9, 12-13).

A :class:`LaserScreen` pairs a rig (the robot and its errors; its tool frames are the lasers) with the screen
of the setup. It computes, in the screen frame {0}, the beams, the spots, their measurability and the
Jacobian of eq. (13); the beam-plane maths is :mod:`calib.measurements.screen`.
:func:`laser_screen` is the one way to get it from a rig: it checks, once per rig, that some beam of the
nominal robot reaches the screen (:func:`check_reachable`), and raises a :class:`~calib.errors.SetupError`
with a diagnosis when none does.
"""

from __future__ import annotations

import logging
import weakref
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from calib.errors import NotMeasurable, SetupError
from calib.measurements.screen import BEHIND, GRAZING, OK, OUTSIDE, REASONS, Screen, classify, intersect, jac2
from calib.model.chain import KinematicModel, frame_jacobians, skew
from calib.model.rig import Rig
from calib.model.transforms import inverse, xyz_rpy_matrix

log = logging.getLogger(__name__)

REACH_SAMPLES = 512
"""Poses drawn by :func:`check_reachable` (about 4 ms for MyBot)."""

_MODELS: "weakref.WeakKeyDictionary[Rig, dict]" = weakref.WeakKeyDictionary()
"""Per rig: its chain in each screen frame used (keyed by the placement's bytes), and ``"reach"`` once checked.
The values never refer to the rig, so a rig and its cache go together."""


@dataclass(frozen=True, eq=False)
class LaserScreen:
    """A rig's laser module and the screen: beams, spots and their Jacobian, all in the screen frame {0}.

    Attributes:
        rig: The robot and its errors; its tool frames are the lasers (``(name, module_M_laser)`` each), and
            its parameter selection is the layout of every ``dk``.
        screen: The screen and its measurable area.
    """

    rig: Rig
    screen: Screen

    @property
    def lasers(self) -> tuple[tuple[str, np.ndarray], ...]:
        """``(name, module_M_laser)`` per laser, (4, 4) each: the rig's tool frames."""
        return self.rig.tool_frames

    @property
    def laser_names(self) -> tuple[str, ...]:
        """The lasers' names: the spot columns of a measurement file, in order."""
        return self.rig.frame_names

    @property
    def n_lasers(self) -> int:
        return len(self.rig.tool_frames)

    @property
    def screen_M_root(self) -> np.ndarray:
        """(4, 4) the URDF root in the screen frame {0}."""
        return inverse(self.screen.root_M_screen)

    @property
    def model(self) -> KinematicModel:
        """The rig's error-augmented chain with its universe in the screen frame (built once per rig and screen)."""
        cache = _MODELS.setdefault(self.rig, {})
        key = np.asarray(self.screen.root_M_screen, dtype=float).tobytes()
        if key not in cache:
            cache[key] = self.rig.model_in(self.screen_M_root)
        return cache[key]

    def beams(self, q: np.ndarray, dk: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Laser origins (n, L, 3) [m] and unit beam directions (n, L, 3) in the screen frame (eq. 5).

        Args:
            q: (n, n_joints) joint values [rad or m].
            dk: (p,) errors of the rig's selected parameters [m, rad]; None = nominal.
        """
        M = self.model.tool_placements(self.rig.as_q(q), self.rig.as_dk(dk))  # (n, L, 4, 4) screen_M_laser
        return M[..., :3, 3], M[..., :3, 2]  # a beam is its laser's z axis

    def spots(self, q: np.ndarray, dk: np.ndarray | None = None, *, check: bool = True) -> np.ndarray:
        """Spots of every beam (eqs. 5, 8-9).

        Args:
            q: (n, n_joints) joint values [rad or m].
            dk: (p,) errors of the selected parameters [m, rad]; None = nominal.
            check: Raise :class:`~calib.errors.NotMeasurable` for a beam that is not measurable.

        Returns:
            (n, L, 2) spots (y, z) in the screen frame [m]; always finite.
        """
        p, z = self.beams(q, dk)
        if check:
            self._raise_unmeasurable(classify(p, z, self.screen))
        return intersect(p, z)[1]

    def measurability(self, q: np.ndarray, dk: np.ndarray | None = None) -> np.ndarray:
        """(n, L) int8 codes of :mod:`calib.measurements.screen` (0 = measurable)."""
        p, z = self.beams(q, dk)
        return classify(p, z, self.screen)

    def measurable(self, q: np.ndarray, dk: np.ndarray | None = None) -> np.ndarray:
        """(n,) True where every beam of the pose is measurable."""
        return np.all(self.measurability(q, dk) == OK, axis=1)

    def spots_and_jacobian(self, q: np.ndarray, dk: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Spots and the per-pose Jacobian J of eq. (13), ``Jac2 · Jac1`` per laser.

        Args:
            q: (n, n_joints) joint values [rad or m].
            dk: (p,) errors of the selected parameters [m, rad]; None = nominal.

        Returns:
            spots: (n, L, 2) [m].
            J: (n, 2L, p) d(spots)/d(dk); rows ``l1_y, l1_z, l2_y, ...``.
        """
        p, z, J_joint = self._beams_and_joint_jacobian(q, dk)
        spots = intersect(p, z)[1]
        # eq. (13), Jac2 · Jac1 with Jac1 = [v_O + w x p; w], reassociated so that Jac1 (n, L, 6, p) is
        # never built: Jac2 · Jac1 = [A_v, A_w - A_v skew(p)] · [v_O; w], one (2L x 6)(6 x p) product per pose
        A = jac2(p, z)  # (n, L, 2, 6) = [A_v, A_w]
        A[..., 3:] -= A[..., :3] @ skew(p)
        n, L = p.shape[:2]
        return spots, A.reshape(n, 2 * L, 6) @ J_joint

    def beams_and_jac1(self, q: np.ndarray, dk: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Like :meth:`beams`, plus Jac1 of eq. (7) for every laser.

        The frame Jacobian of laser l in ``pin.LOCAL_WORLD_ALIGNED`` is ``v_l = v_O + w x p_l`` from the joint
        Jacobian (:func:`calib.model.chain.frame_jacobians`): what ``pin.getFrameJacobian`` computes (the tests
        check it), for all poses at once.

        Returns:
            p: (n, L, 3) laser origins [m].
            z: (n, L, 3) unit beam directions.
            jac1: (n, L, 6, p) d(v, w)/d(dk) of each laser frame, ``v`` the origin's velocity and ``w`` the
                angular velocity, both in the screen frame.
        """
        p, z, J = self._beams_and_joint_jacobian(q, dk)
        return p, z, frame_jacobians(p, J)

    def _beams_and_joint_jacobian(self, q: np.ndarray, dk: np.ndarray | None
                                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Laser origins and directions (n, L, 3), and the lasers' common (n, 6, p) joint Jacobian in the screen
        frame (:meth:`calib.model.chain.KinematicModel.last_placements_and_joint_jacobian`)."""
        M, J = self.model.tool_placements_and_joint_jacobian(self.rig.as_q(q), self.rig.as_dk(dk))
        return M[..., :3, 3], M[..., :3, 2], J

    def pinocchio_model(self, dk: np.ndarray | None = None) -> pin.Model:
        """The plain ``pin.Model`` of the actual robot, universe = the screen frame {0}."""
        return self.rig.perturbed_model(dk, self.screen_M_root).model

    def _raise_unmeasurable(self, codes: np.ndarray) -> None:
        bad = np.argwhere(codes != OK)
        if bad.size:
            i, j = bad[0]
            raise NotMeasurable(int(i), self.laser_names[j], REASONS[int(codes[i, j])])


def screen_of(rig: Rig) -> Screen:
    """The screen of the rig's setup (``[screen]``).

    Raises:
        SetupError: the setup has no screen (its measurement kind is not laser spots).
    """
    sc = rig.setup.screen
    if sc is None:
        raise SetupError(f"this needs a laser module and a screen; the setup's measurement kind is \"{rig.kind}\".",
                         path=rig.setup.path, key="screen", hint="Laser spots need [module] and [screen], see "
                                                                 "docs/setup.md.")
    return Screen(root_M_screen=xyz_rpy_matrix(sc.xyz, sc.rpy), center=sc.center, size=sc.size,
                  max_incidence=np.deg2rad(sc.max_incidence_deg))


def laser_screen(rig: Rig) -> LaserScreen:
    """The laser module and screen of a rig of laser spots, checked once per rig to be reachable.

    Raises:
        SetupError: the setup has no screen, or no beam of the nominal robot reaches it (:func:`check_reachable`).
    """
    instrument = LaserScreen(rig, screen_of(rig))
    cache = _MODELS.setdefault(rig, {})
    if "reach" not in cache:
        cache["reach"] = check_reachable(instrument)
    return instrument


def check_reachable(instrument: LaserScreen, n_samples: int = REACH_SAMPLES, seed: int = 0) -> float:
    """Check that the screen is reachable by at least one beam of the nominal robot.

    The poses are the centre of the sampling ranges and ``n_samples`` poses
    drawn uniformly within them (seeded, so the check is repeatable). A rig
    where none of these beams is measurable (in front of the laser, within the
    incidence limit and inside the screen area) cannot produce data: that is a
    setup error. When beams land but no pose puts every beam on the screen,
    a warning is logged (pose sampling may still succeed with more draws).

    Args:
        instrument: The laser module and screen, on the nominal robot (``dk = 0``).
        n_samples: Number of random poses.
        seed: Seed of the pose draw.

    Returns:
        The fraction of sampled poses whose every beam is measurable.

    Raises:
        SetupError: (key ``screen``) no sampled beam is measurable; the message
            says whether the beams point away, graze, or land beside the area.
    """
    rig = instrument.rig
    ranges = rig.sampling_ranges
    rng = np.random.default_rng(seed)
    q = np.vstack([ranges.mean(axis=1), rng.uniform(ranges[:, 0], ranges[:, 1], (n_samples, len(ranges)))])
    p, z = instrument.beams(q)
    codes = classify(p, z, instrument.screen)
    if np.any(codes == OK):
        fraction = float(np.mean(np.all(codes == OK, axis=1)))
        if fraction == 0.0:
            log.warning("%s: some beams reach the screen but none of %d sampled poses puts all %d on it: measurable "
                        "poses are rare, and pose sampling stops with an error when it cannot find enough. Check the "
                        "screen size and the sampling ranges.", rig.setup.path or "setup", len(q), instrument.n_lasers)
        return fraction
    raise SetupError(f"no beam of the nominal robot reaches the screen at any of {len(q)} poses sampled within the "
                     f"joint ranges: {_diagnose(codes, p, z, instrument.screen)}", path=rig.setup.path, key="screen",
                     hint="Check screen.xyz and screen.rpy (the screen's normal is its x axis, the plane is x = 0), "
                          "screen.center and screen.size, and the module's orientation.")


def _diagnose(codes: np.ndarray, p: np.ndarray, z: np.ndarray, screen: Screen) -> str:
    """One sentence on why no beam is measurable."""
    n = codes.size
    share = {name: np.count_nonzero(codes == c) / n for c, name in ((BEHIND, "behind"), (GRAZING, "grazing"),
                                                                    (OUTSIDE, "outside"))}
    text = (f"{share['behind']:.0%} of the beams point away from the screen plane, {share['grazing']:.0%} meet it "
            f"beyond the {np.rad2deg(screen.max_incidence):g} deg incidence limit, {share['outside']:.0%} "
            "land outside the screen area")
    landed = codes == OUTSIDE
    if np.any(landed):
        spots = intersect(p[landed], z[landed])[1]
        lo, hi = np.percentile(spots, 5, axis=0), np.percentile(spots, 95, axis=0)
        b = screen.bounds
        text += (f" (most at y in [{lo[0]:.3g}, {hi[0]:.3g}] m, z in [{lo[1]:.3g}, {hi[1]:.3g}] m, while the "
                 f"area is y in [{b[0, 0]:.3g}, {b[0, 1]:.3g}] m, z in [{b[1, 0]:.3g}, {b[1, 1]:.3g}] m)")
    distance = float(np.linalg.norm(screen.root_M_screen[:3, 3]))
    if distance > 50.0:
        text += f"; the screen is {distance:g} m from the root: is screen.xyz in millimetres? It is in metres"
    return text + "."
