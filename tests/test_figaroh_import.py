"""`calib import figaroh`: FIGAROH's mocap-point and table-contact files (tests/data/figaroh_*, Apache-2.0)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from calib.cli import app
from calib.measurements.figaroh import read_figaroh

DATA = Path(__file__).parent / "data"
TIAGO = DATA / "figaroh_tiago" / "qualisys_2021-11-30_static_postures.csv"
TALOS = DATA / "figaroh_talos" / "left_train.csv"


def _numbers(path: Path) -> tuple[list[str], np.ndarray]:
    lines = [line for line in path.read_text().splitlines() if line and not line.startswith("#")]
    return lines[0].split(","), np.array([[float(v) for v in line.split(",")] for line in lines[1:]])


def test_mocap_marker_bl_is_the_shipped_points_file(tmp_path):
    """--markers bl gives exactly tiago_train_bl.csv (the README's conversion): same header, same numbers."""
    out = tmp_path / "bl.csv"
    result = CliRunner().invoke(app, ["import", "figaroh", str(TIAGO), "--out", str(out), "--markers", "bl"])
    assert result.exit_code == 0, result.output
    assert "kind = \"points\"" in result.output and "marker_std_mm" in result.output  # starter setup, skipped
    ours, theirs = _numbers(out), _numbers(DATA / "figaroh_tiago" / "tiago_train_bl.csv")
    assert ours[0] == theirs[0] and np.array_equal(ours[1], theirs[1])


def test_mocap_all_markers():
    """Without --markers the four markers are kept as m1..m4, in the tracker frame."""
    table = read_figaroh(TIAGO)
    assert table.layout == "points" and table.markers == ("m1", "m2", "m3", "m4") and table.points.shape == (37, 4, 3)
    assert table.joint_names[0] == "torso_lift_joint" and len(table.joint_names) == 8


def test_table_contact_layout(tmp_path):
    """The five leading fields give the plane 'table' and the posture; the 32 joints follow the header's order."""
    table = read_figaroh(TALOS)
    assert table.layout == "flush" and set(table.plane) == {"table"} and len(table.q) == 21
    assert len(table.joint_names) == 32 and table.posture[0] == "contact_21" and table.effector == "talos/left_gripper"
    out = tmp_path / "left.csv"
    result = CliRunner().invoke(app, ["import", "figaroh", str(TALOS), "--out", str(out)])
    assert result.exit_code == 0 and "kind = \"flush\"" in result.output and "[chain]" in result.output
    header, _ = _numbers_header(out)
    assert header[-1] == "plane" and header[0] == "arm_left_1_joint"


def _numbers_header(path: Path):
    lines = [line for line in path.read_text().splitlines() if line and not line.startswith("#")]
    return lines[0].split(","), lines[1:]


def test_other_files_exit_2_and_write_nothing(tmp_path):
    """A CSV of neither layout is refused naming the file; nothing is written."""
    bad = tmp_path / "other.csv"
    bad.write_text("a,b,c\n1,2,3\n")
    out = tmp_path / "x.csv"
    result = CliRunner().invoke(app, ["import", "figaroh", str(bad), "--out", str(out)])
    assert result.exit_code == 2 and "other.csv" in result.output and "layouts" in result.output
    assert not out.exists()
