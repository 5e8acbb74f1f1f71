"""The rig setup file (TOML): what a URDF cannot say about the calibration.

It names the laser sources, places the screen, selects the error parameters,
bounds the pose sampling and describes the measurement noise. Every key is
documented in ``docs/setup.md``. Parsing happens here, once, into frozen
dataclasses; an unknown key, a wrong type or an impossible value raises
:class:`~calib.errors.SetupError` naming the key.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from calib.errors import SetupError, suggest
from calib.files import decode_text, read_input
from calib.model.noise import NoiseModel

PRESETS = ("auto", "paper", "full", "custom")
ERROR_MODELS = ("euler", "local")
"""Measurement kinds the ``[measurement]`` table can name (``calib.measurements.kinds`` implements them)."""
DEFAULT_LIMIT_TOLERANCE = 0.001
"""Joint values read from a file may exceed their URDF limits by this much: 1 mm (prismatic), 1 mrad (revolute)."""
LINK_SUFFIX = "_link"
"""A ``[measurement]`` key ending so names the measured link, the URDF link at the end of the chain (a ball's, a
tool's, a contact face's: ``point_link = "ball"``)."""
FRAMES_KEY = "markers"
"""The ``[measurement]`` key whose table fixes named frames to the measured link (``markers = { m1 = "tool0" }``,
every frame on one link)."""


@dataclass(frozen=True)
class ModuleSpec:
    """Where the laser module is and where its beams point.

    Either ``frame`` names a URDF link that is the module (its parent joint is
    the module's fixed joint, and ``lasers`` are URDF links below it), or
    ``mount`` names the URDF link the module is fixed to, with the module's
    nominal placement ``xyz``/``rpy`` and one ``laser_rpy`` per laser.

    Attributes:
        frame: URDF link of the module, or None.
        mount: URDF link carrying the module, or None.
        xyz: (3,) module origin in the mount frame [m] (mount form).
        rpy: (3,) module orientation in the mount frame, URDF roll-pitch-yaw [rad].
        lasers: Laser names (URDF links in the frame form).
        laser_rpy: (n_lasers, 3) laser orientations in the module frame [rad] (mount form).
    """

    frame: str | None
    mount: str | None
    lasers: tuple[str, ...]
    xyz: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rpy: np.ndarray = field(default_factory=lambda: np.zeros(3))
    laser_rpy: np.ndarray | None = None


@dataclass(frozen=True)
class ScreenSpec:
    """The screen as written in the setup (see :class:`calib.measurements.screen.Screen`)."""

    xyz: np.ndarray
    rpy: np.ndarray
    center: np.ndarray
    size: np.ndarray
    max_incidence_deg: float


@dataclass(frozen=True)
class MeasurementSpec:
    """The ``[measurement]`` table: what kind of measurement the data are.

    The kind's own keys are checked by the kind (``calib.measurements.kinds``; each kind module's
    ``CHAIN_END`` is the key it names its measured link with); here only the kind and the link that ends the
    chain are read: the one key ending in :data:`LINK_SUFFIX`, or the links of :data:`FRAMES_KEY`. A table that
    names no link is measured with the laser module: its chain ends at the module (``[module]``, ``[screen]``).

    Attributes:
        kind: A measurement kind's name (:data:`calib.measurements.kinds.KINDS`, which checks it when the
            set's kind is first asked); ``"spots"`` (laser module and screen) by default.
        link: The URDF link the measured point, marker or tool is fixed to
            (None when the chain ends at the laser module).
        chain_end: The table's key that names :attr:`link` (None with the laser module).
        options: The table's other keys, as parsed from TOML.
        limit_tolerance: Joint values this far beyond their URDF limits are accepted, with one warning
            ([m] for prismatic joints, [rad] for revolute ones; ``limit_tolerance`` in the table).
    """

    kind: str = "spots"
    link: str | None = None
    chain_end: str | None = None
    options: dict = field(default_factory=dict)
    limit_tolerance: float = DEFAULT_LIMIT_TOLERANCE
    name: str = ""
    table: str = "measurement"

    @property
    def set_name(self) -> str:
        """The set's name: ``NAME`` of ``[measurement.NAME]``, or the kind's name for a single ``[measurement]``."""
        return self.name or self.kind

    @property
    def instrument(self) -> tuple[str, ...]:
        """The setup tables that describe the set's instrument: ``("module", "screen")`` when the chain ends at
        the laser module (laser spots), none for a set that names its measured link."""
        return () if self.link is not None else ("module", "screen")

    @property
    def link_key(self) -> str:
        """The dotted setup key that names :attr:`link`."""
        return f"{self.table}.{self.chain_end or 'kind'}"


@dataclass(frozen=True)
class ChainSpec:
    """The ``[chain]`` table: where the calibrated chain starts and which way gravity pulls there.

    Attributes:
        base: The link the chain starts from (its frame is the frame of every result), or None for the URDF
            root. Joints between it and the measured link that lie towards the root are crossed child to parent.
        gravity: (3,) gravity in the base frame [m/s²], for joint elasticity.
    """

    base: str | None = None
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))


PRIOR_SCALES = ("evidence", "setup")
"""Values of ``[prior] scale``."""


@dataclass(frozen=True)
class PriorSpec:
    """Gaussian prior on the errors (MAP estimation).

    Attributes:
        length_sigma: Prior standard deviation of length errors [m].
        angle_sigma: Prior standard deviation of angle errors [rad].
        overrides: ``{parameter name: sigma}`` in SI units.
        scale: ``"evidence"``: the kinds' calibrations multiply every one of these scales by one factor chosen
            from the data (:mod:`calib.estimators.evidence`); ``"setup"``: they use them as given.
    """

    length_sigma: float = 0.010
    angle_sigma: float = math.radians(1.0)
    overrides: dict[str, float] = field(default_factory=dict)
    scale: str = "evidence"


@dataclass(frozen=True)
class Setup:
    """A parsed setup file.

    Attributes:
        path: The file, or None for a setup built in code.
        module: The laser module (None unless the kind is spots).
        screen: The screen (None unless the kind is spots).
        preset: ``"auto"``, ``"paper"``, ``"full"`` or ``"custom"``; None when
            the file does not say (the rig then uses ``"paper"`` for the
            embedded MyBot and ``"auto"`` for any other URDF; kinds other than
            spots default to ``"full"``, of which their run keeps a base set).
        error_model: ``"euler"`` or ``"local"``; None = the preset's default (:func:`calib.model.rig.error_model_of`).
            ``"euler"`` unless the file says otherwise when a set is of a kind other than spots (whatever the
            preset, for one set or several: the kinds' figures are measured in it).
        estimate: Parameter names for the ``custom`` preset, in ``dk`` order.
        keep_nominal: Candidates of the ``full``, ``auto`` or ``paper`` preset kept at the URDF's values (not
            estimated): ``<joint>.<kind>`` names, or ``<joint>.xyz`` for the origin's three translations.
        ranges: ``{joint: (lower, upper)}`` sampling ranges [rad or m]; joints
            not listed use their URDF limits.
        min_limit_margin: Sampled poses keep this distance from the ranges' ends [rad or m].
        noise: The measurement noise of the camera, per spot coordinate.
        prior: The prior used when estimation asks for one.
        measurement: The kind of measurement and its options (with several sets: the first set's; code that
            handles several sets reads :attr:`sets`).
        sets: ``{set name: MeasurementSpec}`` in file order: one entry per ``[measurement.NAME]`` table, or one
            entry named after the kind for a single ``[measurement]`` (:func:`measurement_sets`).
        chain: The chain's base link and the gravity there.
        elasticity: Joints given a compliance (``[parameters] elasticity``): each deflects by its compliance
            times its gravity torque, estimated beside the errors.
    """

    path: Path | None
    module: ModuleSpec | None
    screen: ScreenSpec | None
    preset: str | None = None
    estimate: tuple[str, ...] = ()
    keep_nominal: tuple[str, ...] = ()
    error_model: str | None = None
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    min_limit_margin: float = 0.0
    noise: NoiseModel = field(default_factory=lambda: NoiseModel("uniform", 0.002))
    prior: PriorSpec = field(default_factory=PriorSpec)
    measurement: MeasurementSpec = field(default_factory=MeasurementSpec)
    chain: ChainSpec = field(default_factory=ChainSpec)
    elasticity: tuple[str, ...] = ()
    camera: "CameraSpec | None" = None
    markers: "MarkerSpec | None" = None
    spots: "SpotsSpec" = field(default_factory=lambda: SpotsSpec())
    sets: dict[str, MeasurementSpec] = field(default_factory=dict)

    @property
    def set_names(self) -> tuple[str, ...]:
        """The measurement sets' names, in file order (one name for a single ``[measurement]``)."""
        return tuple(self.sets) if self.sets else (self.measurement.set_name,)

    def for_set(self, name: str) -> "Setup":
        """The setup of one measurement set: its ``measurement``, and the module and screen when it is spots.

        Every other table (chain, parameters, sampling, prior, ...) is shared: one robot, one selection preset.

        Raises:
            KeyError: ``name`` is not a set of this setup.
        """
        spec = self.sets[name] if self.sets else self.measurement
        if spec.set_name != name:
            raise KeyError(name)
        own = spec.instrument
        return replace(self, measurement=spec, sets={name: spec}, module=self.module if "module" in own else None,
                       screen=self.screen if "screen" in own else None)


