"""The measurement kinds and their registry.

Each kind is one module with the same small interface:

* ``NAME``: the ``[measurement] kind`` that selects it, the module's own name (:data:`KINDS` finds it by that name);
* ``DATA``: its data-set class (``q`` (n, n_joints), ``source``, ``lines``, ``subset``);
* ``read(path, rig)``: its file reader, raising errors that name file, line and column;
* ``observe(rig, data)``: an :class:`~calib.measurements.kinds.base.Observation`,
  the residual and analytic Jacobian over ``[dk; nuisance]``;
* optionally ``check_held_out(data, test)``: refuse a held-out set that the calibration of
  ``data`` cannot evaluate, before any fit.
* optionally ``held_out_indices(data, fraction, rng)``: which poses ``--test-fraction`` holds out (default:
  poses at random; sockets: whole placements).
* ``LAYOUT``: a :class:`~calib.measurements.kinds.base.FileLayout`, the columns of its file besides the joints
  (:func:`read_data` names the kind a file of another kind looks like);
* ``MEASURED``: what the kind measures, for messages (``"the ball positions"``);
* ``_KEYS``: the kind's own ``[measurement]`` keys (its chain end's included; :func:`kind_of` refuses any other,
  suggesting the closest);
* ``CHAIN_END``: the ``[measurement]`` key that names the link the chain ends at (``"point_link"``), or None
  for a kind measured with the laser module (its chain ends at ``[module]``; :func:`kind_of` checks it);
* ``sample_poses(rig, n, rng, dk=None)``: (n, n_joints) poses valid for the kind on the actual robot ``dk`` (the
  nominal one when None): measurable spots, a ball in a planned socket, a point on a plane (inverse kinematics,
  :mod:`calib.measurements.kinds.ik`), ...;
* ``simulate_set(rig, q, dk, rng, noise=True)``: ``(data, truth)``, the kind's data at ``q`` and its instrument's
  truth as JSON-able values (setup keys and defaults: :mod:`calib.measurements.kinds.instrument`), used by
  ``calib simulate``, ``calib analyze`` and ``calib poses`` (:mod:`calib.measurements.simulated`);
* optionally ``NOISE_MODEL = True``: the kind's noise is the setup's ``[noise]`` (``calib simulate --noise``).
* optionally, for ``calib poses``: ``POOL_SIZE``, the candidates it draws by default (else :data:`DEFAULT_POOL`);
  ``POOL_OPTIONS``, ``{name: default}`` of the options that shape its pool (``calib poses --NAME``, ``_`` spelt
  ``-``), with ``candidate_poses(rig, n, rng, **options)`` drawing it (else ``sample_poses`` on the nominal robot);
  ``read_planned(path, rig)``, the data set of a file of planned or measured poses (else :func:`read_data`) and
  ``planned_csv(data, comments)``, the text of a file of planned poses (else ``data.to_csv``): see
  :func:`candidate_poses`.
* ``view(models, data, options, fitted, simulated_seed)``: what the 3-D view draws of ``data``
  (:class:`~calib.measurements.kinds.marks.View`: marks as plain data, the terminal summary, the framing);
  ``fitted()`` gives the drawn model's nuisance geometry (:func:`view` below).

Adding a kind is one module here and its name in :data:`KINDS`, which imports it when the kind is first asked for.
"""

from __future__ import annotations

import csv
import importlib
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from calib.errors import InputError, MeasurementFileError, SetupError, suggest
from calib.measurements.kinds.base import FileLayout, Nuisance, Observation, check_table_keys
from calib.measurements.kinds.elastic import with_elasticity
from calib.model.rig import Rig
from calib.model.setup_file import MeasurementSpec

if TYPE_CHECKING:  # the 3-D view's types: its module is imported by the kinds' views, when something is drawn
    from calib.measurements.kinds.geometry import KindGeometry
    from calib.measurements.kinds.marks import Model, SceneOptions, View


class Registry(Mapping[str, ModuleType]):
    """Kind name -> module, each module imported when it is first asked for by name.

    A kind's module is the module of this package that bears its name (``NAME``). A command on one kind imports
    that kind alone (``calib analyze`` on laser spots imports no other); iterating over the modules
    (:meth:`values`, :meth:`items`) imports them all; iterating over the names imports none.
    """

    def __init__(self, *names: str) -> None:
        self._names = names

    def __getitem__(self, name: str) -> ModuleType:
        if name not in self._names:
            raise KeyError(name)
        return importlib.import_module(f"{__name__}.{name}")

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: object) -> bool:
        return name in self._names

    def imported(self) -> list[ModuleType]:
        """The kinds' modules imported so far, in the registry's order (none is imported here)."""
        return [sys.modules[m] for m in (f"{__name__}.{name}" for name in self._names) if m in sys.modules]


