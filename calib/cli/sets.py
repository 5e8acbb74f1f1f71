"""Several measurement sets on the command line: ``--measurements NAME=FILE`` and ``--test NAME=FILE``, once per
set, and the calibration of ``calib run`` from them (docs/fusion.md).

With one set, a bare ``--measurements FILE`` names its file (``NAME=FILE`` with the set's name works too).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Optional

from calib.errors import InputError, suggest

SET_ARGUMENT = re.compile(r"([A-Za-z][A-Za-z0-9_-]*)=(.+)\Z")
"""``NAME=FILE``: a set name (:data:`calib.model.setup_file.SET_NAME`), ``=``, a file."""


def read_setup(urdf: Path, setup: Optional[Path]):
    """The parsed setup file (:class:`calib.model.setup_file.Setup`; the file beside the URDF when ``setup`` is
    None), to give :func:`load_stack` once its set names are checked."""
    from calib.model.rig import default_setup_path
    from calib.model.setup_file import load_setup

    return load_setup(setup if setup is not None else default_setup_path(urdf))


def setup_set_names(urdf: Path, setup: Optional[Path]) -> tuple[str, ...]:
    """The measurement sets' names of the setup (the file beside the URDF when ``setup`` is None)."""
    return read_setup(urdf, setup).set_names


def set_files(values: list[str] | None, names: tuple[str, ...], flag: str, *, required: bool) -> dict[str, Path]:
    """``{set name: file}`` from the values of ``flag`` given once per set.

    Args:
        values: The flag's values, as typed.
        names: The setup's set names.
        flag: ``"--measurements"`` or ``"--test"``, for messages.
        required: Every set needs a file.

    Raises:
        InputError: naming ``flag``: a value without ``NAME=`` when there are several sets, an unknown name, a set
            given twice, a set without a file (``required``), or two files for the only set.
    """
    values = list(values or [])
    if len(names) == 1:
        return _one_set(values, names[0], flag)
    out: dict[str, Path] = {}
    for value in values:
        match = SET_ARGUMENT.match(value)
        if match is None:
            raise InputError(f"{flag} {value}: this setup has {len(names)} measurement sets ({', '.join(names)}); "
                             f"give {flag} NAME=FILE once per set.", key=flag)
        name, file = match.groups()
        if name not in names:
            raise InputError(f"{flag} {value}: '{name}' is not a measurement set of this setup.{suggest(name, names)}",
                             key=flag, hint=f"The setup's sets: {', '.join(names)}.")
        if name in out:
            raise InputError(f"{flag} gives set '{name}' twice.", key=flag)
        out[name] = Path(file)
    missing = [n for n in names if n not in out]
    if required and missing:
        raise InputError(f"{flag} gives no file for the set{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(missing)}.", key=flag, hint=f"Give {flag} NAME=FILE once per set: "
                                                                  f"{' '.join(f'{flag} {n}=FILE' for n in names)}.")
    return out


def _one_set(values: list[str], name: str, flag: str) -> dict[str, Path]:
    if len(values) > 1:
        raise InputError(f"{flag} is given {len(values)} times; this setup has one measurement set ('{name}').",
                         key=flag, hint=f"Give {flag} FILE once.")
    if not values:
        return {}
    value = values[0]
    match = SET_ARGUMENT.match(value)
    if match is not None and match.group(1) == name:
        return {name: Path(match.group(2))}
    if match is not None and not Path(value).exists():
        raise InputError(f"{flag} {value}: '{match.group(1)}' is not a measurement set of this setup, and there is "
                         f"no file '{value}'.", key=flag, hint=f"Its one set is '{name}': give {flag} FILE.")
    return {name: Path(value)}


def load_stack(urdf: Path, setup, verbose: bool = False):
    """``(stack, auto selection)``: the rigs of the setup's measurement sets. One set is a stack of one, its
    ``preset = "auto"`` resolved (:func:`calib.analysis.auto_selection.load_calibration_rig`, the choice printed;
    None for other presets); several sets are built by :func:`calib.measurements.stack.build_stack` (which refuses
    ``"auto"``).

    Args:
        setup: The setup file (the one beside the URDF when None), or the setup :func:`read_setup` has read.
    """
    from calib.cli.common import print_selection
    from calib.measurements.stack import RigStack, build_stack
    from calib.model.setup_file import Setup
    from calib.model.urdf import load_robot

    spec = setup if isinstance(setup, Setup) else read_setup(urdf, setup)
    if len(spec.set_names) > 1:
        return build_stack(load_robot(urdf), spec), None
    from calib.analysis.auto_selection import load_calibration_rig

    rig, selection = load_calibration_rig(urdf, spec)
    print_selection(selection, verbose)
    return RigStack.of(rig), selection


def sets_phrase(names: tuple[str, ...]) -> str:
    """``"3 measurement sets (a, b, c)"``, for messages."""
    return f"{len(names)} measurement sets ({', '.join(names)})"


__all__ = ["SET_ARGUMENT", "load_stack", "read_setup", "set_files", "sets_phrase", "setup_set_names"]
