"""Property-based tests (hypothesis): any input either loads or raises the
toolkit's own InputError, never another exception; the spot computation stays
finite near grazing incidence and behind the laser."""

from __future__ import annotations

import os
import re
import tempfile
import tomllib
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from calib.model.bundled import mybot_urdf
from calib.errors import InputError, MeasurementFileError, SetupError, UrdfError
from calib.measurements.dataset import MeasurementSet, columns_for, parse_measurements, read_measurements
from calib.model.rig import build_rig, load_rig
from calib.model.urdf import load_robot
from calib.measurements.screen import BEHIND, OK, OUTSIDE, Screen, classify, intersect, jac2
from calib.model.setup_file import load_setup, parse_setup_text

settings.register_profile("calib-quick", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("calib-deep", max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FUZZ = settings.get_profile(os.environ.get("CALIB_FUZZ", "calib-quick"))
"""Quick by default (the suite stays fast); ``CALIB_FUZZ=calib-deep`` for a long run."""
SPOTS = settings(FUZZ, max_examples=5 * FUZZ.max_examples)


def outcome(error: InputError | None) -> None:
    """Record what happened, for ``pytest --hypothesis-show-statistics``."""
    event("loaded" if error is None else f"{type(error).__name__}: {error.message[:40]}")


@lru_cache(maxsize=None)
def rig():
    return load_rig(mybot_urdf())


@lru_cache(maxsize=None)
def good_csv_rows() -> tuple[str, ...]:
    from calib.measurements.simulation import simulate

    data = simulate(rig(), 6, np.random.default_rng(5), errors="none").measurements
    return tuple(data.to_csv().splitlines()[1:])


@contextmanager
def scratch_file(data: bytes, name: str) -> Iterator[Path]:
    """``data`` written to ``name`` in a temporary folder, removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="calib-fuzz-") as folder:
        path = Path(folder) / name
        path.write_bytes(data)
        yield path


def check_measurements(text: str) -> None:
    """Parse ``text``: a valid set is finite and within limits; anything else is a MeasurementFileError."""
    try:
        data = parse_measurements(text, rig(), Path("fuzz.csv"))
    except MeasurementFileError as e:
        assert e.path == Path("fuzz.csv") and e.format()
        outcome(e)
        return
    outcome(None)
    assert isinstance(data, MeasurementSet) and len(data) > 0
    assert np.all(np.isfinite(data.q)) and np.all(np.isfinite(data.spots))
    assert np.all(data.q >= rig().lower - 1e-9) and np.all(data.q <= rig().upper + 1e-9)


# ---------------------------------------------------------------- measurement files
@FUZZ
@given(st.text())
def test_measurements_arbitrary_text(text):
    """Any text is either a valid measurement set or a MeasurementFileError."""
    check_measurements(text)


CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1.0, 1.0).map(repr),
    st.sampled_from(["", " ", "nan", "inf", "-inf", "1e999", "0,5", "abc", '"1"', '"', "1e-400", "0x10", "1_0"]),
    st.text(max_size=8),
)


MUTATIONS = st.lists(st.tuples(st.sampled_from(["cell", "drop", "extra", "duplicate", "comment", "swap", "cut"]),
                               st.integers(0, 10**6), CELL), max_size=3)


@FUZZ
@given(n_rows=st.integers(0, 6), mutations=MUTATIONS, permute=st.booleans(), data=st.data())
def test_measurements_near_valid(n_rows, mutations, permute, data):
    """A good file with a few cells changed, dropped or added, rows repeated, columns swapped or the text cut
    short is a valid set or a MeasurementFileError."""
    header = list(columns_for(rig()))
    rows = [r.split(",") for r in good_csv_rows()[:n_rows]]
    if permute:
        order = data.draw(st.permutations(range(len(header))))
        header = [header[i] for i in order]
        rows = [[r[i] for i in order] for r in rows]
    lines = [header] + rows
    cut = None
    for kind, where, cell in mutations:
        line = lines[where % len(lines)]
        if kind == "cell":
            line[where % len(line)] = cell
        elif kind == "drop" and line:
            line.pop(where % len(line))
        elif kind == "extra":
            line.insert(where % (len(line) + 1), cell)
        elif kind == "duplicate":
            lines.append(list(line))
        elif kind == "comment":
            lines.insert(where % (len(lines) + 1), ["# " + cell])
        elif kind == "swap" and len(line) > 1:
            i = where % (len(line) - 1)
            line[i], line[i + 1] = line[i + 1], line[i]
        elif kind == "cut":
            cut = where
    text = "\n".join(",".join(line) for line in lines)
    check_measurements(text if cut is None else text[: cut % (len(text) + 1)])


# ---------------------------------------------------------------- setup files
@FUZZ
@given(st.text())
def test_setup_arbitrary_text(text):
    """Any text is either a valid setup or a SetupError."""
    try:
        parse_setup_text(text, Path("fuzz.toml"))
    except SetupError as e:
        assert e.path == Path("fuzz.toml")


TOML_VALUE = st.recursive(
    st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
              st.text(max_size=10), st.dates()),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8,
)
KEY_PATHS = [("module", "frame"), ("module", "lasers"), ("module", "mount"), ("module", "xyz"), ("module", "rpy"),
             ("module", "laser_rpy"), ("screen", "xyz"), ("screen", "rpy"), ("screen", "center"), ("screen", "size"),
             ("screen", "max_incidence_deg"), ("parameters", "preset"), ("parameters", "estimate"),
             ("sampling", "ranges"), ("sampling", "min_limit_margin"), ("sampling", "ranges", "j2"),
             ("noise", "model"), ("noise", "half_width"), ("noise", "sigma"), ("prior", "length_sigma"),
             ("prior", "angle_sigma_deg"), ("prior", "sigma"), ("prior", "sigma", "j1.x"), ("description",),
             ("screen",), ("module",), ("extra",)]


@FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(KEY_PATHS), TOML_VALUE), min_size=1, max_size=3),
       remove=st.lists(st.sampled_from(KEY_PATHS), max_size=1))
def test_setup_near_valid_documents(edits, remove):
    """MyBot's setup with keys changed to any TOML value, or removed, loads and builds a rig or raises InputError."""
    doc = tomllib.loads(mybot_urdf().with_suffix(".toml").read_text())
    for path, value in edits:
        table = doc
        for key in path[:-1]:
            if not isinstance(table.get(key), dict):
                table[key] = {}
            table = table[key]
        table[path[-1]] = value
    for path in remove:
        table = doc
        for key in path[:-1]:
            table = table.get(key) if isinstance(table.get(key), dict) else {}
        table.pop(path[-1], None)
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):  # NaN keys and the like that TOML cannot write
        assume(False)
    with scratch_file(text.encode(), "fuzz.toml") as path:
        try:
            build_rig(load_robot(mybot_urdf()), load_setup(path))
        except InputError as e:
            return outcome(e)
    outcome(None)


# ---------------------------------------------------------------- URDF files
ATTRIBUTES = [m.span(1) for m in re.finditer(r'="([^"]*)"', mybot_urdf().read_text())]


@FUZZ
@given(edits=st.lists(st.tuples(st.integers(0, len(ATTRIBUTES) - 1),
                                st.one_of(st.text(max_size=12), st.sampled_from(
                                    ["nan 0 0", "1 2", "0 0 0", "1e999 0 0", "", "revolute", "fixed", "continuous",
                                     "prismatic", "floating", "planar", "screen", "link1", "l1", "-1", "inf"]))),
                      min_size=1, max_size=3),
       cut=st.one_of(st.none(), st.integers(0, len(mybot_urdf().read_text()))))
def test_urdf_near_valid(edits, cut):
    """MyBot's URDF with attribute values changed (or the file cut short) loads and builds a rig, or raises InputError."""
    text = mybot_urdf().read_text()
    for index, value in sorted(edits, key=lambda e: -ATTRIBUTES[e[0]][0]):
        start, end = ATTRIBUTES[index]
        text = text[:start] + value.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;") + text[end:]
    if cut is not None:
        text = text[:cut]
    with scratch_file(text.encode("utf-8", "surrogatepass"), "fuzz.urdf") as path:
        (path.parent / "fuzz.toml").write_text(mybot_urdf().with_suffix(".toml").read_text())
        try:
            load_rig(path)
        except InputError as e:
            return outcome(e)
    outcome(None)


# ---------------------------------------------------------------- the spot computation
TINY = st.sampled_from([0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, 1e-13, -1e-13, 1e-12, -1e-12, 1e-9, -1e-9])
COORD = st.floats(-1e100, 1e100, allow_nan=False, allow_infinity=False)
SCREEN = Screen(root_M_screen=np.eye(4), center=np.array([0.0, 0.0]), size=np.array([3.0, 3.0]),
                max_incidence=np.deg2rad(60.0))


@st.composite
def grazing_beams(draw):
    """(p, z): an origin anywhere and a unit direction almost parallel to the screen plane."""
    p = np.array([draw(COORD) for _ in range(3)])
    zx = draw(TINY)
    angle = draw(st.floats(0.0, 2 * np.pi))
    rest = np.sqrt(1.0 - zx**2)
    return p, np.array([zx, rest * np.cos(angle), rest * np.sin(angle)])


@st.composite
def beams_behind(draw):
    """(p, z): a unit direction pointing away from the plane (k <= 0)."""
    v = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(3)])
    assume(np.linalg.norm(v) > 1e-6)
    z = v / np.linalg.norm(v)
    px = draw(st.floats(0.0, 1e100))
    p = np.array([px * (np.sign(z[0]) or 1.0), draw(COORD), draw(COORD)])
    return p, z