KINDS = Registry("spots", "sockets", "points", "poses", "plane", "flush")
"""Kind name -> module (:class:`Registry`): the names of this package's kind modules, in the order messages list
them."""


def kind_of(rig: Rig) -> ModuleType:
    """The kind module that the rig's setup names, its chain end (:func:`check_chain_end`) and its table's keys
    (:func:`~calib.measurements.kinds.base.check_table_keys`, the module's ``_KEYS``) checked.

    Raises:
        SetupError: no kind has the set's name, the set does not name its measured link with the kind's key, or its
            table has a key the kind does not read (a misspelt one named with its likely spelling).
    """
    spec, path = rig.setup.measurement, rig.setup.path
    module = kind_named(rig.kind, spec.table, path)
    known = getattr(module, "_KEYS", ())
    check_table_keys(spec, known, path, typos_only=True)  # a misspelt key first: it may be why the chain end is not
    check_chain_end(module, spec, path)
    check_table_keys(spec, known, path)
    return module


def kind_named(name: str, table: str = "measurement", path: Path | None = None) -> ModuleType:
    """The kind module called ``name`` (the setup's ``[measurement] kind``).

    Raises:
        SetupError: no kind has that name; the key ``TABLE.kind`` is named, with the known kinds.
    """
    module = KINDS.get(name)
    if module is None:
        raise SetupError(f"'{table}.kind' must be one of {', '.join(KINDS)}, not {name!r}.{suggest(str(name), KINDS)}",
                         path=path, key=f"{table}.kind")
    return module


def starter_text(module: ModuleType, robot: str, link: str, base: str | None) -> str | None:
    """A commented starter setup of kind ``module`` measuring at ``link`` (``calib init --kind``): its chain end's key
    naming the link, then the kind's own keys (its ``STARTER``), ``[parameters] preset = "full"``; None for a kind
    without ``STARTER`` (laser spots: ``calib.measurements.starter`` places its module and screen)."""
    keys = getattr(module, "STARTER", None)
    if keys is None:
        return None
    end = f'markers = {{ m1 = "{link}" }}' if module.CHAIN_END == "markers" else f'{module.CHAIN_END} = "{link}"'
    chain = "" if base is None else f'[chain]\nbase = "{base}"                         # the link the chain starts from\n\n'
    return (f"# Starter setup of {robot}: measurement kind {module.NAME} at {link} (written by calib init; "
            "docs/setup.md, docs/measurements.md).\n\n"
            f"{chain}[measurement]\nkind = \"{module.NAME}\"\n{end}\n{keys}\n\n"
            '[parameters]\npreset = "full"                         # every error of every origin; the run keeps the '
            'base set the data determine\n')


def check_chain_end(module: ModuleType, spec: MeasurementSpec, path: Path | None = None) -> None:
    """Refuse a set whose chain does not end where its kind says (``CHAIN_END`` of the kind's module).

    The setup names the measured link with a key ending in ``_link`` or with ``markers``
    (:class:`~calib.model.setup_file.MeasurementSpec`), or names none (the laser module); the kind says which.

    Raises:
        SetupError: naming the kind's key (or the key it does not take).
    """
    end = module.CHAIN_END
    if spec.chain_end == end:
        return
    if end is None:
        raise SetupError(f"'{spec.link_key}': kind = \"{module.NAME}\" is measured with the laser module and the "
                         "screen ([module], [screen]), not at a link.", path=path, key=spec.link_key,
                         hint="Drop the key, or give the kind that measures that link (docs/measurements.md).")
    other = f" (not '{spec.link_key}')" if spec.chain_end is not None else ""
    raise SetupError(f"'{spec.table}.{end}' is missing or not a link name{other}; kind = \"{module.NAME}\" needs it.",
                     path=path, key=f"{spec.table}.{end}", hint="See docs/measurements.md for the kind's keys.")


