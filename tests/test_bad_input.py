"""Every bad input ends in the toolkit's own error with a
message that names the file and the line, column or key.

The cases are a table (``CASES``): each writes its files into a folder and
names the loader to call. ``scripts/bad_input_table.py`` runs the same table to
write the table of messages in ``docs/robustness.md``.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from calib.analysis.identifiability import check_identifiable
from calib.model.bundled import mybot_urdf
from calib.errors import (FrameNotFound, IdentifiabilityError, InputError, MeasurementFileError, SetupError,
                          UrdfError)
from calib.measurements.dataset import MeasurementSet, read_measurements
from calib.model.rig import load_rig
from calib.model.urdf import load_robot

URDF = "robot.urdf"
SETUP = "robot.toml"
CSV = "poses.csv"


@lru_cache(maxsize=None)
def mybot_text() -> tuple[str, str]:
    """MyBot's URDF and setup text."""
    return mybot_urdf().read_text(), mybot_urdf().with_suffix(".toml").read_text()


@lru_cache(maxsize=None)
def mybot_rig():
    return load_rig(mybot_urdf())


@lru_cache(maxsize=None)
def good_poses() -> MeasurementSet:
    """Eight measurable MyBot poses with their nominal spots (seeded)."""
    from calib.measurements.simulation import simulate

    return simulate(mybot_rig(), 8, np.random.default_rng(7), errors="none").measurements


def csv_lines() -> list[str]:
    """A good measurement file: a comment line, the header, then 8 poses (lines 3-10)."""
    return good_poses().to_csv(["MyBot poses"]).splitlines()


def with_q(q: np.ndarray, spots: np.ndarray | None = None) -> str:
    data = good_poses()
    return MeasurementSet(data.joint_names, data.laser_names, q, data.spots if spots is None else spots).to_csv()


def replace_cell(line: str, column: int, value: str) -> str:
    cells = line.split(",")
    cells[column] = value
    return ",".join(cells)


def line_of(text: str, needle: str) -> int:
    """1-based line of the first line of ``text`` containing ``needle``."""
    return next(i for i, l in enumerate(text.splitlines(), start=1) if needle in l)


@dataclass(frozen=True)
class Case:
    """One bad input.

    Attributes:
        section: ``URDF``, ``setup``, ``measurements`` or ``data``.
        what: What is wrong, for people (the docs table).
        write: Writes the files into a folder; returns the line the error must
            name, or None.
        load: ``rig`` (load_rig of robot.urdf + robot.toml), ``measurements``
            (read_measurements of poses.csv for MyBot) or ``data`` (read
            poses.csv, then check_identifiable).
        error: The exception class expected.
        file: The file the message must name.
        key: The setup key the message must name, if any.
        column: The column the error must carry, if any.
        contains: Phrases the message must contain.
    """

    section: str
    what: str
    write: Callable[[Path], int | None]
    load: str
    error: type
    file: str
    key: str | None = None
    column: int | str | None = None
    contains: tuple[str, ...] = ()

    @property
    def id(self) -> str:
        return re.sub(r"[^a-z0-9]+", "-", f"{self.section} {self.what}".lower()).strip("-")[:60]


def run(case: Case, root: Path) -> None:
    """Call the loader the case names on the files in ``root``."""
    if case.load == "rig":
        load_rig(root / URDF, root / SETUP)
    elif case.load == "measurements":
        read_measurements(root / CSV, mybot_rig())
    else:
        rig = load_rig(root / URDF, root / SETUP) if (root / URDF).exists() else mybot_rig()
        check_identifiable(rig, read_measurements(root / CSV, rig))


# ------------------------------------------------------------------ writers
def rig_files(urdf: str | None = None, setup: str | None = None, line_of_text: str | None = None):
    """A writer of robot.urdf and robot.toml (MyBot's unless given); the error line is that of ``line_of_text``."""
    def write(root: Path) -> int | None:
        u, s = mybot_text()
        (root / URDF).write_text(u if urdf is None else urdf)
        (root / SETUP).write_text(s if setup is None else setup)
        if line_of_text is None:
            return None
        return line_of(urdf if urdf is not None else setup, line_of_text)
    return write