# --------------------------------------------------------------------- checks
class _Reader:
    """Typed access to one TOML table, with errors that name the key."""

    def __init__(self, table: dict, prefix: str, path: Path | None, known: tuple[str, ...]) -> None:
        self.table, self.prefix, self.path = table, prefix, path
        for key in table:
            if key not in known:
                raise SetupError(f"unknown key '{self.key(key)}'.{suggest(key, known)}", path=path, key=self.key(key),
                                 hint=f"Known keys in [{prefix}]: {', '.join(known)}." if prefix else
                                 f"Known sections: {', '.join(known)}.")

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def fail(self, name: str, message: str, hint: str | None = None):
        raise SetupError(message, path=self.path, key=self.key(name), hint=hint)

    def get(self, name: str, check: Callable[[str, Any], Any], default: Any = None) -> Any:
        if name not in self.table:
            return default
        return check(name, self.table[name])

    def number(self, name: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(name, f"'{self.key(name)}' must be a finite number, not {value!r}.")
        return float(value)

    def string(self, name: str, value: Any) -> str:
        if not isinstance(value, str) or not value:
            self.fail(name, f"'{self.key(name)}' must be a non-empty string, not {value!r}.")
        return value

    def vector(self, n: int) -> Callable[[str, Any], np.ndarray]:
        def check(name: str, value: Any) -> np.ndarray:
            if not isinstance(value, list) or len(value) != n:
                self.fail(name, f"'{self.key(name)}' must be a list of {n} numbers, not {value!r}.")
            return np.array([self.number(name, v) for v in value])
        return check

    def strings(self, name: str, value: Any) -> tuple[str, ...]:
        if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
            self.fail(name, f"'{self.key(name)}' must be a non-empty list of strings, not {value!r}.")
        if len(set(value)) != len(value):
            self.fail(name, f"'{self.key(name)}' lists a name twice.")
        return tuple(value)

    def table_of(self, name: str, value: Any) -> dict:
        if not isinstance(value, dict):
            self.fail(name, f"'{self.key(name)}' must be a table, not {value!r}.")
        return value


_SECTIONS = ("description", "measurement", "chain", "module", "screen", "parameters", "sampling", "noise", "prior",
             "camera", "spots")


def load_setup(path: str | Path) -> Setup:
    """Read and check a setup TOML file.

    Raises:
        SetupError: the file is missing or not TOML, or a key is unknown, of a
            wrong type or out of range; the message names the key.
    """
    path = Path(path)
    raw = read_input(path, SetupError, "setup file", hint="Give one with --setup, or put <urdf stem>.toml beside the URDF.")
    text = decode_text(raw, path, SetupError, "setup file")
    return parse_setup_text(text, path)


def parse_setup_text(text: str, path: Path | None = None) -> Setup:
    """Parse and check setup TOML text (see :func:`load_setup`)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        m = re.search(r"\(at line (\d+), column (\d+)\)", str(e))
        line, col = (int(m.group(1)), int(m.group(2))) if m else (None, None)
        raise SetupError(f"not valid TOML: {str(e).split(' (at line')[0]}.", path=path, line=line, column=col) from e
    return parse_setup(data, path)


def parse_setup(data: dict, path: Path | None = None) -> Setup:
    """Check a setup already parsed from TOML (see :func:`load_setup`)."""
    top = _Reader(data, "", path, _SECTIONS)
    top.get("description", top.string)
    sets = measurement_sets(top.get("measurement", top.table_of, {}), path)
    measurement = next(iter(sets.values()))
    kinds = {spec.kind for spec in sets.values()}
    kwargs: dict[str, Any] = {"measurement": measurement, "sets": sets}
    module = screen = None
    if any(spec.instrument for spec in sets.values()):
        needs = next(spec.table for spec in sets.values() if spec.instrument)
        why = f" ([{needs}] is laser spots)" if len(sets) > 1 else ""
        if "module" not in data:
            top.fail("module", f"the setup has no [module] section{why}.",
                     hint=f"Name the laser frames, see docs/setup.md; a kind measured at a link names that link in "
                          f"[{needs}] instead (its key ending in '{LINK_SUFFIX}', or '{FRAMES_KEY}': "
                          "docs/measurements.md).")
        if "screen" not in data:
            top.fail("screen", f"the setup has no [screen] section{why}.",
                     hint="Place the screen, see docs/setup.md.")
        module = _module(_Reader(top.get("module", top.table_of), "module", path,
                                 ("frame", "lasers", "mount", "xyz", "rpy", "laser_rpy")))
        screen = _screen(_Reader(top.get("screen", top.table_of), "screen", path,
                                 ("xyz", "rpy", "center", "size", "max_incidence_deg", "markers")))
    else:
        for section in ("module", "screen"):
            if section in data:
                top.fail(section, f"[{section}] only goes with the laser-spot measurement; this setup's "
                         f"{'sets are' if len(sets) > 1 else 'measurement.kind is'} "
                         f"{', '.join(repr(k) for k in sorted(kinds))}, measured at a link "
                         f"({', '.join(repr(spec.link_key) for spec in sets.values())}).")
    if not all(spec.instrument for spec in sets.values()):
        # the laser-module rule of "paper" means nothing here: all candidates, of which the run keeps a
        # gauge-free base set; the kinds' figures (docs/real-data.md) are measured in the Euler model.
        # Several sets share one selection: a spots set beside another kind takes the same default.
        kwargs["preset"], kwargs["error_model"] = "full", "euler"
    if "parameters" in data:
        parameters = _parameters(_Reader(top.get("parameters", top.table_of), "parameters", path,
                                         ("preset", "estimate", "keep_nominal", "error_model", "elasticity")))
        kwargs.update({key: value for key, value in parameters.items() if value is not None})  # None: the default
        if len(sets) > 1:
            _check_several_sets(top, parameters)
    if "chain" in data:
        kwargs["chain"] = _chain(_Reader(top.get("chain", top.table_of), "chain", path, ("base", "gravity")))
    if "sampling" in data:
        kwargs.update(_sampling(_Reader(top.get("sampling", top.table_of), "sampling", path, ("ranges", "min_limit_margin"))))
    if "noise" in data:
        kwargs["noise"] = _noise(_Reader(top.get("noise", top.table_of), "noise", path, ("model", "half_width", "sigma")))
    if "prior" in data:
        kwargs["prior"] = _prior(_Reader(top.get("prior", top.table_of), "prior", path,
                                         ("length_sigma", "angle_sigma_deg", "sigma", "scale")))
    kwargs.update(_camera_and_markers(top, data, path))  # [camera] and [screen.markers]: the images' keys
    if "spots" in data:  # [spots]: how the images' spots are found
        kwargs["spots"] = _spots(_Reader(top.get("spots", top.table_of), "spots", path, _SPOTS_KEYS))
    return Setup(path=path, module=module, screen=screen, **kwargs)


SET_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]*\Z")
"""A measurement set's name: it names files (``data.NAME.csv``) and CLI arguments (``--measurements NAME=FILE``)."""
RESERVED_SET_NAMES = ("truth",)
"""Names a set may not take: ``calib simulate`` writes ``data.truth.json`` and ``data.truth.urdf``."""


def measurement_sets(table: dict, path: Path | None = None) -> dict[str, MeasurementSpec]:
    """The measurement sets of a ``[measurement]`` table, by name, in file order.

    A table whose values are all tables and that has no ``kind`` of its own holds named sets,
    ``[measurement.NAME]``, each with its own ``kind`` and keys. Any other table is one set, named after
    its kind (``"spots"`` for an empty table).

    Raises:
        SetupError: a set name that cannot name a file, a reserved name, a set without ``kind``, or
            ``[measurement]`` keys mixed with ``[measurement.NAME]`` tables; the key is named.
    """
    named = {k: v for k, v in table.items() if isinstance(v, dict) and "kind" in v}
    if "kind" in table or not table or not all(isinstance(v, dict) for v in table.values()):
        if named and len(named) < len(table):
            name = next(iter(named))
            raise SetupError(f"[measurement.{name}] is a named measurement set, but [measurement] also has keys of "
                             f"its own ({', '.join(k for k in table if k not in named)}).", path=path,
                             key=f"measurement.{name}",
                             hint="Give either one [measurement] table, or only [measurement.NAME] tables, each with "
                                  "its kind and keys.")
        spec = _measurement(table, path)
        return {spec.set_name: spec}
    sets = {}
    for name, sub in table.items():
        key = f"measurement.{name}"
        if not SET_NAME.match(name) or name in RESERVED_SET_NAMES:
            why = "is reserved" if name in RESERVED_SET_NAMES else "must start with a letter and hold only letters, digits, _ and -"
            raise SetupError(f"measurement set name '{name}' {why} (it names the set's file, data.NAME.csv).",
                             path=path, key=key, hint="Rename the table, e.g. [measurement.tracker].")
        if "kind" not in sub:
            typo = next((k for k in sub if suggest(k, ("kind",))), None)
            raise SetupError(f"'{key}.kind' is missing: each [measurement.NAME] set names its kind "
                             "(docs/measurements.md)." + (f" '{key}.{typo}': did you mean 'kind'?" if typo else ""),
                             path=path, key=f"{key}.{typo or 'kind'}",
                             hint="For a single measurement, put its keys in [measurement] with its kind.")
        sets[name] = _measurement(sub, path, name)
    return sets


def _measurement(table: dict, path: Path | None, name: str = "") -> MeasurementSpec:
    prefix = f"measurement.{name}" if name else "measurement"
    kind = table.get("kind", "spots")
    if not isinstance(kind, str) or not kind:  # which names exist is the kinds' registry's to say
        raise SetupError(f"'{prefix}.kind' must name a measurement kind, not {kind!r}.", path=path,
                         key=f"{prefix}.kind", hint="See docs/measurements.md for the kinds.")
    tolerance = _limit_tolerance(table, path, prefix)
    options = {k: v for k, v in table.items() if k not in ("kind", "limit_tolerance")}
    ends = [key for key in options if key.endswith(LINK_SUFFIX) or key == FRAMES_KEY]
    if len(ends) > 1:
        raise SetupError(f"'{prefix}' names the measured link twice ({', '.join(ends)}); the chain has one end.",
                         path=path, key=f"{prefix}.{ends[1]}", hint="Keep the key your kind names in "
                                                                    "docs/measurements.md.")
    if not ends:  # the laser module and the screen are the instrument
        if options:
            extra = next(iter(options))
            raise SetupError(f"unknown key '{prefix}.{extra}'.{suggest(extra, _link_spellings(extra))} The table "
                             f"names no measured link (a key ending in '{LINK_SUFFIX}', or '{FRAMES_KEY}'), which "
                             "every kind but the laser spots needs (their chain ends at the laser module of [module] "
                             "and [screen]).", path=path,
                             key=f"{prefix}.{extra}",
                             hint=f"Name the link that kind = \"{kind}\" measures with its key "
                                  "(docs/measurements.md), or drop the key.")
        return MeasurementSpec(kind=kind, limit_tolerance=tolerance, name=name, table=prefix)
    key = ends[0]
    value = options[key]
    if key == FRAMES_KEY:
        if not isinstance(value, dict) or not value or not all(isinstance(v, str) and v for v in value.values()):
            raise SetupError(f"'{prefix}.markers' must be a table of marker name = link name, e.g. "
                             "markers = { m1 = \"tool0\" }.", path=path, key=f"{prefix}.markers")
        links = sorted(set(value.values()))
        if len(links) > 1:
            raise SetupError(f"'{prefix}.markers' fixes markers to several links ({', '.join(links)}); all markers "
                             "must be fixed to one link.", path=path, key=f"{prefix}.markers")
        link = links[0]
    else:
        if not isinstance(value, str) or not value:
            raise SetupError(f"'{prefix}.{key}' must name a link of the URDF, not {value!r}.",
                             path=path, key=f"{prefix}.{key}")
        link = value
    return MeasurementSpec(kind=kind, link=link, chain_end=key, options=options, limit_tolerance=tolerance, name=name,
                           table=prefix)


def _link_spellings(key: str) -> tuple[str, ...]:
    """The keys that name a measured link and that ``key`` may be a misspelling of: ``key`` with its last word
    spelt :data:`LINK_SUFFIX` (``point_lnk`` -> ``point_link``), and :data:`FRAMES_KEY`."""
    stem = key.rpartition("_")[0]
    return ((f"{stem}{LINK_SUFFIX}",) if stem else ()) + (FRAMES_KEY,)


def _limit_tolerance(table: dict, path: Path | None, prefix: str = "measurement") -> float:
    """``measurement.limit_tolerance`` [m or rad]: how far past its URDF limits a recorded joint value may be."""
    value = table.get("limit_tolerance", DEFAULT_LIMIT_TOLERANCE)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 <= value <= 0.1):
        raise SetupError(f"'{prefix}.limit_tolerance' must be a number between 0 and 0.1 (metres for prismatic, "
                         f"radians for revolute joints), not {value!r}.", path=path, key=f"{prefix}.limit_tolerance")
    return float(value)


