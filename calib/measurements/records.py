"""What every measurement set shares: one record per pose, traceable to its file line.

A set is a frozen dataclass with ``q`` (n, n_joints), the kind's own per-pose
arrays, ``source`` and ``lines``. :class:`PoseRecords` gives it its length,
default line numbers, :meth:`~PoseRecords.subset` and :meth:`~PoseRecords.appended`; each set names its
per-pose fields in ``PER_POSE``.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, TypeVar

import numpy as np

T = TypeVar("T", bound="PoseRecords")


class PoseRecords:
    """Mixin of the measurement sets (laser spots, sockets, points, poses, planes).

    Attributes:
        PER_POSE: Names of the fields whose first axis is the pose.
    """

    PER_POSE: ClassVar[tuple[str, ...]] = ("q", "lines")

    def __post_init__(self) -> None:
        if self.lines is None:  # not read from a file: line 0 for every pose
            object.__setattr__(self, "lines", np.zeros(len(self.q), dtype=int))

    def __len__(self) -> int:
        return len(self.q)

    def subset(self: T, index: np.ndarray) -> T:
        """The poses at ``index`` (an integer array or a boolean mask), in that order."""
        index = np.asarray(index)
        return dataclasses.replace(self, **{name: getattr(self, name)[index] for name in self.PER_POSE})

    def appended(self: T, other: T) -> T:
        """This set's poses followed by ``other``'s (a set of the same kind, joints and columns).

        The per-pose fields are concatenated; the others (joint and marker names, ...) must agree, except
        ``source``, which stays this set's.

        Raises:
            ValueError: ``other`` is another kind of set, or its other fields differ.
        """
        if type(other) is not type(self):
            raise ValueError(f"cannot append a {type(other).__name__} to a {type(self).__name__}")
        for f in dataclasses.fields(self):
            if f.name in self.PER_POSE or f.name == "source":
                continue
            a, b = getattr(self, f.name), getattr(other, f.name)
            if not (np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b):
                raise ValueError(f"cannot append sets whose {f.name} differ")
        return dataclasses.replace(self, **{name: np.concatenate([getattr(self, name), getattr(other, name)])
                                            for name in self.PER_POSE})
