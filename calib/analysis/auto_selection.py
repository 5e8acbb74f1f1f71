"""``preset = "auto"``: the base parameter set of the full model, chosen on the rig's own poses.

The model layer cannot compute it (a base set needs poses and the rank rule
of :mod:`calib.analysis.identifiability`), so :func:`calib.model.rig.build_rig`
gives an ``auto`` rig the full six-per-origin model (gimbal-free ``local``
error model) and this module replaces it by its base set. Entry points that
turn files into a rig to calibrate call :func:`load_calibration_rig` (the CLI's
``run``, ``simulate``, ``analyze``, ``poses``, ``show`` and ``init``); library
users who call :func:`calib.model.rig.load_rig` call :func:`resolve_parameters`
on its result.

The choice: :data:`AUTO_POOL` measurable poses drawn with seed
:data:`AUTO_SEED` (so every command picks the same set), the rank rule with
its multiple scaled so that a kept direction would be identifiable from
:data:`AUTO_DESIGN_POSES` such poses, then the ``ordered`` rule
(:mod:`calib.analysis.base_parameters`: D-H kinds first, fixed joints inside
the chain last), or QR with column pivoting when the ordered choice is not
itself identifiable.

Example:
    >>> from calib.model.bundled import example_robot_data_dir
    >>> rig, selection = load_calibration_rig(example_robot_data_dir() / "panda_description/urdf/panda.urdf",
    ...                                       "robots/panda/panda.toml")
    >>> selection is None  # the shipped Panda setup is a custom selection
    True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.analysis.identifiability import STD_MULTIPLE, AnalysisOptions, analyze
from calib.measurements.simulation import sample_poses
from calib.model.rig import Rig, load_rig
from calib.model.setup_file import Setup

AUTO_POOL = 120
"""Measurable poses the base set is chosen on."""
AUTO_DESIGN_POSES = 30
"""A kept direction is identifiable (predicted std below the rule's multiple) from this many pool-like poses."""
AUTO_SEED = 0
"""Seed of the pool: every command that resolves ``auto`` picks the same set."""


@dataclass(frozen=True)
class BaseSelection:
    """What ``preset = "auto"`` chose, and why.

    Attributes:
        rig: The rig with the base set selected.
        n_full: Parameters of the full model it started from.
        base: The estimated parameters, in ``dk`` order.
        dropped: ``(name, partners)``: each parameter left out, with the base
            parameters it moves the spots like (empty: the data do not see it).
        n_pool: Poses of the pool.
        method: ``"ordered"`` or ``"qr"``.
        rule: The rank rule with its figures.
    """

    rig: Rig
    n_full: int
    base: tuple[str, ...]
    dropped: tuple[tuple[str, tuple[str, ...]], ...]
    n_pool: int
    method: str
    rule: str

    def lines(self, limit: int | None = None) -> list[str]:
        """What the CLI prints: the count, then one line per dropped parameter (the first ``limit``; None: all)."""
        head = (f"preset auto: {len(self.base)} of {self.n_full} parameters ({self.rig.parameters.error_model} "
                f"error model), base set on {self.n_pool} measurable poses ({self.method} rule); dropped "
                f"{len(self.dropped)}:")
        shown = self.dropped if limit is None else self.dropped[:limit]
        lines = [head] + [f"  {name}: moves the spots like {' and '.join(like)}" if like else
                          f"  {name}: the measurements do not see it" for name, like in shown]
        if len(shown) < len(self.dropped):
            lines.append(f"  ... and {len(self.dropped) - len(shown)} more (--verbose lists them all)")
        return lines

    def as_dict(self) -> dict:
        """JSON-ready: ``results.json``'s ``parameter_selection``."""
        return {"preset": "auto", "error_model": self.rig.parameters.error_model, "n_full": self.n_full,
                "n_base": len(self.base), "base": list(self.base), "pool_poses": self.n_pool,
                "design_poses": AUTO_DESIGN_POSES, "seed": AUTO_SEED, "method": self.method, "rule": self.rule,
                "dropped": [{"name": n, "moves_spots_like": list(like)} for n, like in self.dropped]}


def select_base(rig: Rig, *, pool: int = AUTO_POOL, seed: int = AUTO_SEED) -> BaseSelection:
    """The base parameter set of ``rig``'s full model on a measurable pose pool.

    Args:
        rig: Any rig; its setup's prior and noise set the rank rule.
        pool: Number of measurable poses drawn.
        seed: Seed of the draw.

    Raises:
        SetupError: too few random poses are measurable (from :func:`sample_poses`).
    """
    full = rig.with_parameters(rig.parameter_set("full", error_model=rig.parameters.error_model))
    q = sample_poses(full, pool, np.random.default_rng(seed), max_draws=max(20000, 200 * pool))
    multiple = STD_MULTIPLE * math.sqrt(AUTO_DESIGN_POSES / pool)
    for method in ("ordered", "qr"):
        options = AnalysisOptions(std_multiple=multiple, base_method=method)
        report = analyze(full, q, options=options)
        base_rig = full.with_parameters(full.parameter_set("custom", report.base,
                                                           error_model=full.parameters.error_model))
        if analyze(base_rig, q, options=options).identifiable:
            break
    rule = (f"a direction is kept when its predicted std from {AUTO_DESIGN_POSES} poses at noise "
            f"{report.noise_sigma * 1e3:.3g} mm is at most {STD_MULTIPLE:g}x its prior scale")
    dropped = tuple((name, report.partners.get(name, ())) for name in report.redundant)
    return BaseSelection(rig=base_rig, n_full=len(full.parameters), base=report.base, dropped=dropped, n_pool=pool,
                         method=method, rule=rule)


def resolve_parameters(rig: Rig) -> tuple[Rig, BaseSelection | None]:
    """The rig to calibrate: an ``auto`` rig with its base set, any other rig unchanged (and None)."""
    if rig.preset != "auto":
        return rig, None
    selection = select_base(rig)
    return selection.rig, selection


def load_calibration_rig(urdf: str | Path, setup: str | Path | Setup | None = None) -> tuple[Rig, BaseSelection | None]:
    """:func:`calib.model.rig.load_rig`, its measurement kind checked, then :func:`resolve_parameters`."""
    from calib.measurements.kinds import kind_of

    rig = load_rig(urdf, setup)
    kind_of(rig)  # an unknown kind, or a chain end that is not the kind's, is refused naming the key
    return resolve_parameters(rig)