def csv_file(text: Callable[[], str] | str, line: int | None = None, raw: bytes | None = None):
    def write(root: Path) -> int | None:
        if raw is not None:
            (root / CSV).write_bytes(raw)
        else:
            (root / CSV).write_text(text() if callable(text) else text)
        return line
    return write


def urdf_edit(old: str, new: str, count: int = 1) -> str:
    u = mybot_text()[0]
    assert old in u, old
    return u.replace(old, new, count)


def setup_edit(old: str, new: str) -> str:
    s = mybot_text()[1]
    assert old in s, old
    return s.replace(old, new, 1)


MOUNT_SETUP = """[module]
mount = "link7"
xyz = [0.05, 0.0, 0.0]
rpy = [0.0, 0.0, 3.141592653589793]
lasers = ["l1", "l2", "l3"]
laser_rpy = [[-0.5235987755982988, 0.0, 0.0], [0.0, -0.5235987755982988, 0.0]]

[screen]
center = [0.3, -0.2]
size = [3.0, 3.0]
"""

DETACHED = re.sub(r'<joint name="lm".*?</joint>', "", mybot_text()[0], flags=re.S)


def _degrees_below_2pi() -> str:
    q = good_poses().q.copy()
    q[:, 2] = np.linspace(1.0, 6.0, len(q))  # j3 in degrees, all below 2π, limits [-0.17, 0.52] rad
    return with_q(q)


def _outside_limit() -> str:
    q = good_poses().q.copy()
    q[3, 2] = 1.0  # j3's upper limit is 0.52 rad
    return with_q(q)


def _unreachable_row() -> str:
    q = good_poses().q.copy()
    q[4, 0] = -np.pi  # j1 half a turn: the module faces away from the screen
    return with_q(q)


def _same_poses() -> str:
    q = np.tile(good_poses().q[0], (12, 1))
    q[:, 0] += np.linspace(-0.05, 0.05, 12)  # only j1 moves
    return with_q(q, mybot_rig().spots(q))


