"""Laser spots' candidate pool for ``calib poses`` (the spots kind's ``candidate_poses``): poses the camera can see,
robustly.

A pose is a candidate when every beam of the nominal robot is measurable
(in front, within the incidence limit, inside the screen bounds), with
optional margins, and, by default, still is when the spots and incidences
move by two first-order standard deviations of the prior's errors. Optimal
designs favour the screen's edges and steep incidences; those are the poses
the actual robot, off by its unknown errors, loses first.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from calib.errors import InputError, SetupError
from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.prior import Prior
from calib.model.rig import Rig
from calib.measurements.screen import OK, classify, intersect, jac2


@dataclass(frozen=True)
class PoolOptions:
    """How the candidate pool is drawn.

    Attributes:
        size: Number of candidate poses.
        limit_margin: Extra distance from both ends of every joint's sampling
            range [rad or m], on top of the setup's ``min_limit_margin``.
        screen_margin: Every nominal spot at least this far inside the screen
            bounds [m], so that the actual robot's spot, off by the unknown
            errors, still lands on the screen.
        incidence_margin_deg: Every beam at least this far below the setup's
            incidence limit [deg].
        robust_sigmas: Keep poses whose beams stay measurable when the spots
            and incidences move by this many first-order standard deviations
            of the prior's errors (0 = the nominal robot only).
        max_draws: Give up after this many random draws; None = ``max(20000, 200 size)``.
    """

    size: int = 2000
    limit_margin: float = 0.0
    screen_margin: float = 0.0
    incidence_margin_deg: float = 0.0
    robust_sigmas: float = 2.0
    max_draws: int | None = None


def candidate_pool(rig: Rig, rng: np.random.Generator, options: PoolOptions = PoolOptions(), *,
                   prior: Prior | None = None) -> np.ndarray:
    """Draw ``options.size`` poses, uniform within the margins, that stay measurable under the prior.

    A pose is kept when every nominal beam is measurable with the margins and,
    when ``options.robust_sigmas`` k > 0, still is after the spot moves by k
    prior standard deviations along y and z and the beam's ``|z_x|`` (the
    cosine of its incidence) drops by k standard deviations (both to first
    order, per beam). The actual robot differs from the nominal one by errors
    of the prior's size: without this margin, the poses an optimal design
    likes best, near the screen's edges and the incidence limit, are the
    ones the actual robot loses.

    Args:
        rig: The rig.
        rng: The only source of randomness.
        options: Size and margins.
        prior: The errors' prior; None = the setup's (``Prior.from_spec``).

    Returns:
        (size, n_joints) poses [rad or m], in the order drawn.

    Raises:
        SetupError: too few draws are measurable: the margins are too large
            for this screen and these ranges.
    """
    ranges = rig.sampling_ranges + np.array([options.limit_margin, -options.limit_margin])
    if np.any(ranges[:, 0] >= ranges[:, 1]):
        raise InputError(f"limit_margin {options.limit_margin:g} leaves no room in some joint's range.",
                         key="limit_margin")
    screen = laser_screen(rig).screen
    screen = dataclasses.replace(screen, size=np.asarray(screen.size) - 2 * options.screen_margin,
                                 max_incidence=screen.max_incidence - np.deg2rad(options.incidence_margin_deg))
    if np.any(screen.size <= 0) or screen.max_incidence <= 0:
        raise InputError("the screen or incidence margin leaves no measurable area.", key="screen_margin")
    prior_sigma = (Prior.from_spec(rig) if prior is None else prior).sigma
    max_draws = max(20000, 200 * options.size) if options.max_draws is None else options.max_draws
    kept, count, drawn = [], 0, 0
    while count < options.size and drawn < max_draws:
        q = rng.uniform(ranges[:, 0], ranges[:, 1], size=(4096, len(ranges)))
        drawn += len(q)
        ok = _robustly_measurable(rig, q, screen, prior_sigma, options.robust_sigmas)
        kept.append(q[ok])
        count += int(ok.sum())
    if count < options.size:
        raise SetupError(f"only {count} of {drawn} random poses are measurable with the margins; {options.size} "
                         "were asked for.", path=rig.setup.path, key="screen",
                         hint="Reduce the margins, robust_sigmas or the pool size, or check the screen placement.")
    return np.concatenate(kept)[: options.size]


def _robustly_measurable(rig: Rig, q: np.ndarray, screen, prior_sigma: np.ndarray, k: float) -> np.ndarray:
    """(n,) every beam measurable on ``screen`` with a margin of ``k`` first-order prior standard deviations."""
    p, z, jac1 = laser_screen(rig).beams_and_jac1(q)  # screen frame, nominal robot
    ok = np.all(classify(p, z, screen) == OK, axis=1)
    if k <= 0:
        return ok
    spots = intersect(p, z)[1]  # (n, L, 2)
    J = np.einsum("nlij,nljk->nlik", jac2(p, z), jac1)  # (n, L, 2, p), as LaserScreen.spots_and_jacobian
    sd_spot = np.sqrt(np.einsum("nlik,k->nli", J**2, prior_sigma**2))
    lo, hi = screen.bounds[:, 0], screen.bounds[:, 1]
    inside = np.all((spots - k * sd_spot >= lo) & (spots + k * sd_spot <= hi), axis=(1, 2))
    # d z = w x z, so d z_x = z_z w_y - z_y w_z
    w = jac1[:, :, 3:]  # (n, L, 3, p)
    dzx = z[..., 2, None] * w[:, :, 1] - z[..., 1, None] * w[:, :, 2]
    sd_zx = np.sqrt(np.einsum("nlk,k->nl", dzx**2, prior_sigma**2))
    steep = np.all(np.abs(z[..., 0]) - k * sd_zx >= np.cos(screen.max_incidence), axis=1)
    return ok & inside & steep


def without_poses(pool: np.ndarray, q: np.ndarray, atol: float = 1e-9) -> np.ndarray:
    """The rows of ``pool`` that are not (within ``atol`` per joint) rows of ``q``: drop lost or used poses."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.size == 0:
        return pool
    same = np.all(np.abs(pool[:, None, :] - q[None, :, :]) <= atol, axis=-1).any(axis=1)
    return pool[~same]
