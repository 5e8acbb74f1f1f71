"""A measurement file of another kind than the setup's is named as such, through the kinds' registry."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.errors import MeasurementFileError
from calib.measurements.kinds import KINDS, layout_of, read_data
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir, mybot_urdf
from calib.model.rig import load_rig
from calib.model.urdf import load_robot

ROOT = Path(__file__).parent
GOLDEN = ROOT / "data" / "simulate_golden"
UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
WRITTEN = {  # kind: (the URDF, the file `calib simulate` wrote for it: tests/test_simulate_golden.py)
    "spots": (mybot_urdf(), GOLDEN / "spots.csv"), "sockets": (mukca_panda_dir() / "mukca_panda.urdf",
                                                               GOLDEN / "sockets.csv"),
    "points": (UR10, GOLDEN / "points.csv"), "plane": (UR10, GOLDEN / "plane.csv"), "poses": (UR10, GOLDEN / "poses.csv"),
    "flush": (UR10, GOLDEN / "flush.csv"),
}
UR10_SETUPS = {"points": ROOT.parent / "robots/ur10_points/ur10_points.toml", "plane": ROOT / "data/ur10_plane.toml",
               "poses": ROOT / "data/ur10_poses.toml", "flush": GOLDEN / "flush.toml"}
UR10_JOINTS = "shoulder_pan_joint,shoulder_lift_joint,elbow_joint,wrist_1_joint,wrist_2_joint,wrist_3_joint"


def _columns(kind: str) -> list[str]:
    """The columns of the kind's written file besides its robot's joints."""
    urdf, path = WRITTEN[kind]
    header = next(line for line in path.read_text().splitlines() if line and not line.startswith("#"))
    return [name for name in header.split(",") if name not in load_robot(urdf).joints]


@pytest.mark.parametrize("kind", list(KINDS))
def test_each_kind_knows_its_own_file(kind):
    """Every kind's layout is the header its own writer produced, and no other kind's but a kind of equal layout."""
    assert set(WRITTEN) == set(KINDS)  # a new kind gets a row here
    columns = _columns(kind)
    assert layout_of(KINDS[kind]).matches(columns)
    for other, module in KINDS.items():
        assert layout_of(module).matches(columns) == (layout_of(module) == layout_of(KINDS[kind])), other


@pytest.fixture(scope="module")
def ur10_setups(tmp_path_factory):
    """kind -> a UR10 setup of that kind (sockets: one written here), and a UR10 sockets file."""
    folder = tmp_path_factory.mktemp("ur10")
    (folder / "sockets.toml").write_text('[measurement]\nkind = "sockets"\npoint_link = "tool0"\n')
    (folder / "sockets.csv").write_text(f"{UR10_JOINTS},placement,socket\n0.1,0.2,0.3,0.1,0.2,0.3,p1,0\n")
    return {**UR10_SETUPS, "sockets": folder / "sockets.toml"}, folder / "sockets.csv"


PAIRS = [(setup, data) for setup in ("points", "plane", "poses", "flush", "sockets")
         for data in ("points", "plane", "poses", "flush", "sockets") if {setup, data} != {"plane", "flush"} and setup != data]


@pytest.mark.parametrize("setup, data", PAIRS)
def test_a_file_of_another_kind_is_named_as_such(ur10_setups, setup, data):
    setups, sockets_file = ur10_setups
    path = sockets_file if data == "sockets" else WRITTEN[data][1]
    with pytest.raises(MeasurementFileError) as err:
        read_data(path, load_rig(UR10, setups[setup]))
    like = "a `plane` or `flush` file" if data in ("plane", "flush") else f"a `{data}` file"
    assert f"the file looks like {like}" in err.value.message
    assert f"but the setup's [measurement] is kind `{setup}`" in err.value.message
    assert err.value.path == path and isinstance(err.value.line, int)


def test_a_file_of_its_own_kind_keeps_its_own_message(tmp_path):
    """A points file with another marker than the setup's is a points file: the reader's own message stays."""
    path = tmp_path / "m2.csv"
    path.write_text(WRITTEN["points"][1].read_text().replace("m1_", "m2_"))
    with pytest.raises(MeasurementFileError, match="unknown column 'm2_x'") as err:
        read_data(path, load_rig(UR10, UR10_SETUPS["points"]))
    assert "looks like" not in str(err.value)


def test_cli_names_the_set_and_exits_2(tmp_path):
    """With named sets the message names the set and its table; the CLI exits 2 without a traceback."""
    setup = tmp_path / "two.toml"
    setup.write_text(UR10_SETUPS["points"].read_text().replace("[measurement]", "[measurement.tracker]"))
    result = CliRunner().invoke(app, ["run", "--urdf", str(UR10), "--setup", str(setup), "--measurements",
                                      f"tracker={WRITTEN['plane'][1]}", "--out", str(tmp_path / "out")],
                                env={"COLUMNS": "400"})
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert (f"{WRITTEN['plane'][1]}:3: the file looks like a `plane` or `flush` file (<joints>,plane), but the "
            "setup's measurement `tracker` ([measurement.tracker]) is kind `points`") in text, text
    assert "Traceback" not in result.output
