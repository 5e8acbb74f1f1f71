"""The toolkit's exceptions.

Every error a user can cause derives from :class:`InputError`; the CLI turns it
into a one-paragraph message and exit code 2. Each class carries the data that
caused it, so that callers can react programmatically.
"""

from __future__ import annotations

import shlex
from difflib import get_close_matches
from pathlib import Path
from typing import Iterable, Sequence


class CalibError(Exception):
    """Base class of every exception raised on purpose by `calib`."""


class InputError(CalibError):
    """Bad user input: a file, a key or a value the toolkit cannot use.

    Args:
        message: What is wrong, in one sentence.
        path: The offending file, when there is one.
        line: 1-based line number in ``path``.
        column: 1-based column (or the column's name in a CSV file).
        key: The offending TOML key or option name, dotted.
        hint: How to fix it.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        column: int | str | None = None,
        key: str | None = None,
        hint: str | None = None,
    ) -> None:
        self.message = message
        self.path = Path(path) if path is not None else None
        self.line = line
        self.column = column
        self.key = key
        self.hint = hint
        super().__init__(self.format())

    @property
    def where(self) -> str:
        """``file:line:column`` or ``file [key]``, as far as known."""
        parts = []
        if self.path is not None:
            loc = str(self.path)
            if self.line is not None:
                loc += f":{self.line}"
                if isinstance(self.column, int):
                    loc += f":{self.column}"
            parts.append(loc)
        if isinstance(self.column, str):
            parts.append(f"column '{self.column}'")
        if self.key is not None:
            parts.append(f"key '{self.key}'")
        return ", ".join(parts)

    def format(self) -> str:
        """The one-paragraph message shown to users."""
        text = f"{self.where}: {self.message}" if self.where else self.message
        if self.hint:
            text += f" {self.hint}"
        return text


class UrdfError(InputError):
    """A URDF file that cannot be read or used."""


class SetupError(InputError):
    """A setup (TOML) file with an unknown key, a wrong type or an impossible rig."""


class MeasurementFileError(InputError):
    """A measurement CSV file that cannot be read."""


class FrameNotFound(InputError):
    """A frame (URDF link or joint) named in the setup or on the command line does not exist.

    The message suggests at most :data:`SHOWN_FRAMES` of the closest links
    (joints only when the URDF has no close link) and says how to list them all.

    Attributes:
        name: The name that was asked for.
        frames: The frames that do exist.
        links: The links among them (None: every frame is a candidate).
        urdf: The URDF file, for the command that lists its links.
    """

    def __init__(self, name: str, frames: Sequence[str], links: Sequence[str] | None = None, *,
                 urdf: str | Path | None = None, **kwargs) -> None:
        self.name = name
        self.frames = tuple(frames)
        self.links = tuple(links) if links is not None else None
        candidates = self.links if self.links is not None else self.frames
        near = closest(name, candidates, n=SHOWN_FRAMES, cutoff=0.4)
        hint = f"Did you mean '{near[0]}'? " if near else ""
        if len(near) > 1:
            hint += f"Close {'links' if self.links is not None else 'frames'}: {', '.join(near)}. "
        if len(self.frames) <= SHOWN_FRAMES:
            hint += f"Frames that exist: {', '.join(self.frames)}."
        else:
            hint += (f"The URDF has {len(candidates)} {'links' if self.links is not None else 'frames'}; list them "
                     f"with: grep -o '<link name=\"[^\"]*\"' {shlex.quote(str(urdf or 'FILE.urdf'))}")
        super().__init__(f"no frame named '{name}' in the URDF.", hint=hint.strip(), **kwargs)


SHOWN_FRAMES = 5
"""Closest frames an unknown frame's message suggests."""


class NotMeasurable(CalibError):
    """A beam that does not give a usable spot on the screen.

    Attributes:
        pose: Index of the pose in the set.
        beam: Name of the laser.
        reason: ``"behind"`` (k <= 0), ``"grazing"`` (incidence above the limit)
            or ``"outside"`` (spot outside the screen bounds).
    """

    def __init__(self, pose: int, beam: str, reason: str) -> None:
        self.pose = pose
        self.beam = beam
        self.reason = reason
        text = {
            "behind": "meets the screen plane behind the laser (k <= 0)",
            "grazing": "meets the screen beyond the incidence limit",
            "outside": "hits the screen plane outside the screen bounds",
        }.get(reason, reason)
        super().__init__(f"pose {pose}: beam '{beam}' {text}.")


class IdentifiabilityError(InputError):
    """The data cannot determine the selected parameters.

    Attributes:
        unidentifiable: Names of the parameters (or dominant members of
            null-space combinations) that the data cannot determine.
        min_poses: The smallest number of poses that could determine them.
    """

    def __init__(self, message: str, unidentifiable: Iterable[str] = (), min_poses: int | None = None, **kw) -> None:
        self.unidentifiable = tuple(unidentifiable)
        self.min_poses = min_poses
        super().__init__(message, **kw)


LOOK_ALIKE = str.maketrans({"o": "0", "l": "1", "i": "1"})
"""Characters a name typed from print confuses, once lower-cased: the letters o, l, i for the digits 0 and 1."""


def closest(name: str, known: Iterable[str], n: int = 1, cutoff: float = 0.6) -> list[str]:
    """The (at most ``n``) names of ``known`` closest to ``name``, best first.

    A name equal to ``name`` but for letter case comes first (``m1_X`` is
    ``m1_x``, not ``m1_z``), then one equal to it but for look-alike characters
    (:data:`LOOK_ALIKE`: ``left_eO`` is ``left_e0``, not ``left_e1``); the rest are ranked by
    :func:`difflib.get_close_matches` on lower-cased names, ties in the order of ``known``, those scoring
    below ``cutoff`` left out.
    """
    known = list(dict.fromkeys(known))
    lower: dict[str, list[str]] = {}
    for k in known:
        lower.setdefault(k.lower(), []).append(k)
    out = list(lower.get(name.lower(), []))
    folded = name.lower().translate(LOOK_ALIKE)
    out += [k for k in known if k not in out and k.lower().translate(LOOK_ALIKE) == folded]
    for match in get_close_matches(name.lower(), list(lower), n=n + len(out), cutoff=cutoff):
        out += [k for k in lower[match] if k not in out]
    return out[:n]


def suggest(name: str, known: Iterable[str]) -> str:
    """A ' Did you mean X?' suffix for an unknown ``name``, or an empty string."""
    close = closest(name, known)
    return f" Did you mean '{close[0]}'?" if close else ""