CASES = [
    # ---------------------------------------------------------------- URDF
    Case("URDF", "malformed XML (a tag not closed)", rig_files(urdf_edit('<link name="link2">', '<link name="link2"')),
         "rig", UrdfError, URDF, contains=("malformed XML",)),
    Case("URDF", "the file is empty", rig_files(urdf=""), "rig", UrdfError, URDF, contains=("empty",)),
    Case("URDF", "not a URDF (top element is not <robot>)", rig_files(urdf="<sdf version='1.6'><model/></sdf>"),
         "rig", UrdfError, URDF, contains=("<sdf>", "not <robot>")),
    Case("URDF", "an origin with two numbers", rig_files(urdf_edit('xyz="0.0 0.0 0.1"', 'xyz="0.0 0.1"'),
                                                         line_of_text='xyz="0.0 0.1"'),
         "rig", UrdfError, URDF, contains=("3 finite numbers",)),
    Case("URDF", "a joint names a link that does not exist", rig_files(
        urdf_edit('<parent link="link2"/>', '<parent link="link_2"/>'), line_of_text='<joint name="j3"'),
         "rig", UrdfError, URDF, contains=("'link_2'", "Did you mean 'link2'?")),
    Case("URDF", "no path from the root to the laser frame (module not attached)", rig_files(DETACHED), "rig",
         UrdfError, URDF, key="module.frame", contains=("no path from the root link 'screen' to 'laser_module'",)),
    Case("URDF", "a frame named in the setup does not exist", rig_files(
        setup=setup_edit('frame = "laser_module"', 'frame = "laser_modul"')), "rig", FrameNotFound, SETUP,
         key="module.frame", contains=("no frame named 'laser_modul'", "Did you mean 'laser_module'?",
                                       "links; list them with: grep -o '<link name=")),
    Case("URDF", "a laser named in the setup does not exist", rig_files(
        setup=setup_edit('lasers = ["l1", "l2", "l3"]', 'lasers = ["l1", "l2", "laser3"]')), "rig", FrameNotFound,
         SETUP, key="module.lasers", contains=("no frame named 'laser3'",)),
    Case("URDF", "a mimic joint on the chain", rig_files(
        urdf_edit('<joint name="j3" type="revolute">', '<joint name="j3" type="revolute"><mimic joint="j2"/>'),
        line_of_text='<joint name="j3"'), "rig", UrdfError, URDF, contains=("'j3' on the chain mimics 'j2'",)),
    Case("URDF", "a floating joint on the chain", rig_files(
        urdf_edit('name="j4" type="revolute"', 'name="j4" type="floating"'), line_of_text='<joint name="j4"'),
         "rig", UrdfError, URDF, contains=("'j4' on the chain is floating",)),
    Case("URDF", "a planar joint on the chain", rig_files(
        urdf_edit('name="j4" type="revolute"', 'name="j4" type="planar"'), line_of_text='<joint name="j4"'),
         "rig", UrdfError, URDF, contains=("'j4' on the chain is planar",)),
    Case("URDF", "an unknown joint type", rig_files(
        urdf_edit('name="j4" type="revolute"', 'name="j4" type="ball"'), line_of_text='<joint name="j4"'),
         "rig", UrdfError, URDF, contains=("unknown type 'ball'",)),
    Case("URDF", "a link that is the child of two joints", rig_files(
        urdf_edit('<child link="link4"/>', '<child link="link3"/>'), line_of_text='<joint name="j4"'),
         "rig", UrdfError, URDF, contains=("'link3' is the child of two joints",)),
    Case("URDF", "a zero joint axis", rig_files(urdf_edit('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>'),
                                                line_of_text='<joint name="j1"'),
         "rig", UrdfError, URDF, contains=("zero axis",)),
    Case("URDF", "the URDF file does not exist", lambda root: (root / SETUP).write_text(mybot_text()[1]) and None,
         "rig", UrdfError, URDF, contains=("does not exist",)),
    # ---------------------------------------------------------------- setup
    Case("setup", "an unknown key (a typo)", rig_files(setup=setup_edit("center =", "centre =")), "rig", SetupError,
         SETUP, key="screen.centre", contains=("unknown key 'screen.centre'", "Did you mean 'center'?")),
    Case("setup", "an unknown section", rig_files(setup=setup_edit("[noise]", "[noize]")), "rig", SetupError, SETUP,
         key="noize", contains=("Did you mean 'noise'?",)),
    Case("setup", "a wrong type (text where numbers are expected)", rig_files(
        setup=setup_edit("size = [3.0, 3.0]", 'size = "3 m"')), "rig", SetupError, SETUP, key="screen.size",
         contains=("must be a list of 2 numbers",)),
    Case("setup", "a wrong number of laser rotations", rig_files(setup=MOUNT_SETUP), "rig", SetupError, SETUP,
         key="module.laser_rpy", contains=("must hold 3 rotations", "not 2")),
    Case("setup", "a screen that no beam of the nominal robot can reach (screen.xyz in mm)", rig_files(
        setup=setup_edit("xyz = [0.0, 0.0, 0.0]", "xyz = [1000.0, 0.0, 0.0]")), "rig", SetupError, SETUP,
         key="screen", contains=("no beam of the nominal robot reaches the screen", "point away", "millimetres?")),
    Case("setup", "a screen that no beam can reach (beams land beside it)", rig_files(
        setup=setup_edit("center = [0.3, -0.2]", "center = [20.0, -0.2]")), "rig", SetupError, SETUP, key="screen",
         contains=("land outside the screen area", "while the area is y in [18.5, 21.5] m")),
    Case("setup", "not valid TOML", rig_files(setup=setup_edit("[screen]", "[screen")), "rig", SetupError, SETUP,
         contains=("not valid TOML",)),
    Case("setup", "an angle in degrees", rig_files(setup=setup_edit("rpy = [0.0, 0.0, 0.0]", "rpy = [0.0, 0.0, 90.0]")),
         "rig", SetupError, SETUP, key="screen.rpy", contains=("radians, not degrees",)),
    Case("setup", "a noise level in millimetres", rig_files(setup=setup_edit("half_width = 0.002", "half_width = 2.0")),
         "rig", SetupError, SETUP, key="noise.half_width", contains=("metres, not millimetres",)),
    Case("setup", "a missing [screen] section", rig_files(setup=mybot_text()[1].split("[screen]")[0]), "rig",
         SetupError, SETUP, key="screen", contains=("no [screen] section",)),
    Case("setup", "an unknown parameter name", rig_files(setup=setup_edit(
        'preset = "paper"', 'preset = "custom"\nestimate = ["j1.x", "j2.alfa"]')), "rig", SetupError, SETUP,
         key="parameters.estimate", contains=("'j2.alfa' is not a parameter", "Did you mean 'j2.alpha'?")),
    Case("setup", "a sampling range beyond the joint limits", rig_files(setup=mybot_text()[1].replace(
        "[sampling]", "[sampling]\nranges = { j3 = [-1.0, 1.0] }")), "rig", SetupError, SETUP,
         key="sampling.ranges.j3", contains=("beyond the URDF limits",)),
    Case("setup", "a limit margin that leaves nothing to sample", rig_files(setup=setup_edit(
        "min_limit_margin = 0.0", "min_limit_margin = 0.5")), "rig", SetupError, SETUP,
         key="sampling.min_limit_margin", contains=("leaves nothing",)),
    Case("setup", "the setup file does not exist", lambda root: (root / URDF).write_text(mybot_text()[0]) and None,
         "rig", SetupError, SETUP, contains=("does not exist",)),
    # ---------------------------------------------------------------- measurements
    Case("measurements", "an empty file", csv_file(""), "measurements", MeasurementFileError, CSV,
         contains=("empty", "The header must be: j1,j2")),
    Case("measurements", "a header but no poses", csv_file(lambda: "\n".join(csv_lines()[:2]) + "\n", line=2),
         "measurements", MeasurementFileError, CSV, contains=("header but no poses",)),
    Case("measurements", "truncated in the middle of a row",
         csv_file(lambda: "\n".join(csv_lines()[:6]) + "\n" + csv_lines()[6][:50], line=7), "measurements",
         MeasurementFileError, CSV, contains=("truncated", "cut off")),
    Case("measurements", "a row with an extra cell",
         csv_file(lambda: "\n".join(csv_lines()[:5] + [csv_lines()[5] + ",0.1"] + csv_lines()[6:]), line=6),
         "measurements", MeasurementFileError, CSV, contains=("too long",)),
    Case("measurements", "a duplicate header column", csv_file(lambda: "\n".join(csv_lines()).replace(
        "l2_y", "l1_y", 1), line=2), "measurements", MeasurementFileError, CSV, column=10,
         contains=("'l1_y' appears twice",)),
    Case("measurements", "a missing column", csv_file(
        lambda: "\n".join(l.rsplit(",", 1)[0] for l in csv_lines()[1:]), line=1), "measurements",
         MeasurementFileError, CSV, contains=("missing column l3_z",)),
    Case("measurements", "an unknown column", csv_file(lambda: "\n".join(csv_lines()).replace("j7", "joint7", 1),
                                                       line=2),
         "measurements", MeasurementFileError, CSV, column=7, contains=("unknown column 'joint7'",)),
    Case("measurements", "NaN in a cell", csv_file(lambda: "\n".join(
        csv_lines()[:4] + [replace_cell(csv_lines()[4], 8, "nan")] + csv_lines()[5:]), line=5), "measurements",
         MeasurementFileError, CSV, column="l1_z", contains=("'nan' is not a finite number",)),
    Case("measurements", "inf in a cell", csv_file(lambda: "\n".join(
        csv_lines()[:4] + [replace_cell(csv_lines()[4], 0, "-inf")] + csv_lines()[5:]), line=5), "measurements",
         MeasurementFileError, CSV, column="j1", contains=("'-inf' is not a finite number",)),
    Case("measurements", "text in a number cell", csv_file(lambda: "\n".join(
        csv_lines()[:3] + [replace_cell(csv_lines()[3], 1, "0.1O")] + csv_lines()[4:]), line=4), "measurements",
         MeasurementFileError, CSV, column="j2", contains=("'0.1O' is not a number",)),
    Case("measurements", "an empty cell", csv_file(lambda: "\n".join(
        csv_lines()[:3] + [replace_cell(csv_lines()[3], 12, "")] + csv_lines()[4:]), line=4), "measurements",
         MeasurementFileError, CSV, column="l3_z", contains=("the cell is empty",)),
    Case("measurements", "a joint value outside its limits", csv_file(_outside_limit, line=5), "measurements",
         MeasurementFileError, CSV, column="j3", contains=("outside the limits", "of joint 'j3'")),
    Case("measurements", "joint values in degrees (beyond ±2π)", csv_file(lambda: with_q(np.rad2deg(good_poses().q)),
                                                                       line=2),
         "measurements", MeasurementFileError, CSV, column="j1", contains=("looks like degrees",)),
    Case("measurements", "joint values in degrees (all below 2π)", csv_file(_degrees_below_2pi, line=2),
         "measurements", MeasurementFileError, CSV, column="j3", contains=("it looks like degrees",)),
    Case("measurements", "spots in millimetres", csv_file(lambda: with_q(good_poses().q, 1000 * good_poses().spots),
                                                          line=2),
         "measurements", MeasurementFileError, CSV, column="l1_y", contains=("look like millimetres",)),
    Case("measurements", "a duplicate row", csv_file(lambda: "\n".join(csv_lines() + [csv_lines()[4]]), line=11),
         "measurements", MeasurementFileError, CSV, contains=("repeats line 5",)),
    Case("measurements", "semicolons instead of commas", csv_file(lambda: "\n".join(csv_lines()).replace(",", ";"),
                                                                  line=2),
         "measurements", MeasurementFileError, CSV, contains=("separated by semicolons",)),
    Case("measurements", "no header line", csv_file(lambda: "\n".join(csv_lines()[2:]), line=1), "measurements",
         MeasurementFileError, CSV, contains=("header line is missing",)),
    Case("measurements", "not UTF-8 text", csv_file("", raw=b"j1,j2\n\xff\xfe0.1\n", line=2), "measurements",
         MeasurementFileError, CSV, contains=("not UTF-8",)),
    Case("measurements", "a pose whose nominal beams cannot reach the screen", csv_file(_unreachable_row, line=6),
         "measurements", MeasurementFileError, CSV, column="l1_y", contains=("cannot reach the screen",)),
    # ---------------------------------------------------------------- data
    Case("data", "fewer poses than ceil(p / 6)", csv_file(lambda: "\n".join(csv_lines()[:7])), "data",
         IdentifiabilityError, CSV, contains=("5 poses give 30 equations for 34 parameters", "at least 6 poses")),
    Case("data", "poses too alike: a rank-deficient Jacobian", csv_file(_same_poses), "data", IdentifiabilityError,
         CSV, contains=("cannot determine", "too alike")),
    Case("data", "parameters no pose can separate (the 'full' preset)", lambda root: (
        rig_files(setup=setup_edit('preset = "paper"', 'preset = "full"'))(root),
        csv_file(lambda: "\n".join(csv_lines()))(root)) and None, "data", IdentifiabilityError, CSV,
         contains=("cannot determine 14 of the 48", ": moves the spots like", "More poses will not help")),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_named(case: Case, tmp_path: Path):
    """Each bad input raises its own InputError subclass naming the file and the line, column or key."""
    line = case.write(tmp_path)
    with pytest.raises(case.error) as info:
        run(case, tmp_path)
    e = info.value
    assert isinstance(e, InputError)
    message = e.format()
    assert e.path is not None and e.path.name == case.file and str(e.path) in message
    if line is not None:
        assert e.line == line and f":{line}" in message
    if case.key is not None:
        assert e.key == case.key and f"key '{case.key}'" in message
    if case.column is not None:
        assert e.column == case.column
    for phrase in case.contains:
        assert phrase in message, (phrase, message)
    assert "\n" not in message.strip()


@pytest.mark.parametrize("load", ["rig", "measurements"])
def test_the_unmodified_inputs_load(load: str, tmp_path: Path):
    """The files the URDF, setup and measurement cases start from (MyBot's URDF and setup, eight measured poses)
    load through the same loaders without error: each case's error comes from its one change."""
    rig_files()(tmp_path)
    csv_file(lambda: "\n".join(csv_lines()) + "\n")(tmp_path)
    run(Case("control", "unmodified", lambda root: None, load, InputError, CSV), tmp_path)
    if load == "measurements":
        assert len(read_measurements(tmp_path / CSV, mybot_rig())) == 8


def test_missing_mesh_warns_and_loads(tmp_path: Path, caplog):
    """A URDF whose mesh file is missing loads, with one warning naming the file, and lists it."""
    text = urdf_edit('<cylinder radius="0.035" length="0.09"/>', '<mesh filename="package://mybot/meshes/j1.stl"/>')
    (tmp_path / URDF).write_text(text)
    with caplog.at_level(logging.WARNING):
        robot = load_robot(tmp_path / URDF)
    assert robot.missing_meshes == ("package://mybot/meshes/j1.stl",)
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "package://mybot/meshes/j1.stl" in warnings[0].getMessage()
    assert str(tmp_path / URDF) in warnings[0].getMessage()


def test_robot_without_name_loads_with_warning(tmp_path: Path, caplog):
    """A <robot> without a name (as some exporters write) loads under the file's stem, with a warning."""
    (tmp_path / URDF).write_text(urdf_edit('<robot name="mybot">', "<robot>"))
    with caplog.at_level(logging.WARNING):
        robot = load_robot(tmp_path / URDF)
    assert robot.name == "robot" and len(robot.joints) == 11
    assert any("no 'name' attribute" in r.getMessage() for r in caplog.records)


def test_present_mesh_does_not_warn(tmp_path: Path, caplog):
    """A mesh file that exists beside the URDF (package:// resolved upwards) gives no warning."""
    (tmp_path / "mybot" / "meshes").mkdir(parents=True)
    (tmp_path / "mybot" / "meshes" / "j1.stl").write_bytes(b"solid j1\nendsolid j1\n")
    (tmp_path / "mybot" / "urdf").mkdir()
    text = urdf_edit('<cylinder radius="0.035" length="0.09"/>', '<mesh filename="package://mybot/meshes/j1.stl"/>')
    (tmp_path / "mybot" / "urdf" / URDF).write_text(text)
    with caplog.at_level(logging.WARNING):
        robot = load_robot(tmp_path / "mybot" / "urdf" / URDF)
    assert robot.missing_meshes == ()
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


# ---------------------------------------------------------------- the CLI
RIG_CASES = [c for c in CASES if c.load == "rig"]


@pytest.mark.parametrize("case", RIG_CASES, ids=[c.id for c in RIG_CASES])
def test_cli_exit_code_2_and_message(case: Case, tmp_path: Path):
    """`calib simulate` on each bad URDF or setup exits with 2 and a one-line message naming the file, no traceback."""
    from typer.testing import CliRunner

    from calib.cli import app

    case.write(tmp_path)
    result = CliRunner().invoke(app, ["simulate", "--urdf", str(tmp_path / URDF), "--setup", str(tmp_path / SETUP),
                                      "--poses", "5", "--out", str(tmp_path / "out.csv")])
    assert result.exit_code == 2, result.output
    out = result.output
    assert "Traceback" not in out and out.startswith("error: ")
    assert case.file in out
    assert not (tmp_path / "out.csv").exists()


def test_cli_debug_shows_the_exception(tmp_path: Path):
    """With --debug the error propagates (a traceback) instead of the short message."""
    from typer.testing import CliRunner

    from calib.cli import app

    CASES[0].write(tmp_path)
    result = CliRunner().invoke(app, ["--debug", "simulate", "--urdf", str(tmp_path / URDF), "--setup",
                                      str(tmp_path / SETUP), "--out", str(tmp_path / "out.csv")])
    assert result.exit_code != 0 and isinstance(result.exception, UrdfError)


FILE_CASES = [c for c in CASES if c.load in ("measurements", "data")]


@pytest.mark.parametrize("case", FILE_CASES, ids=[c.id for c in FILE_CASES])
def test_cli_run_measurements_exit_code_2(case: Case, tmp_path: Path):
    """`calib run --measurements` on each bad measurement file or undeterminable data exits 2, names the file,
    shows no traceback and writes no output."""
    from typer.testing import CliRunner

    from calib.cli import app

    case.write(tmp_path)
    rig_args = ["--urdf", str(tmp_path / URDF), "--setup", str(tmp_path / SETUP)] if (tmp_path / URDF).exists() else []
    out = tmp_path / "results"
    result = CliRunner().invoke(app, ["run", *rig_args, "--measurements", str(tmp_path / CSV), "--test-fraction", "0",
                                      "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and result.output.startswith("error: ")
    assert CSV in result.output
    for phrase in case.contains:
        assert phrase in " ".join(result.output.split()), phrase
    assert not out.exists()