def _module(r: _Reader) -> ModuleSpec:
    lasers = r.get("lasers", r.strings)
    if lasers is None:
        r.fail("lasers", "'module.lasers' is missing.", hint='List the laser names, e.g. lasers = ["l1", "l2", "l3"].')
    frame, mount = r.get("frame", r.string), r.get("mount", r.string)
    if (frame is None) == (mount is None):
        r.fail("frame" if frame else "mount", "give exactly one of 'module.frame' (the module is in the URDF) and "
               "'module.mount' (the setup attaches it).")
    if frame is not None:
        for extra in ("xyz", "rpy", "laser_rpy"):
            if extra in r.table:
                r.fail(extra, f"'module.{extra}' only goes with 'module.mount'; with 'module.frame' the URDF places "
                       "the module and its lasers.")
        return ModuleSpec(frame=frame, mount=None, lasers=lasers)
    if "laser_rpy" not in r.table:
        r.fail("laser_rpy", "'module.laser_rpy' is missing: give one [roll, pitch, yaw] per laser [rad].")
    rows = r.table["laser_rpy"]
    if not isinstance(rows, list) or len(rows) != len(lasers):
        r.fail("laser_rpy", f"'module.laser_rpy' must hold {len(lasers)} rotations, one per laser in 'module.lasers', "
               f"not {len(rows) if isinstance(rows, list) else repr(rows)}.")
    laser_rpy = np.array([r.vector(3)("laser_rpy", row) for row in rows])
    rpy = r.get("rpy", r.vector(3), np.zeros(3))
    for name, values in (("rpy", rpy), ("laser_rpy", laser_rpy)):
        if np.any(np.abs(values) > 2 * np.pi):
            r.fail(name, f"'module.{name}' has an angle above 2π: angles are in radians, not degrees.")
    return ModuleSpec(frame=None, mount=mount, lasers=lasers, xyz=r.get("xyz", r.vector(3), np.zeros(3)),
                      rpy=rpy, laser_rpy=laser_rpy)


