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
from calib.images.poses import read_pose_images
from calib.model.bundled import example_robot_data_dir, mybot_urdf, robots_dir
from calib.errors import (FrameNotFound, IdentifiabilityError, InputError, MeasurementFileError, SetupError,
                          UrdfError)
from calib.measurements.dataset import MeasurementSet, read_measurements
from calib.measurements.kinds.laser_screen import laser_screen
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
        load: ``rig`` (load_rig of robot.urdf + robot.toml), ``instrument`` (the laser module and screen of
            that rig, :func:`~calib.measurements.kinds.laser_screen.laser_screen`), ``measurements``
            (read_measurements of poses.csv for MyBot), ``data`` (read
            poses.csv, then check_identifiable), ``images`` (read_pose_images
            of img/poses.csv for MyBot) or ``cli`` (the command ``argv``, with
            ``{root}`` the folder and ``{robots}`` the shipped robots).
        error: The exception class expected.
        file: The file the message must name.
        key: The setup key the message must name, if any.
        column: The column the error must carry, if any.
        contains: Phrases the message must contain.
        argv: The command line of a ``cli`` case.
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
    argv: tuple[str, ...] = ()

    @property
    def id(self) -> str:
        return re.sub(r"[^a-z0-9]+", "-", f"{self.section} {self.what}".lower()).strip("-")[:60]


def run(case: Case, root: Path) -> None:
    """Call the loader the case names on the files in ``root``."""
    if case.load == "rig":
        load_rig(root / URDF, root / SETUP)
    elif case.load == "instrument":
        laser_screen(load_rig(root / URDF, root / SETUP))
    elif case.load == "measurements":
        read_measurements(root / CSV, mybot_rig())
    elif case.load == "images":
        read_pose_images(root / "img", mybot_rig().joint_names, mybot_rig().frame_names)
    elif case.load == "cli":
        from typer.testing import CliRunner

        from calib.cli import app

        result = CliRunner().invoke(app, ["--debug", *cli_args(case, root)])
        if result.exception is not None and not isinstance(result.exception, SystemExit):
            raise result.exception
    else:
        rig = load_rig(root / URDF, root / SETUP) if (root / URDF).exists() else mybot_rig()
        check_identifiable(rig, read_measurements(root / CSV, rig))


def cli_args(case: Case, root: Path) -> list[str]:
    """The command line of a ``cli`` case in the folder ``root``."""
    return [a.format(root=root, robots=robots_dir(), erd=example_robot_data_dir()) for a in case.argv]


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
    return with_q(q, laser_screen(mybot_rig()).spots(q))


MUKCA = "mukca"
"""The MUKCa copy a case writes: two placements (p1, p2) of the shipped Panda data, 12 poses per hole file."""
PANDA_URDF = "{robots}/mukca_panda/mukca_panda.urdf"
UR10_URDF = "{erd}/ur_description/urdf/ur10_robot.urdf"
TEST_DATA = Path(__file__).resolve().parent / "data"
SOCKETS_RUN = ("run", "--urdf", PANDA_URDF, "--setup", "{root}/sockets.toml", "--measurements", "{root}/sockets.csv",
               "--out", "{root}/out")


def _hole_lines(placement: str = "backleft", hole: int = 0) -> list[str]:
    return (robots_dir() / "mukca_panda" / "panda_3" / placement / f"hole_{hole}.csv").read_text().splitlines()[:12]


def mukca_folder(change: Callable[[Path], None] | None = None, line: int | None = None):
    """A writer of a two-placement MUKCa folder, then ``change(folder)``; the error line is ``line``."""
    def write(root: Path) -> int | None:
        for placement in ("p1", "p2"):
            (root / MUKCA / placement).mkdir(parents=True)
            for hole in (0, 1):
                (root / MUKCA / placement / f"hole_{hole}.csv").write_text("\n".join(_hole_lines("backleft", hole)) + "\n")
        if change is not None:
            change(root / MUKCA)
        return line
    return write


def _bytes_in_line(raw: bytes, line: int = 3):
    """A change that puts ``raw`` at the start of line ``line`` of p2/hole_1.csv."""
    def change(folder: Path) -> None:
        path = folder / "p2" / "hole_1.csv"
        lines = path.read_bytes().split(b"\n")
        lines[line - 1] = raw + lines[line - 1]
        path.write_bytes(b"\n".join(lines))
    return change


