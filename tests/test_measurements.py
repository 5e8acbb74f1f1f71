"""The measurement CSV: exact round trip, and rejections that name file, line and column."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import MeasurementFileError
from calib.measurements.dataset import parse_measurements, read_measurements, write_measurements
from calib.measurements.simulation import simulate


@pytest.fixture(scope="module")
def good(mybot):
    sim = simulate(mybot, 5, np.random.default_rng(3), errors="paper")
    return sim.measurements


def test_round_trip_exact(mybot, good, tmp_path):
    """Written then read back, joint values and spots are bit-identical; comments are skipped."""
    path = write_measurements(tmp_path / "m.csv", good, comments=["a comment"])
    back = read_measurements(path, mybot)
    np.testing.assert_array_equal(back.q, good.q)
    np.testing.assert_array_equal(back.spots, good.spots)
    assert back.lines.tolist() == [3, 4, 5, 6, 7]


def test_column_order_free(mybot, good):
    """Columns may come in any order; they are matched by name."""
    text = good.to_csv()
    lines = text.splitlines()
    cols = lines[0].split(",")
    order = list(reversed(range(len(cols))))
    shuffled = "\n".join(",".join(line.split(",")[i] for i in order) for line in lines)
    np.testing.assert_array_equal(parse_measurements(shuffled, mybot).q, good.q)


def _break(good, row, col, value):
    lines = good.to_csv().splitlines()
    cells = lines[row].split(",")
    cells[col] = value
    lines[row] = ",".join(cells)
    return "\n".join(lines)


@pytest.mark.parametrize("case, row, col, value, line, column, words", [
    ("text cell", 2, 3, "abc", 3, "j4", "not a number"),
    ("nan", 1, 8, "nan", 2, "l1_z", "not a finite"),
    ("outside limits", 3, 1, "1.7", 4, "j2", "outside the limits"),
    ("degrees", 1, 0, "45.0", 2, "j1", "degrees"),
    ("millimetres", 2, 9, "-450.0", 3, "l2_y", "millimetres"),
])
def test_rejections_name_line_and_column(mybot, good, tmp_path, case, row, col, value, line, column, words):
    """Each bad cell is reported with the file, its line and its column."""
    path = tmp_path / "bad.csv"
    path.write_text(_break(good, row, col, value))
    with pytest.raises(MeasurementFileError) as e:
        read_measurements(path, mybot)
    assert e.value.line == line and e.value.column == column, case
    assert words in e.value.format() and str(path) in e.value.format()


def test_missing_and_unknown_columns(mybot, good):
    """A missing column and an unknown one are both named, with the expected header."""
    text = good.to_csv().replace("l3_z", "l3_w", 1)
    with pytest.raises(MeasurementFileError, match="unknown column 'l3_w'") as e:
        parse_measurements(text, mybot)
    assert "j1,j2" in e.value.format()
    lines = good.to_csv().splitlines()
    dropped = "\n".join(",".join(l.split(",")[:-1]) for l in lines)
    with pytest.raises(MeasurementFileError, match="missing column l3_z"):
        parse_measurements(dropped, mybot)


def test_beam_that_misses(mybot, good):
    """A row whose nominal beams cannot reach the screen is refused with its line."""
    text = _break(good, 2, 0, "-3.1")  # j1 half a turn: the module faces away from the screen
    with pytest.raises(MeasurementFileError, match="cannot reach the screen") as e:
        parse_measurements(text, mybot)
    assert e.value.line == 3


def test_writer_never_overwrites_input(good, tmp_path):
    """write_measurements refuses a path listed as input, and an existing file without force."""
    path = write_measurements(tmp_path / "m.csv", good)
    with pytest.raises(Exception, match="input"):
        write_measurements(path, good, inputs=[path], force=True)
    with pytest.raises(Exception, match="exists"):
        write_measurements(path, good)