def _screen(r: _Reader) -> ScreenSpec:
    for required in ("center", "size"):
        if required not in r.table:
            r.fail(required, f"'screen.{required}' is missing: give [y, z] in metres.")
    size = r.get("size", r.vector(2))
    if np.any(size <= 0):
        r.fail("size", f"'screen.size' must be positive, not {size.tolist()}.")
    rpy = r.get("rpy", r.vector(3), np.zeros(3))
    if np.any(np.abs(rpy) > 2 * np.pi):
        r.fail("rpy", "'screen.rpy' has an angle above 2π: angles are in radians, not degrees.")
    inc = r.get("max_incidence_deg", r.number, 60.0)
    if not 0.0 < inc < 90.0:
        r.fail("max_incidence_deg", f"'screen.max_incidence_deg' must be between 0 and 90 degrees, not {inc}.")
    return ScreenSpec(xyz=r.get("xyz", r.vector(3), np.zeros(3)), rpy=rpy, center=r.get("center", r.vector(2)),
                      size=size, max_incidence_deg=inc)


def _parameters(r: _Reader) -> dict:
    preset = r.get("preset", r.string, None)
    if preset is not None and preset not in PRESETS:
        r.fail("preset", f"'parameters.preset' must be one of {', '.join(PRESETS)}, not '{preset}'.{suggest(preset, PRESETS)}")
    estimate = r.get("estimate", r.strings, ())
    if preset == "custom" and not estimate:
        r.fail("estimate", "'parameters.estimate' must list the parameters when preset = \"custom\".")
    if preset != "custom" and estimate:
        r.fail("estimate", "'parameters.estimate' only goes with preset = \"custom\".")
    keep = r.get("keep_nominal", r.strings, ())
    if preset == "custom" and keep:
        r.fail("keep_nominal", "'parameters.keep_nominal' goes with the presets full, auto and paper; with preset = "
                               "\"custom\", leave those parameters out of parameters.estimate.")
    error_model = r.get("error_model", r.string, None)
    if error_model is not None and error_model not in ERROR_MODELS:
        r.fail("error_model", f"'parameters.error_model' must be euler or local, not '{error_model}'."
               f"{suggest(error_model, ERROR_MODELS)}")
    return {"preset": preset, "estimate": estimate, "keep_nominal": keep or None, "error_model": error_model,
            "elasticity": r.get("elasticity", r.strings, None)}