def assert_finite_spots(p: np.ndarray, z: np.ndarray) -> np.ndarray:
    k, spots = intersect(p[None], z[None])
    J = jac2(p[None], z[None])
    codes = classify(p[None], z[None], SCREEN)
    assert np.all(np.isfinite(k)) and np.all(np.isfinite(spots)) and np.all(np.isfinite(J))
    assert codes.dtype == np.int8 and 0 <= int(codes[0]) <= OUTSIDE
    return codes[0]


@SPOTS
@given(grazing_beams())
def test_spots_finite_near_grazing(beam):
    """Near grazing incidence (z_x about 0) spots, k and Jac2 stay finite, and the beam is never measurable."""
    p, z = beam
    code = assert_finite_spots(p, z)
    assert code != OK


@SPOTS
@given(beams_behind())
def test_spots_finite_behind_the_laser(beam):
    """A beam that meets the plane behind its laser (k <= 0) gives finite numbers and is classified BEHIND."""
    p, z = beam
    assert assert_finite_spots(p, z) == BEHIND


@SPOTS
@given(st.lists(COORD, min_size=3, max_size=3), st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
def test_spots_finite_for_any_origin_and_direction(p, v):
    """Any finite origin (|p| <= 1e100 m) and unit direction give finite spots, k and Jac2."""
    v = np.array(v)
    assume(np.linalg.norm(v) > 1e-6)
    assert_finite_spots(np.array(p), v / np.linalg.norm(v))


# ---------------------------------------------------------------- any bytes, every reader
READERS = {
    "measurements": ("fuzz.csv", lambda path: read_measurements(path, rig()), MeasurementFileError,
                     lambda d: np.all(np.isfinite(d.q)) and np.all(np.isfinite(d.spots))),
    "setup": ("fuzz.toml", load_setup, SetupError, lambda d: d.module.lasers and np.all(d.screen.size > 0)),
    "urdf": ("fuzz.urdf", load_robot, UrdfError, lambda d: d.links and d.root in d.links),
}


@pytest.mark.parametrize("reader", READERS)
@FUZZ
@given(data=st.binary(max_size=3000))
def test_arbitrary_bytes(reader, data):
    """Any bytes in a measurement, setup or URDF file either parse to valid data or raise that reader's own error."""
    name, read, error, valid = READERS[reader]
    with scratch_file(data, name) as path:
        try:
            parsed = read(path)
        except error as e:
            assert e.path == path and e.format()
        else:
            assert valid(parsed)
