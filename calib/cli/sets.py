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


def setup_set_names(urdf: Path, setup: Optional[Path]) -> tuple[str, ...]:
    """The measurement sets' names of the setup (the file beside the URDF when ``setup`` is None)."""
    from calib.model.rig import default_setup_path
    from calib.model.setup_file import load_setup

    return load_setup(setup if setup is not None else default_setup_path(urdf)).set_names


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


__all__ = ["SET_ARGUMENT", "set_files", "setup_set_names"]


def simulate_sets_command(urdf: Path, setup: Optional[Path], names: tuple[str, ...], *, poses: int, seed: int,
                          errors: str, noise, out: Path, images: Optional[Path], force: bool) -> None:
    """`calib simulate` for a setup of several measurement sets: ``data.NAME.csv`` per set, one truth.

    Args:
        noise: The parsed ``--noise`` (a :class:`~calib.model.noise.NoiseModel`) or None for the setup's; a model
            other than ``none`` applies to the sets whose kind takes a noise model (laser spots).
    """
    import dataclasses

    import numpy as np

    from calib.cli.common import console
    from calib.files import check_writable
    from calib.measurements.kinds import kind_of
    from calib.measurements.sets_simulation import set_file, simulate_sets, truth_files, write_sets_simulation
    from calib.measurements.stack import build_stack
    from calib.model.rig import default_setup_path
    from calib.model.setup_file import load_setup
    from calib.model.urdf import load_robot

    if images is not None:
        raise InputError(f"--images renders one camera's view; this setup has {len(names)} measurement sets.",
                         key="--images", hint="Simulate the spots set from a setup of that set alone.")
    setup_path = setup if setup is not None else default_setup_path(urdf)
    inputs = [urdf, setup_path]
    outputs = [set_file(out, name) for name in names] + list(truth_files(out))
    for path in outputs:
        check_writable(path, force=force, inputs=inputs)
    stack = build_stack(load_robot(urdf), load_setup(setup_path))
    with_noise = noise is None or noise.kind != "none"
    if noise is not None and with_noise:
        takes = [n for n, rig in stack.rigs.items() if getattr(kind_of(rig), "NOISE_MODEL", False)]
        if not takes:
            raise InputError(f"--noise sets a camera noise model; none of the sets ({', '.join(names)}) takes one "
                             "(they add their measurement.sigma).", key="--noise",
                             hint="Give --noise 0 for noise-free data.")
        rigs = {n: dataclasses.replace(rig, setup=dataclasses.replace(rig.setup, noise=noise)) if n in takes else rig
                for n, rig in stack.rigs.items()}
        stack = dataclasses.replace(stack, rigs=rigs)
    sim = simulate_sets(stack, poses, np.random.default_rng(seed), errors=errors, noise=with_noise)
    written = write_sets_simulation(stack, sim, out, force=force, inputs=inputs, seed=seed, errors=errors)
    console.print(f"wrote {', '.join(str(p) for p in written)} ({poses} poses per set)", markup=False,
                  highlight=False, soft_wrap=True)


def analyze_sets_command(urdf: Path, setup: Optional[Path], names: tuple[str, ...], measurements: list[str] | None,
                         *, poses: Optional[int], seed: int, json_out: Optional[Path], force: bool,
                         refused: dict[str, bool]) -> None:
    """`calib analyze` for a setup of several measurement sets: each set alone and all together
    (:func:`calib.analysis.sets_analysis.analyze_sets`), on each set's file (``NAME=FILE``) or on ``poses``
    random poses per set valid for its kind (default 150)."""
    import json

    import numpy as np

    from calib.analysis.kind_analysis import sample_design_data
    from calib.analysis.sets_analysis import analyze_sets, sets_text
    from calib.cli.common import console
    from calib.files import atomic_write, check_writable
    from calib.measurements.kinds import read_data
    from calib.measurements.stack import SetsData, build_stack
    from calib.model.rig import default_setup_path
    from calib.model.setup_file import load_setup
    from calib.model.urdf import load_robot

    bad = [flag for flag, given_ in refused.items() if given_]
    if bad:
        raise InputError(f"{', '.join(bad)} {'does' if len(bad) == 1 else 'do'} not apply to a setup of several "
                         f"measurement sets ({', '.join(names)}).", key=bad[0])
    files = set_files(measurements, names, "--measurements", required=False)
    if files and poses is not None:
        raise InputError("give either --measurements NAME=FILE or --poses N, not both.", key="--poses")
    setup_path = setup if setup is not None else default_setup_path(urdf)
    inputs = [urdf, setup_path, *files.values()]
    if json_out is not None:
        check_writable(json_out, force=force, inputs=inputs)
    stack = build_stack(load_robot(urdf), load_setup(setup_path))
    rng = np.random.default_rng(seed)
    data = SetsData({name: read_data(files[name], rig) if name in files else
                     sample_design_data(rig, 150 if poses is None else poses, rng) for name, rig in stack.rigs.items()})
    cases = analyze_sets(stack, data)
    console.print(sets_text(cases, {n: len(d) for n, d in data.sets.items()}), markup=False, highlight=False,
                  soft_wrap=True)
    if json_out is not None:
        doc = {"sets": {n: {"kind": stack.rigs[n].kind, "poses": len(d), "file": str(files[n]) if n in files else None}
                        for n, d in data.sets.items()}, "seed": seed, "cases": [c.as_dict() for c in cases]}
        atomic_write(json_out, json.dumps(doc, indent=2) + "\n", force=force, inputs=inputs)
        console.print(f"wrote {json_out}", markup=False, highlight=False, soft_wrap=True)