def require(rig: Rig, module: ModuleType, what: str, key: str, hint: str) -> None:
    """Refuse (:class:`~calib.errors.InputError` naming ``key``) a job that only ``module``'s kind can do.

    Args:
        what: The job, for the message (``"the paper's study"``).
        key: The option or setup key to name.
        hint: How to fix it.
    """
    if kind_of(rig) is not module:
        raise InputError(f"{what} works with measurement.kind = \"{module.NAME}\"; this setup's is "
                         f"\"{rig.kind}\".", key=key, hint=hint)


LAYOUTS: dict[str, FileLayout] = {"sockets": FileLayout(("placement", "socket"))}
"""The file layout of a kind whose module does not say it (``LAYOUT``)."""


def layout_of(module: ModuleType) -> FileLayout:
    """The columns of a kind's measurement file besides the joints: its module's ``LAYOUT``, else :data:`LAYOUTS`'."""
    return getattr(module, "LAYOUT", None) or LAYOUTS[module.NAME]


def read_data(path: str | Path, rig: Rig):
    """Read a measurement file of the rig's kind.

    Raises:
        MeasurementFileError: the kind's reader's (naming the file, line and column); but when the file's header is
            the layout of other kinds (:func:`layout_of`) and not the rig's kind's, a message that says which kind
            the file looks like and which kind the setup's set is.
    """
    module = kind_of(rig)
    try:
        return module.read(path, rig)
    except MeasurementFileError as e:
        header = _header_of(path)
        if header is None:
            raise
        line, names = header
        extra = [n for n in names if n not in rig.robot.joints]
        if not extra or layout_of(module).matches(extra):
            raise
        like = [m for m in KINDS.values() if layout_of(m).matches(extra)]
        if not like:
            raise
        spec = rig.setup.measurement
        kinds = " or ".join(f"`{m.NAME}`" for m in like)
        where = f"measurement `{spec.name}` ([{spec.table}])" if spec.name else f"[{spec.table}]"
        raise MeasurementFileError(
            f"the file looks like a {kinds} file ({layout_of(like[0]).describe()}), but the setup's {where} is kind "
            f"`{module.NAME}`, whose file has the columns {layout_of(module).describe()}.", path=path, line=line,
            hint="Give the file of the setup's kind, or the setup that goes with this file (docs/measurements.md)."
        ) from e


def _header_of(path: str | Path) -> tuple[int, list[str]] | None:
    """The line number and the stripped column names of a CSV file's header (its first line that is neither blank
    nor a ``#`` comment), or None when the file cannot be read as text."""
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError):
        return None
    for number, line in enumerate(text.splitlines(), start=1):
        if line.strip() and not line.strip().startswith("#"):
            try:
                return number, [name.strip() for name in next(csv.reader([line]))]
            except csv.Error:
                return None
    return None


def check_held_out(rig: Rig, data, test) -> None:
    """Refuse, before the fit, a held-out set that a calibration from ``data`` could not evaluate."""
    check = getattr(kind_of(rig), "check_held_out", None)
    if check is not None:
        check(data, test)


def held_out_indices(rig: Rig, data, fraction: float, seed: int) -> np.ndarray:
    """Sorted pose indices to hold out for testing, seeded: the kind's own rule (``held_out_indices`` of its
    module: sockets hold out whole placements), else about ``fraction`` of the poses at random."""
    rng = np.random.default_rng(seed)
    rule = getattr(kind_of(rig), "held_out_indices", None)
    if rule is not None:
        return rule(data, fraction, rng)
    n = len(data)
    return np.sort(rng.permutation(n)[: int(round(fraction * n))])


DEFAULT_POOL = 300
"""Candidate poses per set that ``calib poses`` draws for a kind whose module has no ``POOL_SIZE``: most kinds'
valid poses come from inverse kinematics, a few milliseconds each."""


def pool_size(rig: Rig) -> int:
    """The number of candidate poses ``calib poses`` draws by default for the rig's kind (``POOL_SIZE`` of its
    module, else :data:`DEFAULT_POOL`)."""
    return int(getattr(kind_of(rig), "POOL_SIZE", DEFAULT_POOL))


def pool_options(module: ModuleType) -> dict[str, float]:
    """``{name: default}`` of the options that shape the kind's candidate pool (``POOL_OPTIONS`` of its module;
    none by default)."""
    return dict(getattr(module, "POOL_OPTIONS", {}))


