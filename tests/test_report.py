"""The report layer: output files named once, the calibrated URDF built once, terminal tables within 100 columns
with a unit on every number, and estimator labels that say which method is which."""

from __future__ import annotations

import re

import numpy as np
import pytest
from rich.console import Console

from calib.measurements.simulation import simulate
from calib.model.noise import NoiseModel
from calib.report import outputs
from calib.report.outputs import calibration_outputs, output_names, study_outputs
from calib.report.study_tables import METHOD_LABELS
from calib.report.tables import TERMINAL_WIDTH, Table
from calib.runs.calibration import CalibrationOptions, calibrate_measurements
from calib.runs.study import paper_study
from calib.study.trials import StudyOptions

COUNTS = {"Cal. poses", "Poses", "Iterations", "Paper it.", "Line", "k", "Case"}
"""Columns of counts or indices: numbers without a unit."""


@pytest.fixture(scope="module")
def study_output(mybot):
    """A two-trial study (aggregated cells are the widest) through the report layer."""
    return study_outputs(paper_study(mybot, StudyOptions(seed=1, trials=2, n_poses=30, cases=(10, 30))))


@pytest.fixture(scope="module")
def calibration_output(mybot):
    """A calibration from simulated measurements through the report layer."""
    sim = simulate(mybot, 40, np.random.default_rng(5), errors="paper", noise=NoiseModel("gauss", 0.0005))
    return calibration_outputs(calibrate_measurements(mybot, sim.measurements, CalibrationOptions(seed=2)))


def test_files_are_the_output_names(study_output, calibration_output, mybot):
    """The files a run writes are exactly output_names (the one list the CLI checks before any work)."""
    assert set(study_output.files) == set(output_names(mybot, study=True))
    assert set(calibration_output.files) == set(output_names(mybot, study=False))
    assert "accuracy.png" in study_output.files and "accuracy.png" not in calibration_output.files


def test_calibrated_urdf_is_built_once(mybot, monkeypatch):
    """One calibration run serialises its URDF once: the same text is the file and the scene's robot."""
    calls = []
    real = outputs.calibrated_urdf

    def counting(rig, dk):
        calls.append(1)
        return real(rig, dk)

    monkeypatch.setattr(outputs, "calibrated_urdf", counting)
    sim = simulate(mybot, 30, np.random.default_rng(6), errors="paper", noise=NoiseModel("gauss", 0.0005))
    out = calibration_outputs(calibrate_measurements(mybot, sim.measurements, CalibrationOptions(test_fraction=0)))
    assert len(calls) == 1
    assert out.files["mybot_calibrated.urdf"].startswith("<?xml") and len(out.files["scene.html"]) > 100_000


def _tables(study_output, calibration_output) -> list[Table]:
    return [*study_output.terminal, *calibration_output.terminal]


def test_terminal_tables_fit_100_columns(study_output, calibration_output):
    """Rendered on a 100-column console no line is longer, and no table needs more (no cell is folded)."""
    console = Console(width=TERMINAL_WIDTH, record=True, file=open("/dev/null", "w"), color_system=None)
    wide = Console(width=1000, file=open("/dev/null", "w"))  # measures the natural width, not clamped to 100
    for table in _tables(study_output, calibration_output):
        rich = table.rich()
        assert wide.measure(rich).maximum <= TERMINAL_WIDTH, table.title
        console.print(rich)
    assert max(wide.measure(t.rich()).maximum for t in study_output.tables) > TERMINAL_WIDTH  # report.md's
    lines = console.export_text().splitlines()
    assert len(lines) > 60
    assert max(len(line) for line in lines) <= TERMINAL_WIDTH
    # the full report still holds mean / STD / max, wider than a terminal
    report = study_output.files["report.md"]
    assert "mean / STD / max" in report and max(len(line) for line in report.splitlines()) > TERMINAL_WIDTH


def _numeric(text: str) -> bool:
    return bool(re.fullmatch(r"[+\-−]?[\d.,]+(e[+-]\d+)?( ± [\d.,]+(e[+-]\d+)?)?( ✗)?", text.strip()))


def test_every_terminal_number_carries_its_unit(study_output, calibration_output):
    """A column of numbers names its unit in its header ([mm], [ms], [m, rad], [σ] ...) unless it counts things;
    the unit survives rendering (brackets are not taken for console markup)."""
    for table in _tables(study_output, calibration_output):
        for j, header in enumerate(table.header):
            cells = [row[j] for row in table.rows]
            if header in COUNTS or not any(_numeric(c) for c in cells):
                continue
            assert re.search(r"\[.+\]", header), (table.title, header)
    console = Console(width=TERMINAL_WIDTH, record=True, file=open("/dev/null", "w"), color_system=None)
    console.print(study_output.terminal[1].rich())
    assert "Time [ms]" in console.export_text()


def test_labels_name_the_methods(study_output):
    """LM is damped least squares, GN is Gauss-Newton; 'LSE' appears only for the paper's columns."""
    assert METHOD_LABELS["lm"].startswith("LM") and METHOD_LABELS["lse"].startswith("GN")
    report = study_output.files["report.md"]
    assert "LSE (damped" not in report and "LM (damped least squares)" in report
    for line in report.splitlines():
        for match in re.finditer(r"LSE", line):
            assert "paper" in line[max(0, match.start() - 12):match.start()], line


def test_kind_terminal_tables_fit_100_columns():
    """A sockets run's terminal tables (MUKCa, two placements, one held out) fit 100 columns; report.md's keep
    the full headers."""
    import logging

    from calib.measurements.mukca import read_mukca
    from calib.model.bundled import mukca_panda_dir
    from calib.model.rig import load_rig
    from calib.report import kind_tables
    from calib.runs.kinds import calibrate_kind

    logging.disable(logging.WARNING)  # the shipped URDF names meshes that are not shipped
    try:
        folder = mukca_panda_dir()
        rig = load_rig(folder / "mukca_panda.urdf", folder / "mukca_panda.toml")
        data = read_mukca(folder / "panda_3")
        run = calibrate_kind(rig, data.of_placements(data.placements[1:3]), test=data.of_placements(data.placements[:1]))
    finally:
        logging.disable(logging.NOTSET)
    wide = Console(width=1000, file=open("/dev/null", "w"))
    terminal = kind_tables.terminal_tables(run)
    assert len(terminal) == 3
    for table in terminal:
        assert wide.measure(table.rich()).maximum <= TERMINAL_WIDTH, table.title
    assert max(wide.measure(t.rich()).maximum for t in kind_tables.report_tables(run)) > TERMINAL_WIDTH
