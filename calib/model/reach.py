"""The reachability check: some beam of the nominal robot lands on the screen.

:func:`check_reachable` runs when a rig is built (:func:`calib.model.rig.build_rig`)
and raises :class:`~calib.errors.SetupError` with a diagnosis when no sampled
beam is measurable.
"""

from __future__ import annotations

import logging
import numpy as np

from calib.errors import SetupError
from calib.model.screen import BEHIND, GRAZING, OK, OUTSIDE, classify, intersect

log = logging.getLogger(__name__)

REACH_SAMPLES = 512
"""Poses drawn by :func:`check_reachable` (about 4 ms for MyBot)."""


def check_reachable(rig, n_samples: int = REACH_SAMPLES, seed: int = 0) -> float:
    """Check that the screen is reachable by at least one beam of the nominal robot.

    The poses are the centre of the sampling ranges and ``n_samples`` poses
    drawn uniformly within them (seeded, so the check is repeatable). A rig
    where none of these beams is measurable (in front of the laser, within the
    incidence limit and inside the screen area) cannot produce data: that is a
    setup error. When beams land but no pose puts every beam on the screen,
    a warning is logged (pose sampling may still succeed with more draws).

    Args:
        rig: The :class:`~calib.model.rig.Rig` being built, nominal (``dk = 0``);
            this module sits below the rig, so the type is not imported.
        n_samples: Number of random poses.
        seed: Seed of the pose draw.

    Returns:
        The fraction of sampled poses whose every beam is measurable.

    Raises:
        SetupError: (key ``screen``) no sampled beam is measurable; the message
            says whether the beams point away, graze, or land beside the area.
    """
    ranges = rig.sampling_ranges
    rng = np.random.default_rng(seed)
    q = np.vstack([ranges.mean(axis=1), rng.uniform(ranges[:, 0], ranges[:, 1], (n_samples, len(ranges)))])
    p, z = rig.beams(q)
    codes = classify(p, z, rig.screen)
    if np.any(codes == OK):
        fraction = float(np.mean(np.all(codes == OK, axis=1)))
        if fraction == 0.0:
            log.warning("%s: some beams reach the screen but none of %d sampled poses puts all %d on it: measurable "
                        "poses are rare, and pose sampling stops with an error when it cannot find enough. Check the "
                        "screen size and the sampling ranges.", rig.setup.path or "setup", len(q), rig.n_lasers)
        return fraction
    raise SetupError(f"no beam of the nominal robot reaches the screen at any of {len(q)} poses sampled within the "
                     f"joint ranges: {_diagnose(codes, p, z, rig)}", path=rig.setup.path, key="screen",
                     hint="Check screen.xyz and screen.rpy (the screen's normal is its x axis, the plane is x = 0), "
                          "screen.center and screen.size, and the module's orientation.")


def _diagnose(codes: np.ndarray, p: np.ndarray, z: np.ndarray, rig) -> str:
    """One sentence on why no beam is measurable."""
    n = codes.size
    share = {name: np.count_nonzero(codes == c) / n for c, name in ((BEHIND, "behind"), (GRAZING, "grazing"),
                                                                    (OUTSIDE, "outside"))}
    text = (f"{share['behind']:.0%} of the beams point away from the screen plane, {share['grazing']:.0%} meet it "
            f"beyond the {np.rad2deg(rig.screen.max_incidence):g} deg incidence limit, {share['outside']:.0%} "
            "land outside the screen area")
    landed = codes == OUTSIDE
    if np.any(landed):
        spots = intersect(p[landed], z[landed])[1]
        lo, hi = np.percentile(spots, 5, axis=0), np.percentile(spots, 95, axis=0)
        b = rig.screen.bounds
        text += (f" (most at y in [{lo[0]:.3g}, {hi[0]:.3g}] m, z in [{lo[1]:.3g}, {hi[1]:.3g}] m, while the "
                 f"area is y in [{b[0, 0]:.3g}, {b[0, 1]:.3g}] m, z in [{b[1, 0]:.3g}, {b[1, 1]:.3g}] m)")
    distance = float(np.linalg.norm(rig.screen.root_M_screen[:3, 3]))
    if distance > 50.0:
        text += f"; the screen is {distance:g} m from the root: is screen.xyz in millimetres? It is in metres"
    return text + "."