@lru_cache(maxsize=None)
def sockets_csv() -> str:
    from calib.measurements.mukca import read_mukca

    return read_mukca(robots_dir() / "mukca_panda" / "panda_3").of_placements(["backleft", "frontright"]).to_csv()


def sockets_files(old: str, new: str):
    """A writer of sockets.csv (two MUKCa placements) and sockets.toml (the shipped setup with ``old`` -> ``new``)."""
    def write(root: Path) -> None:
        text = (robots_dir() / "mukca_panda" / "mukca_panda.toml").read_text()
        assert old in text, old
        (root / "sockets.toml").write_text(text.replace(old, new))
        (root / "sockets.csv").write_text(sockets_csv())
    return write


@lru_cache(maxsize=None)
def ur10_rig(setup: str):
    path = robots_dir() / "ur10_points" / "ur10_points.toml" if setup == "ur10_points" else TEST_DATA / f"{setup}.toml"
    return load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf", path)


def _ur10_q(n: int, seed: int) -> np.ndarray:
    lo, hi = ur10_rig("ur10_poses").sampling_ranges.T
    return np.random.default_rng(seed).uniform(lo, hi, (n, len(lo)))


def points_in_mm(root: Path) -> None:
    """A UR10 tracker file (60 poses, one marker) with every marker column in millimetres."""
    from calib.measurements.kinds import points
    from calib.model.transforms import xyz_rpy_matrix

    rig = ur10_rig("ur10_points")
    data = points.simulate(rig, _ur10_q(60, 3), np.zeros(len(rig.parameters)),
                           xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0]), np.array([[0.03, -0.02, 0.08]]),
                           np.random.default_rng(3))
    (root / "points.csv").write_text(points.PointSet(data.joint_names, data.markers, data.q, 1000 * data.points).to_csv())


def poses_in_mm(root: Path) -> None:
    """A UR10 rigid-body file (40 poses) with the positions in millimetres."""
    from calib.measurements.kinds import poses
    from calib.model.transforms import xyz_rpy_matrix

    rig = ur10_rig("ur10_poses")
    data = poses.simulate(rig, _ur10_q(40, 4), np.zeros(len(rig.parameters)),
                          xyz_rpy_matrix([1.5, -0.4, 0.2], [0.1, 0.5, -1.0]),
                          xyz_rpy_matrix([0.01, 0.02, 0.05], [0.3, -0.1, 0.7]), np.random.default_rng(4))
    mm = data.poses.copy()
    mm[:, :3, 3] *= 1000
    (root / "poses_mm.csv").write_text(poses.PoseSet(data.joint_names, data.q, mm).to_csv())


def plane_unseen_label(root: Path) -> int:
    """plane.csv on the table and the wall (60 poses) and held_out.csv: 4 poses on a 'ceiling'; returns its line."""
    from calib.measurements.kinds import plane

    rig = ur10_rig("ur10_plane")
    planes = {"table": (np.array([0.0, 0.0, 1.0]), 0.1), "wall": (np.array([1.0, 0.0, 0.0]), 0.6)}
    labels = np.array(["table", "wall"])[np.arange(80) % 2]
    data = plane.simulate(rig, _ur10_q(80, 5), np.zeros(len(rig.parameters)), np.array([0.0, 0.0, 0.1]), planes,
                          labels, np.random.default_rng(5))
    (root / "plane.csv").write_text(data.to_csv())
    held = data.subset(np.arange(4))
    (root / "held_out.csv").write_text(plane.PlaneSet(held.joint_names, held.q, np.array(["ceiling"] * 4)).to_csv())
    return 2  # the first row, after the header


def image_folder(rows: Callable[[list[str]], list[str]], line: int | None):
    """A writer of img/ (three image files, any bytes: only their names are read) and img/poses.csv whose data
    rows are ``rows(three good rows)``; the error line is ``line``."""
    def write(root: Path) -> int:
        (root / "img").mkdir()
        q = good_poses().q
        good = []
        for i in range(3):
            (root / "img" / f"{i:04d}.png").write_bytes(b"not read")
            good.append(",".join([f"{i:04d}.png", *(repr(float(v)) for v in q[i])]))
        (root / "img" / "poses.csv").write_text("\n".join(["image," + ",".join(mybot_rig().joint_names),
                                                            *rows(good)]) + "\n")
        return line
    return write