def _check_several_sets(top: _Reader, parameters: dict) -> None:
    """Refuse the ``[parameters]`` that one selection over several measurement sets cannot honour."""
    if parameters["preset"] == "auto":
        top.fail("parameters.preset", 'preset = "auto" chooses a selection for one measurement set; with several sets use '
                 'preset = "full" (the run keeps a base set of the stacked data) or "custom".',
                 hint="Each set's data are stacked into one fit (docs/fusion.md).")
    if parameters["elasticity"]:
        top.fail("parameters.elasticity", "'parameters.elasticity' is not supported with several measurement sets.",
                 hint="Calibrate the compliances from one set, or drop the key.")


def _chain(r: _Reader) -> ChainSpec:
    gravity = r.get("gravity", r.vector(3), np.array([0.0, 0.0, -9.81]))
    if not 1.0 < np.linalg.norm(gravity) < 30.0:
        r.fail("gravity", f"'chain.gravity' = {gravity.tolist()} has a norm of {np.linalg.norm(gravity):g}: give "
               "the acceleration of gravity in the base frame [m/s²], e.g. [0, 0, -9.81].")
    return ChainSpec(base=r.get("base", r.string, None), gravity=gravity)


def _sampling(r: _Reader) -> dict:
    out: dict[str, Any] = {}
    ranges = r.get("ranges", r.table_of, {})
    parsed = {}
    for joint, value in ranges.items():
        key = f"ranges.{joint}"
        lo, hi = r.vector(2)(key, value)
        if lo >= hi:
            r.fail(key, f"'sampling.{key}' must be [lower, upper] with lower < upper, not {[lo, hi]}.")
        parsed[joint] = (lo, hi)
    out["ranges"] = parsed
    margin = r.get("min_limit_margin", r.number, 0.0)
    if margin < 0:
        r.fail("min_limit_margin", "'sampling.min_limit_margin' must not be negative.")
    out["min_limit_margin"] = margin
    return out


