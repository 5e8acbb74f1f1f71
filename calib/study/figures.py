"""The figures of the simulated study (the paper's Tables II-IV) as typed records.

One trial fills every number with a plain value: distances in mm, times in s,
errors in m or rad. :func:`aggregate` combines several trials into records of
the same types whose numbers are :class:`Spread` (mean, standard deviation,
count), whose yes/no figures are :class:`Share` and whose stop reasons are the
sorted tuple of distinct reasons. Nothing here formats or writes anything: the
report layer does.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Generic, Mapping, Sequence, TypeVar, Union

import numpy as np

from calib.analysis.accuracy import DistanceStats


@dataclass(frozen=True)
class Spread:
    """A number aggregated over trials.

    Attributes:
        mean: Mean over the trials, in the figure's unit.
        std: Standard deviation over the trials (ddof = 0), same unit.
        n: Number of trials.
    """

    mean: float
    std: float
    n: int


@dataclass(frozen=True)
class Share:
    """A yes/no figure aggregated over trials.

    Attributes:
        fraction_true: Fraction of the trials where it held, in [0, 1].
    """

    fraction_true: float


Number = Union[float, int, Spread]
"""A figure: a plain number in one trial, a :class:`Spread` over several."""
Flag = Union[bool, Share]
"""A yes/no figure: a bool in one trial, a :class:`Share` over several."""
Reasons = Union[str, tuple[str, ...]]
"""A stop reason in one trial; the sorted distinct reasons over several."""


@dataclass(frozen=True)
class BeamStats:
    """Distances of one beam over a set of poses [mm] (NaN when the set is empty).

    Attributes:
        mean: Mean distance [mm].
        std: Standard deviation of the distance [mm] (ddof = 0).
        max: Largest distance [mm].
    """

    mean: Number
    std: Number
    max: Number

    @property
    def empty(self) -> bool:
        """True when the set had no poses (the mean is NaN)."""
        m = self.mean.mean if isinstance(self.mean, Spread) else self.mean
        return isinstance(m, float) and math.isnan(m)


def beam_stats_mm(stats: DistanceStats) -> dict[str, BeamStats]:
    """``{laser: BeamStats}`` in mm from distance statistics in m."""
    return {l: BeamStats(**v) for l, v in stats.as_dict(1e-3).items()}


V = TypeVar("V")


@dataclass(frozen=True)
class PerSet(Generic[V]):
    """A per-beam figure on the calibration and testing sets of a case.

    Attributes:
        calibration: ``{laser: figure}`` on the calibration poses.
        testing: ``{laser: figure}`` on the held-out poses (NaN when there are none).
    """

    calibration: Mapping[str, V]
    testing: Mapping[str, V]

    def of(self, name: str) -> Mapping[str, V]:
        """The set called ``name`` (``"calibration"`` or ``"testing"``)."""
        return getattr(self, name)


SetDistances = PerSet[BeamStats]
"""Per-beam distance statistics on both sets [mm]."""
SetMeans = PerSet[Number]
"""A per-beam mean distance on both sets [mm]."""


@dataclass(frozen=True)
class NoiseFreeFit:
    """One estimator on noise-free spots (Table III).

    Attributes:
        iterations: Iterations (Jacobian evaluations for LM).
        time_s: Wall time [s].
        converged: The estimator's stopping rule was met.
        stop_reason: Which rule stopped it.
        max_abs_error: ``max |dk - dk_true|`` over the parameters [m or rad].
    """

    iterations: Number
    time_s: Number
    converged: Flag
    stop_reason: Reasons
    max_abs_error: Number


@dataclass(frozen=True)
class NoisyFit:
    """One estimator on noisy spots (Table IV).

    Attributes:
        after: Distances between the calibrated model's spots and the noise-free true spots [mm].
        iterations: Iterations (Jacobian evaluations for LM).
        time_s: Wall time [s].
        converged: The estimator's stopping rule was met.
        stop_reason: Which rule stopped it.
    """

    after: SetDistances
    iterations: Number
    time_s: Number
    converged: Flag
    stop_reason: Reasons


@dataclass(frozen=True)
class StudyCase:
    """Every figure of one case (a calibration-set size).

    Attributes:
        n_calibration: Calibration poses; the testing set is the rest of the trial's poses.
        before: Table II: nominal-model spots against the true spots [mm].
        noise_free: Table III: ``{method: NoiseFreeFit}``.
        noisy: Table IV: ``{method: NoisyFit}``.
        predicted: Table IV: the Cramér-Rao predicted mean distance of the ``lm`` estimate [mm].
    """

    n_calibration: int = field(metadata={"key": True})
    before: SetDistances
    noise_free: Mapping[str, NoiseFreeFit]
    noisy: Mapping[str, NoisyFit]
    predicted: SetMeans


@dataclass(frozen=True)
class StudyFigures:
    """Tables II-IV of one trial, or aggregated over trials.

    Attributes:
        cases: One :class:`StudyCase` per calibration-set size, in increasing order.
    """

    cases: tuple[StudyCase, ...]

    def case(self, n_calibration: int) -> StudyCase:
        """The case with ``n_calibration`` calibration poses.

        Raises:
            KeyError: no such case.
        """
        for c in self.cases:
            if c.n_calibration == n_calibration:
                return c
        raise KeyError(f"no case with {n_calibration} calibration poses; cases: "
                       f"{', '.join(str(c.n_calibration) for c in self.cases)}")


T = TypeVar("T")


def aggregate(values: Sequence[T]) -> T:
    """Combine the same record of several trials, keeping its type and nesting.

    Numbers become :class:`Spread`, bools :class:`Share`, strings the sorted
    tuple of distinct values; mappings are combined key by key and dataclasses
    field by field. Fields marked ``metadata={"key": True}`` (a case's size)
    must agree across trials and are kept as they are.

    Raises:
        ValueError: ``values`` is empty, or key fields disagree.
    """
    if not values:
        raise ValueError("nothing to aggregate")
    first = values[0]
    if dataclasses.is_dataclass(first):
        kwargs = {}
        for f in dataclasses.fields(first):
            column = [getattr(v, f.name) for v in values]
            if f.metadata.get("key"):
                if any(c != column[0] for c in column):
                    raise ValueError(f"trials disagree on {f.name}: {column}")
                kwargs[f.name] = column[0]
            else:
                kwargs[f.name] = aggregate(column)
        return type(first)(**kwargs)
    if isinstance(first, tuple):
        return tuple(aggregate([v[i] for v in values]) for i in range(len(first)))  # type: ignore[return-value]
    if isinstance(first, Mapping):
        return {k: aggregate([v[k] for v in values]) for k in first}  # type: ignore[return-value]
    if isinstance(first, (bool, np.bool_)):
        return Share(float(np.mean([bool(v) for v in values])))  # type: ignore[return-value]
    if isinstance(first, (int, float, np.integer, np.floating)):
        arr = np.array(values, dtype=float)
        return Spread(float(np.mean(arr)), float(np.std(arr)), len(arr))  # type: ignore[return-value]
    return tuple(sorted(set(map(str, values))))  # type: ignore[return-value]
