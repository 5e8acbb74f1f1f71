"""Nothing is lost: atomic writes, inputs never overwritten, outputs only with
--force, and an interrupted write leaves the old file and no debris."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from typer.testing import CliRunner

import calib.files as cio
from calib.cli import app
from calib.model.bundled import mybot_urdf
from calib.errors import InputError
from calib.files import OutputError, OutputExists, atomic_write, atomic_write_all, check_writable


def debris(folder: Path) -> list[Path]:
    """Temporary files atomic_write may have left."""
    return sorted(folder.glob(".*.tmp"))


def umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_writes_new_file_with_usual_permissions(tmp_path):
    """A new output holds the data and gets 0o666 & ~umask, not mkstemp's private 0o600."""
    path = atomic_write(tmp_path / "out.urdf", "<robot/>\n")
    assert path.read_text() == "<robot/>\n"
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask()
    assert debris(tmp_path) == []


def test_overwrite_keeps_permissions(tmp_path):
    """Overwriting with force replaces the content and keeps the old file's permissions."""
    path = tmp_path / "out.csv"
    path.write_text("old")
    path.chmod(0o640)
    atomic_write(path, b"new", force=True)
    assert path.read_text() == "new" and path.stat().st_mode & 0o777 == 0o640


def test_existing_output_needs_force(tmp_path):
    """An existing output is not touched without force; the message names it and says --force."""
    path = tmp_path / "out.csv"
    path.write_text("old")
    with pytest.raises(OutputExists) as e:
        atomic_write(path, "new")
    assert path.read_text() == "old"
    assert str(path) in e.value.format() and "--force" in e.value.format()


def test_input_never_overwritten_even_with_force(tmp_path):
    """An output path that is an input (by any spelling) is refused, even with force."""
    source = tmp_path / "robot.urdf"
    source.write_text("<robot/>")
    other_spelling = tmp_path / "sub" / ".." / "robot.urdf"
    (tmp_path / "sub").mkdir()
    with pytest.raises(InputError, match="refusing to overwrite an input file"):
        atomic_write(other_spelling, "x", force=True, inputs=[source])
    assert source.read_text() == "<robot/>"


@pytest.mark.parametrize("failure", [KeyboardInterrupt, OSError(28, "No space left on device")],
                         ids=["ctrl-c", "disk-full"])
def test_interrupted_write_leaves_old_file_and_no_debris(tmp_path, monkeypatch, failure):
    """A Ctrl-C or an I/O error between writing and renaming leaves the old file intact and no temporary file."""
    path = tmp_path / "robot.calibrated.urdf"
    path.write_text("old complete file")

    def fail(fd):
        raise failure

    monkeypatch.setattr(cio.os, "fsync", fail)
    expected = KeyboardInterrupt if failure is KeyboardInterrupt else OutputError
    with pytest.raises(expected):
        atomic_write(path, "x" * 1_000_000, force=True)
    assert path.read_text() == "old complete file"
    assert debris(tmp_path) == []


def test_write_all_is_all_or_nothing(tmp_path, monkeypatch):
    """When the second of two outputs fails to write, neither destination changes."""
    a, b = tmp_path / "a.urdf", tmp_path / "b.json"
    a.write_text("old a")
    b.write_text("old b")
    real = cio._write_temp
    calls = []

    def second_fails(path, data):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(5, "Input/output error")
        return real(path, data)

    monkeypatch.setattr(cio, "_write_temp", second_fails)
    with pytest.raises(OutputError) as e:
        atomic_write_all({a: "new a", b: "new b"}, force=True)
    assert (a.read_text(), b.read_text()) == ("old a", "old b")
    assert debris(tmp_path) == [] and str(b) in e.value.format()


def test_ctrl_c_during_renames_waits_for_the_last(tmp_path, monkeypatch):
    """A Ctrl-C arriving while the outputs are being renamed takes effect only after all are in place."""
    a, b = tmp_path / "a.urdf", tmp_path / "b.json"
    real = os.replace

    def replace_then_interrupt(src, dst):
        real(src, dst)
        if Path(dst) == a:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(cio.os, "replace", replace_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_all({a: "new a", b: "new b"})
    assert (a.read_text(), b.read_text()) == ("new a", "new b")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_bad_output_locations(tmp_path):
    """A folder as output, a missing folder and the same file named twice are refused by name."""
    with pytest.raises(OutputError, match="is a folder"):
        check_writable(tmp_path)
    with pytest.raises(OutputError, match="folder does not exist") as e:
        check_writable(tmp_path / "nope" / "out.csv")
    assert str(tmp_path / "nope") in e.value.format()
    (tmp_path / "sub").mkdir()
    with pytest.raises(OutputError, match="named twice"):
        atomic_write_all({tmp_path / "x": "1", tmp_path / "sub" / ".." / "x": "2"})


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_read_only_folder(tmp_path):
    """A folder without write permission is refused before any work."""
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="not writable"):
            check_writable(folder / "out.csv")
    finally:
        folder.chmod(0o755)


# ---------------------------------------------------------------- through `calib simulate`
@pytest.fixture
def robot_copy(tmp_path):
    """MyBot's URDF and setup copied into a scratch folder."""
    urdf = tmp_path / "mybot.urdf"
    urdf.write_text(mybot_urdf().read_text())
    (tmp_path / "mybot.toml").write_text(mybot_urdf().with_suffix(".toml").read_text())
    return urdf


def simulate(*args: str):
    return CliRunner().invoke(app, ["simulate", "--poses", "8", *args])


def test_cli_force_semantics(robot_copy, tmp_path):
    """`calib simulate` writes once, refuses to overwrite (exit 2, file unchanged), and overwrites with --force."""
    out = tmp_path / "data.csv"
    first = simulate("--urdf", str(robot_copy), "--out", str(out), "--seed", "1")
    assert first.exit_code == 0, first.output
    before = out.read_text(), out.with_suffix(".truth.json").read_text()
    again = simulate("--urdf", str(robot_copy), "--out", str(out), "--seed", "2")
    assert again.exit_code == 2 and str(out) in again.output and "--force" in again.output
    assert (out.read_text(), out.with_suffix(".truth.json").read_text()) == before
    forced = simulate("--urdf", str(robot_copy), "--out", str(out), "--seed", "2", "--force")
    assert forced.exit_code == 0 and out.read_text() != before[0]
    assert debris(tmp_path) == []


def test_cli_never_overwrites_an_input(robot_copy):
    """`calib simulate --out <the URDF> --force` exits 2 and leaves the URDF as it was."""
    text = robot_copy.read_text()
    result = simulate("--urdf", str(robot_copy), "--out", str(robot_copy), "--force")
    assert result.exit_code == 2 and "refusing to overwrite an input file" in result.output
    assert robot_copy.read_text() == text


def test_cli_ctrl_c_writes_nothing(robot_copy, tmp_path, monkeypatch):
    """A Ctrl-C during the simulation exits 130 and leaves no output and no temporary file."""
    import calib.measurements.simulated

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(calib.measurements.simulated, "simulate_data", interrupted)
    out = tmp_path / "data.csv"
    result = simulate("--urdf", str(robot_copy), "--out", str(out))
    assert result.exit_code == 130 and not out.exists() and debris(tmp_path) == []


def test_a_device_or_pipe_is_never_replaced_even_with_force(tmp_path):
    """A FIFO (like /dev/null, not a regular file) at the output path is refused, even with force, and stays a FIFO."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="not a regular file"):
        atomic_write(fifo, "data", force=True)
    assert fifo.is_fifo()
    assert sorted(tmp_path.iterdir()) == [fifo]