def _noise(r: _Reader) -> NoiseModel:
    kind = r.get("model", r.string, "uniform")
    if kind not in ("none", "uniform", "gauss"):
        r.fail("model", f"'noise.model' must be none, uniform or gauss, not '{kind}'.")
    if kind == "none":
        return NoiseModel("none", 0.0)
    name = "half_width" if kind == "uniform" else "sigma"
    other = "sigma" if kind == "uniform" else "half_width"
    if other in r.table:
        r.fail(other, f"'noise.{other}' does not go with model = \"{kind}\"; use 'noise.{name}'.")
    value = r.get(name, r.number, 0.002 if kind == "uniform" else 0.001)
    if value <= 0:
        r.fail(name, f"'noise.{name}' must be positive [m].")
    if value > 0.1:
        r.fail(name, f"'noise.{name}' = {value} m is more than 10 cm: the unit is metres, not millimetres.")
    return NoiseModel(kind, value)


def _prior(r: _Reader) -> PriorSpec:
    length = r.get("length_sigma", r.number, 0.010)
    angle_deg = r.get("angle_sigma_deg", r.number, 1.0)
    for name, value in (("length_sigma", length), ("angle_sigma_deg", angle_deg)):
        if value <= 0:
            r.fail(name, f"'prior.{name}' must be positive.")
    overrides = {}
    for name, value in r.get("sigma", r.table_of, {}).items():
        sigma = r.number(f"sigma.{name}", value)
        if sigma <= 0:
            r.fail(f"sigma.{name}", f"'prior.sigma.{name}' must be positive (SI units: m or rad).")
        overrides[name] = sigma
    scale = r.get("scale", r.string, PriorSpec.scale)
    if scale not in PRIOR_SCALES:
        r.fail("scale", f"'prior.scale' must be one of {', '.join(repr(v) for v in PRIOR_SCALES)}, not {scale!r}.",
               hint='"evidence": one multiplier of the prior\'s scales chosen from the data; "setup": as given.')
    return PriorSpec(length_sigma=length, angle_sigma=math.radians(angle_deg), overrides=overrides, scale=scale)