def candidate_poses(rig: Rig, n: int, rng: np.random.Generator, options: dict[str, float] | None = None
                    ) -> np.ndarray:
    """(n, n_joints) candidate poses [rad or m] for ``calib poses``, valid for the rig's kind on the nominal robot:
    its module's ``candidate_poses(rig, n, rng, **options)`` (laser spots: poses that stay measurable under the
    prior's errors), else its ``sample_poses``.

    Args:
        options: Values of some of the kind's pool options (:func:`pool_options`); the others keep their defaults.

    Raises:
        InputError: an option the kind does not take.
    """
    module, options = kind_of(rig), dict(options or {})
    unknown = sorted(set(options) - set(pool_options(module)))
    if unknown:
        raise InputError(f"the candidate pool of measurement kind {module.NAME} takes no option "
                         f"{', '.join(unknown)}.", key=unknown[0])
    draw = getattr(module, "candidate_poses", None)
    if draw is None:
        return module.sample_poses(rig, n, rng)
    return draw(rig, n, rng, **{**pool_options(module), **options})


def read_planned(path: str | Path, rig: Rig):
    """A file of poses to plan with (``calib poses --given``, ``--exclude``) as a data set of the rig's kind: its
    module's ``read_planned`` (laser spots: the joint columns alone, or a measurement file, the measured values
    replaced by the nominal robot's), else :func:`read_data`."""
    reader = getattr(kind_of(rig), "read_planned", None)
    return read_data(path, rig) if reader is None else reader(path, rig)


def planned_csv(rig: Rig, data, comments=()) -> str:
    """The text of a file of planned poses (``calib poses --out``): its kind module's ``planned_csv`` (laser spots:
    the joint columns alone), else the kind's measurement file with the nominal robot's values."""
    writer = getattr(kind_of(rig), "planned_csv", None)
    return data.to_csv(comments) if writer is None else writer(data, comments)


def module_of(data) -> ModuleType:
    """The kind module whose data-set class ``data`` is (the kinds already imported are asked first)."""
    for modules in (KINDS.imported(), KINDS.values()):
        for module in modules:
            if type(data) is module.DATA:  # exact: a kind's data class may extend another kind's (flush's plane poses)
                return module
    raise TypeError(f"no measurement kind reads {type(data).__name__}")


def observe(rig: Rig, data) -> Observation:
    """The observation model of ``data`` (a data set of any kind) on ``rig``, with the setup's joint
    compliances when it lists some (:mod:`calib.measurements.kinds.elastic`)."""
    return with_elasticity(module_of(data).observe(rig, data))


def view(models: tuple[Model, ...], data, options: SceneOptions | None = None, given: KindGeometry | None = None,
         simulated_seed: int | None = None) -> View:
    """What the 3-D view draws of ``data`` (a data set of any kind): the kind's marks, summary and framing.

    Args:
        models: The nominal model, then the calibrated one when known; the last is the one drawn.
        data: The data set.
        options: Sizes, colours, error scale.
        given: Estimated nuisance geometry (``results.json``'s ``geometry``); what it lacks is fitted to ``data``
            with the drawn model's kinematics fixed, as ``calib run --test`` re-fits held-out socket centres.
        simulated_seed: The seed when ``data`` were simulated, for the captions.

    Raises:
        InputError: ``given`` is of another kind than ``data``, or ``data`` does not belong to a model's rig.
    """
    module, display = module_of(data), models[-1]
    if given is not None and given.kind != module.NAME:
        raise InputError(f"the results are of kind '{given.kind}', the measurements of kind '{module.NAME}'.",
                         key="geometry")

    from calib.measurements.kinds.geometry import geometry  # the nuisance geometry: only when something is drawn
    from calib.measurements.kinds.marks import SceneOptions

    def fitted() -> KindGeometry:
        observation = observe(display.rig, data)
        fit = geometry(observation, observation.fit_nuisance(display.dk))
        return fit if given is None else fit.updated(given)

    return module.view(models, data, options or SceneOptions(), fitted, simulated_seed)


__all__ = ["DEFAULT_POOL", "KINDS", "LAYOUTS", "FileLayout", "kind_named", "layout_of", "starter_text", "Nuisance", "Observation",
           "candidate_poses", "check_chain_end", "check_held_out", "held_out_indices", "kind_of", "module_of",
           "observe", "planned_csv", "pool_options", "pool_size", "read_data", "read_planned", "require", "view"]