def _other_joints(row: str) -> str:
    cells = row.split(",")
    cells[1] = repr(float(cells[1]) + 0.1)
    return ",".join(cells)


def a_file(name: str, folder: str | None = None):
    """A writer of one file ``name`` (under ``folder``) in the folder."""
    def write(root: Path) -> None:
        where = root / folder if folder else root
        where.mkdir(parents=True, exist_ok=True)
        (where / name).write_text("a file the user keeps\n")
    return write


def _mybot_pair(root: Path) -> None:
    u, setup = mybot_text()
    (root / URDF).write_text(u)
    (root / SETUP).write_text(setup)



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
        setup=setup_edit("xyz = [0.0, 0.0, 0.0]", "xyz = [1000.0, 0.0, 0.0]")), "instrument", SetupError, SETUP,
         key="screen", contains=("no beam of the nominal robot reaches the screen", "point away", "millimetres?")),
    Case("setup", "a screen that no beam can reach (beams land beside it)", rig_files(
        setup=setup_edit("center = [0.3, -0.2]", "center = [20.0, -0.2]")), "instrument", SetupError, SETUP, key="screen",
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
    # ---------------------------------------------------------------- import (calib import mukca)
    Case("import", "--out names an input hole file (even with --force)", mukca_folder(), "cli", InputError,
         "hole_0.csv", contains=("refusing to overwrite an input file",),
         argv=("import", "mukca", "{root}/mukca", "--out", "{root}/mukca/p1/hole_0.csv", "--force")),
    Case("import", "a hole file that is not UTF-8", mukca_folder(_bytes_in_line(b"\xff\xfe"), line=3), "cli",
         MeasurementFileError, "hole_1.csv", contains=("not UTF-8",),
         argv=("import", "mukca", "{root}/mukca", "--out", "{root}/s.csv")),
    Case("import", "a hole file holding binary bytes (NUL)", mukca_folder(_bytes_in_line(b"\x00\x01"), line=3), "cli",
         MeasurementFileError, "hole_1.csv", contains=("binary data",),
         argv=("import", "mukca", "{root}/mukca", "--out", "{root}/s.csv")),
    Case("import", "a placement folder without hole_1.csv", mukca_folder(lambda f: (f / "p2" / "hole_1.csv").unlink()),
         "cli", MeasurementFileError, "p2", contains=("placement 'p2' has hole_0.csv but no hole_1.csv",),
         argv=("import", "mukca", "{root}/mukca", "--out", "{root}/s.csv")),
    # ---------------------------------------------------------------- setup of the other kinds
    Case("setup", "sockets: distances is a number, not a list", sockets_files(
        'distances = [["0", "1", 0.050]]', "distances = 0.05"), "cli", SetupError, "sockets.toml",
         key="measurement.distances", contains=("must be a list",),
         argv=SOCKETS_RUN),
    Case("setup", "sockets: a distance to a socket that no pose is in", sockets_files(
        'distances = [["0", "1", 0.050]]', 'distances = [["0", "2", 0.05]]'), "cli", SetupError, "sockets.toml",
         key="measurement.distances", contains=("names socket '2'", "The data's sockets: 0, 1"), argv=SOCKETS_RUN),
    Case("setup", "a measurement kind that does not exist (one letter off)", sockets_files(
        'kind = "sockets"', 'kind = "socket"'), "cli", SetupError, "sockets.toml",
         key="measurement.kind", contains=("must be one of", "Did you mean 'sockets'"), argv=SOCKETS_RUN),
    Case("setup", "sockets: a distance in millimetres", sockets_files(
        'distances = [["0", "1", 0.050]]', 'distances = [["0", "1", 50]]'), "cli", SetupError, "sockets.toml",
         key="measurement.distances", contains=("looks like millimetres",), argv=SOCKETS_RUN),
    # ---------------------------------------------------------------- files of the other kinds
    Case("measurements", "points: marker positions in millimetres", points_in_mm, "cli", MeasurementFileError,
         "points.csv", column="m1_x", contains=("look like millimetres",),
         argv=("run", "--urdf", UR10_URDF, "--setup", "{robots}/ur10_points/ur10_points.toml", "--measurements",
               "{root}/points.csv", "--out", "{root}/out")),
    Case("measurements", "poses: positions in millimetres", poses_in_mm, "cli", MeasurementFileError, "poses_mm.csv",
         column="x", contains=("look like millimetres",),
         argv=("run", "--urdf", UR10_URDF, "--setup", str(TEST_DATA / "ur10_poses.toml"), "--measurements",
               "{root}/poses_mm.csv", "--out", "{root}/out")),
    Case("measurements", "plane: a --test plane that the calibration file does not have (checked before the fit)",
         plane_unseen_label, "cli", MeasurementFileError, "held_out.csv", column="plane",
         contains=("plane 'ceiling' is not a plane of the calibration file (its planes: table, wall)",),
         argv=("run", "--urdf", UR10_URDF, "--setup", str(TEST_DATA / "ur10_plane.toml"), "--measurements",
               "{root}/plane.csv", "--test", "{root}/held_out.csv", "--out", "{root}/out")),
    # ---------------------------------------------------------------- images (poses.csv of calib spots)
    Case("images", "two rows name the same image with different joints",
         image_folder(lambda good: [*good, _other_joints(good[1])], line=5), "images", InputError, "poses.csv",
         column="image", contains=("image '0001.png' is also named on line 3, with other joint values",)),
    Case("images", "a repeated row", image_folder(lambda good: [*good, good[0]], line=5), "images", InputError,
         "poses.csv", contains=("the row repeats line 2",)),
    # ---------------------------------------------------------------- outputs
    Case("outputs", "--out under a file (a_file.txt/sub)", a_file("a_file.txt"), "cli", InputError, "a_file.txt",
         contains=("cannot be created: this path is a file",), argv=("run", "--out", "{root}/a_file.txt/sub")),
    Case("outputs", "--out is an existing file", a_file("a_file.txt"), "cli", InputError, "a_file.txt",
         contains=("is a file, not a folder",), argv=("run", "--out", "{root}/a_file.txt")),
    Case("outputs", "--out in a folder where nothing can be created (/proc)", lambda root: None, "cli", InputError,
         "calib-out", contains=("cannot be written: creating a file in /proc fails",),
         argv=("run", "--out", "/proc/calib-out")),
    Case("outputs", "simulate --out names the setup beside the URDF (even with --force)", _mybot_pair, "cli",
         InputError, SETUP, contains=("refusing to overwrite an input file",),
         argv=("simulate", "--urdf", "{root}/" + URDF, "--out", "{root}/" + SETUP, "--force")),
    Case("outputs", "spots --out names the image folder's poses.csv (even with --force)",
         image_folder(lambda good: good, line=None), "cli", InputError, "poses.csv",
         contains=("refusing to overwrite an input file",),
         argv=("spots", "--images", "{root}/img", "--out", "{root}/img/poses.csv", "--force")),
    Case("outputs", "camera --out names one of its images (even with --force)", a_file("b.png", "boards"), "cli",
         InputError, "b.png", contains=("refusing to overwrite an input file",),
         argv=("camera", "--images", "{root}/boards", "--board", "9x6", "--square", "0.03", "--out",
               "{root}/boards/b.png", "--force")),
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


COMMAND_CASES = [c for c in CASES if c.load in ("cli", "images")]


def _snapshot(root: Path) -> dict[str, bytes]:
    """Every file under ``root``: relative path -> bytes."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("case", COMMAND_CASES, ids=[c.id for c in COMMAND_CASES])
def test_command_cases_exit_2_and_leave_the_folder_as_it_was(case: Case, tmp_path: Path):
    """Each command-line case (images: through `calib spots`) exits 2 with one message naming the file, no
    traceback, and leaves every file as it was: no input overwritten, no output, no temporary file."""
    from typer.testing import CliRunner

    from calib.cli import app

    case.write(tmp_path)
    before = _snapshot(tmp_path)
    argv = cli_args(case, tmp_path) if case.load == "cli" else [
        "spots", "--setup", str(TEST_DATA / "camera_small.toml"), "--images", str(tmp_path / "img"), "--out",
        str(tmp_path / "s.csv")]
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 2, result.output
    assert "error: " in result.output and "Traceback" not in result.output, result.output
    assert case.file in result.output.replace("\n", "")  # rich wraps long paths
    assert _snapshot(tmp_path) == before