# ------------------------------------------------- [camera] and [screen.markers]
@dataclass(frozen=True)
class CameraSpec:
    """The stationary camera as written in ``[camera]`` (see ``docs/camera.md``).

    Either ``calibration`` names the file ``calib camera`` writes (relative to
    the setup file's folder), or ``size``, ``matrix`` and ``distortion`` give
    the model. ``position``, ``look_at`` and ``up`` place the camera for
    ``calib simulate --images`` only: ``calib spots`` finds the camera from the
    markers.

    Attributes:
        size: (width, height) [px], or None with ``calibration``.
        matrix: (3, 3) camera matrix [px], or None.
        distortion: (5,) OpenCV coefficients (k1, k2, p1, p2, k3), or None.
        calibration: Path of a camera TOML file, or None.
        position: (3,) camera centre in the screen frame [m], or None.
        look_at: (3,) point the optical axis goes through, screen frame [m].
        up: (3,) direction that appears up in the image, screen frame.
    """

    size: tuple[int, int] | None = None
    matrix: np.ndarray | None = None
    distortion: np.ndarray | None = None
    calibration: Path | None = None
    position: np.ndarray | None = None
    look_at: np.ndarray | None = None
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))


@dataclass(frozen=True)
class MarkerSpec:
    """The ArUco markers on the screen, ``[screen.markers]``.

    Attributes:
        dictionary: Name of a ``cv2.aruco`` predefined dictionary (``"DICT_4X4_50"``).
        size: Side of the marker's outer black square [m].
        ids: Marker ids, one per centre.
        centers: (n, 2) marker centres (y, z) in the screen frame [m].
        facing: ``"+x"`` or ``"-x"``: the side of the plane x = 0 the markers read correctly from.
    """

    dictionary: str
    size: float
    ids: tuple[int, ...]
    centers: np.ndarray
    facing: str = "+x"


_CAMERA_KEYS = ("size", "matrix", "distortion", "calibration", "position", "look_at", "up")
_MARKER_KEYS = ("dictionary", "size", "ids", "centers", "facing")


def _camera_and_markers(top: _Reader, data: dict, path: Path | None) -> dict:
    out: dict[str, Any] = {}
    if "camera" in data:
        out["camera"] = _camera(_Reader(top.get("camera", top.table_of), "camera", path, _CAMERA_KEYS))
    screen = data.get("screen", {})
    if isinstance(screen, dict) and "markers" in screen:
        r = _Reader(screen, "screen", path, ("xyz", "rpy", "center", "size", "max_incidence_deg", "markers"))
        out["markers"] = _markers(_Reader(r.get("markers", r.table_of), "screen.markers", path, _MARKER_KEYS))
    return out


def parse_camera_table(table: dict, path: Path | None, prefix: str = "camera", ignored: tuple[str, ...] = ()
                       ) -> CameraSpec:
    """Check a camera table: ``[camera]`` of a setup, or (``prefix=""``) a camera file whose ``ignored`` keys are
    informative only."""
    _Reader(table, prefix, path, _CAMERA_KEYS + ignored)  # raises on an unknown key
    return _camera(_Reader({k: v for k, v in table.items() if k not in ignored}, prefix, path, _CAMERA_KEYS))


def _matrix(r: _Reader, name: str, rows: int, cols: int) -> np.ndarray:
    value = r.table[name]
    if not isinstance(value, list) or len(value) != rows or not all(isinstance(v, list) and len(v) == cols
                                                                     for v in value):
        r.fail(name, f"'{r.key(name)}' must be {rows} rows of {cols} numbers, not {value!r}.")
    return np.array([[r.number(name, v) for v in row] for row in value])


def _camera(r: _Reader) -> CameraSpec:
    given = [k for k in ("size", "matrix", "distortion") if k in r.table]
    calibration = r.get("calibration", r.string)
    if calibration is not None and given:
        r.fail(given[0], f"'{r.key(given[0])}' does not go with '{r.key('calibration')}': the file holds the model.")
    if calibration is None and len(given) < 3:
        missing = [k for k in ("size", "matrix", "distortion") if k not in r.table]
        r.fail(missing[0], f"'{r.key(missing[0])}' is missing: give size, matrix and distortion, or calibration.")
    kwargs: dict[str, Any] = {}
    for name in ("position", "look_at", "up"):
        if name in r.table:
            kwargs[name] = r.vector(3)(name, r.table[name])
    if ("position" in kwargs) != ("look_at" in kwargs):
        r.fail("position" if "look_at" in kwargs else "look_at",
               f"'{r.key('position')}' and '{r.key('look_at')}' go together (they place the camera for simulation).")
    if calibration is not None:
        base = r.path.parent if r.path is not None else Path(".")
        return CameraSpec(calibration=base / calibration, **kwargs)
    size = r.vector(2)("size", r.table["size"])
    if np.any(size < 1) or np.any(size != np.round(size)):
        r.fail("size", f"'{r.key('size')}' must be [width, height] in whole pixels, not {r.table['size']!r}.")
    matrix = _matrix(r, "matrix", 3, 3)
    if not (matrix[0, 0] > 0 and matrix[1, 1] > 0 and np.allclose(matrix[2], [0, 0, 1]) and matrix[1, 0] == 0):
        r.fail("matrix", f"'{r.key('matrix')}' must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 [px].")
    dist = r.table["distortion"]
    if not isinstance(dist, list) or len(dist) not in (4, 5, 8, 12, 14):
        r.fail("distortion", f"'{r.key('distortion')}' must hold 4, 5, 8, 12 or 14 numbers in OpenCV's order "
               f"(k1, k2, p1, p2, k3, ...), not {dist!r}.")
    distortion = np.array([r.number("distortion", v) for v in dist])
    return CameraSpec(size=(int(size[0]), int(size[1])), matrix=matrix, distortion=distortion, **kwargs)


def _markers(r: _Reader) -> MarkerSpec:
    for required in ("dictionary", "size", "ids", "centers"):
        if required not in r.table:
            r.fail(required, f"'screen.markers.{required}' is missing (see docs/camera.md).")
    size = r.get("size", r.number)
    if not size > 0:
        r.fail("size", f"'screen.markers.size' must be a positive side length [m], not {size}.")
    ids = r.table["ids"]
    if not isinstance(ids, list) or not ids or not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0
                                                      for i in ids):
        r.fail("ids", f"'screen.markers.ids' must be a non-empty list of marker ids (integers >= 0), not {ids!r}.")
    if len(set(ids)) != len(ids):
        r.fail("ids", "'screen.markers.ids' lists an id twice.")
    centers = r.table["centers"]
    if not isinstance(centers, list) or len(centers) != len(ids):
        r.fail("centers", f"'screen.markers.centers' must hold {len(ids)} [y, z] pairs, one per id.")
    centers = np.array([r.vector(2)("centers", c) for c in centers])
    facing = r.get("facing", r.string, "+x")
    if facing not in ("+x", "-x"):
        r.fail("facing", f"'screen.markers.facing' must be \"+x\" or \"-x\", not '{facing}'.")
    return MarkerSpec(dictionary=r.get("dictionary", r.string), size=size, ids=tuple(ids), centers=centers,
                      facing=facing)


# --------------------------------------------------------------------- [spots]
@dataclass(frozen=True)
class SpotsSpec:
    """How laser spots are found in the images, ``[spots]`` (see ``docs/camera.md``).

    Attributes:
        min_contrast: Smallest spot peak above the local background [fraction of full scale].
        spot_size_mm: Largest expected spot diameter on the screen (4 σ of the beam) [mm]; a bright region
            more than three times as wide is not a spot.
        window_mm: Half-width of the sub-pixel refinement window on the screen [mm].
        edge_margin_mm: Spots closer than this to the edge of the ``[screen]`` area are rejected [mm].
        marker_margin_mm: Spots closer than this to a marker's outer square are rejected [mm].
        channel: Colour channel the spots are found in: ``"gray"``, ``"red"``, ``"green"`` or ``"blue"``.
    """

    min_contrast: float = 0.1
    spot_size_mm: float = 20.0
    window_mm: float = 15.0
    edge_margin_mm: float = 15.0
    marker_margin_mm: float = 20.0
    channel: str = "gray"


_SPOTS_KEYS = ("min_contrast", "spot_size_mm", "window_mm", "edge_margin_mm", "marker_margin_mm", "channel")
SPOT_CHANNELS = ("gray", "red", "green", "blue")


def _spots(r: _Reader) -> SpotsSpec:
    d = SpotsSpec()
    values = {name: r.get(name, r.number, getattr(d, name)) for name in _SPOTS_KEYS if name != "channel"}
    if not 0 < values["min_contrast"] < 1:
        r.fail("min_contrast", f"'spots.min_contrast' must be between 0 and 1 (of full scale), not "
               f"{values['min_contrast']}.")
    for name in ("spot_size_mm", "window_mm"):
        if not values[name] > 0:
            r.fail(name, f"'spots.{name}' must be positive [mm], not {values[name]}.")
    for name in ("edge_margin_mm", "marker_margin_mm"):
        if values[name] < values["window_mm"]:
            r.fail(name, f"'spots.{name}' ({values[name]} mm) must be at least 'spots.window_mm' "
                   f"({values['window_mm']} mm): a closer spot's window would hold the edge or the marker.")
    channel = r.get("channel", r.string, d.channel)
    if channel not in SPOT_CHANNELS:
        r.fail("channel", f"'spots.channel' must be one of {', '.join(SPOT_CHANNELS)}, not '{channel}'."
               f"{suggest(channel, SPOT_CHANNELS)}")
    return SpotsSpec(channel=channel, **values)
