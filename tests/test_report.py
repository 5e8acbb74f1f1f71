"""The report layer: output files named once, the calibrated URDF built once, terminal tables within 100 columns
with a unit on every number, and estimator labels that say which method is which."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from calib.measurements.simulation import simulate
from calib.model.noise import NoiseModel
from calib.report import outputs
from calib.report.outputs import calibration_outputs, output_names, study_outputs
from calib.report.study_tables import METHOD_LABELS
from calib.report.tables import TERMINAL_WIDTH, Table
from calib.runs.kinds import KindRunOptions
from calib.runs.run import calibrate_kind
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
    return calibration_outputs(calibrate_kind(mybot, sim.measurements, KindRunOptions(test_fraction=0.2, seed=2)))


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
    out = calibration_outputs(calibrate_kind(mybot, sim.measurements))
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
    from calib.report import run_tables
    from calib.runs.run import calibrate_kind

    logging.disable(logging.WARNING)  # the shipped URDF names meshes that are not shipped
    try:
        folder = mukca_panda_dir()
        rig = load_rig(folder / "mukca_panda.urdf", folder / "mukca_panda.toml")
        data = read_mukca(folder / "panda_3")
        run = calibrate_kind(rig, data.of_placements(data.placements[1:3]), test=data.of_placements(data.placements[:1]))
    finally:
        logging.disable(logging.NOTSET)
    wide = Console(width=1000, file=open("/dev/null", "w"))
    terminal = run_tables.terminal_tables(run)
    assert len(terminal) == 5  # figures, calibration and testing placements, outliers, estimated errors
    for table in terminal:
        assert wide.measure(table.rich()).maximum <= TERMINAL_WIDTH, table.title
    assert max(wide.measure(t.rich()).maximum for t in run_tables.report_tables(run)) > TERMINAL_WIDTH


# ------------------------------------------------------------------ report.md renders, says each thing once
@pytest.fixture(scope="module")
def panda_calibration_output():
    """A calibration of the example-robot-data Panda (not MyBot: no paper index k) from uniform-noise spots."""
    from calib.model.bundled import example_robot_data_dir
    from calib.model.rig import load_rig

    root = Path(__file__).resolve().parent.parent
    rig = load_rig(example_robot_data_dir() / "panda_description/urdf/panda.urdf", root / "robots/panda/panda.toml")
    sim = simulate(rig, 40, np.random.default_rng(3), errors="paper", noise=NoiseModel("uniform", 0.002))
    return calibration_outputs(calibrate_kind(rig, sim.measurements, KindRunOptions(test_fraction=0.2, seed=1)))


def _markdown_tables(text: str) -> list[tuple[int, list[int]]]:
    """(header cells, [cells of each body row]) of every table markdown-it-py finds in ``text``."""
    from markdown_it import MarkdownIt

    tokens = MarkdownIt("commonmark").enable("table").parse(text)
    tables, cells, row = [], None, 0
    for t in tokens:
        if t.type == "table_open":
            cells = []
        elif t.type == "tr_open":
            row = 0
        elif t.type in ("th_open", "td_open"):
            row += 1
        elif t.type == "tr_close":
            cells.append(row)
        elif t.type == "table_close":
            tables.append((cells[0], cells[1:]))
    return tables


def _source_rows(text: str) -> int:
    """Lines of ``text`` that are Markdown table rows (start and end with a pipe), separators included."""
    return sum(1 for line in text.splitlines() if line.startswith("|") and line.rstrip().endswith("|"))


def test_report_tables_render(study_output, calibration_output, panda_calibration_output):
    """markdown-it-py finds every table of report.md, and every row has as many cells as the header: pipes in a
    cell (Table III's max |δk err|) are escaped."""
    for output in (study_output, calibration_output, panda_calibration_output):
        report = output.files["report.md"]
        tables = _markdown_tables(report)
        assert sum(1 + len(rows) for _, rows in tables) + len(tables) == _source_rows(report)  # + separators
        for header, rows in tables:
            assert rows and all(n == header for n in rows), (header, rows)
    table3 = next(t for t in study_output.tables if t.title.startswith("Table III"))
    assert any("|δk err|" in h for h in table3.header)
    assert r"max \|δk err\|" in study_output.files["report.md"]


def test_empty_outlier_table_says_so(panda_calibration_output):
    """Uniform noise has no outliers: the report and the terminal say "No outliers beyond 3.5 σ", no empty table."""
    report = panda_calibration_output.files["report.md"]
    section = report.split("### Outlying poses", 1)[1].split("###", 1)[0]
    assert "No outliers beyond 3.5 σ" in section and "|" not in section
    table = next(t for t in panda_calibration_output.terminal if t.title.startswith("Outlying"))
    console = Console(width=TERMINAL_WIDTH, record=True, file=open("/dev/null", "w"), color_system=None)
    console.print(table.rich())
    assert "No outliers beyond 3.5 σ" in console.export_text() and "Residual" not in console.export_text()


def test_paper_index_column_only_for_mybot(calibration_output, panda_calibration_output):
    """The "Estimated errors" table has the paper's index k for MyBot, and no empty k column for another arm."""
    mybot = next(t for t in calibration_output.tables if t.title == "Estimated errors")
    panda = next(t for t in panda_calibration_output.tables if t.title == "Estimated errors")
    assert mybot.header[0] == "k" and all(row[0] for row in mybot.rows)
    assert "k" not in panda.header and panda.header[0] == "Parameter" and len(panda.rows[0]) == len(panda.header)


def test_noise_is_written_with_its_unit(study_output):
    """The study's report and plot title write uniform noise as "uniform ±2 mm", never "uniform:0.002"."""
    assert NoiseModel("uniform", 0.002).label() == "uniform ±2 mm"
    assert NoiseModel("gauss", 0.0005).label() == "Gaussian σ = 0.5 mm"
    report = study_output.files["report.md"]
    assert "uniform ±2 mm" in report and "uniform:0.002" not in report
    assert any("uniform ±2 mm" in t.note for t in study_output.terminal)


def test_plot_title_writes_noise_with_unit(mybot, monkeypatch):
    """The accuracy plot's title says "noise uniform ±2 mm"."""
    titles = []
    monkeypatch.setattr(outputs.charts, "accuracy_png", lambda *a: titles.append(a[-1]) or b"")
    study_outputs(paper_study(mybot, StudyOptions(seed=1, n_poses=15, cases=(10,))))
    assert titles and "noise uniform ±2 mm" in titles[0], titles


def test_one_sigma_in_the_report(panda_calibration_output):
    """Every "σ = … mm" of report.md is one figure, the run's noise σ; for uniform ±2 mm noise it is within 10 % of
    the true 2/√3 mm (the MAD alone says 1.43 mm), and the report says how it is estimated (with the prior's scale,
    by the evidence: the default)."""
    report = panda_calibration_output.files["report.md"]
    figures = set(re.findall(r"σ = ([\d.]+) mm", report))
    run = panda_calibration_output.run
    assert figures == {f"{run.only.calibration.sigma * 1e3:.4g}"}, figures
    assert run.outliers.sigma == run.only.calibration.sigma == run.result.sigma
    assert run.result.sigma == pytest.approx(0.002 / np.sqrt(3), rel=0.1)
    assert "chosen with the prior's scale by the evidence" in report and "times the setup's" in report


def test_one_sigma_in_a_kind_report():
    """A sockets run's report.md (MUKCa, two placements) states one σ: the outlier threshold uses the run's σ."""
    from calib.measurements.mukca import read_mukca
    from calib.model.bundled import mukca_panda_dir
    from calib.model.rig import load_rig
    from calib.report.outputs import calibration_outputs
    from calib.runs.run import calibrate_kind

    folder = mukca_panda_dir()
    rig = load_rig(folder / "mukca_panda.urdf", folder / "mukca_panda.toml")
    data = read_mukca(folder / "panda_3")
    output = calibration_outputs(calibrate_kind(rig, data.of_placements(data.placements[1:3])))
    figures = set(re.findall(r"σ = ([\d.]+) mm", output.files["report.md"]))
    assert figures == {f"{output.run.only.calibration.sigma * 1e3:.4g}"}, figures
    assert output.run.outliers.sigma == output.run.only.calibration.sigma


def test_report_and_json_count_the_same_parameters(tmp_path):
    """A points run (UR10, every candidate but the gauge estimated): the report's "N parameters estimated" is the
    number of results.json's parameters and parameter_count.estimated, its "determine R independent combinations"
    is parameter_count.rank and gauge.rank_without_gauge; R < N here (the prior holds the rest)."""
    from calib.measurements.kinds import points
    from calib.model.bundled import example_robot_data_dir, robots_dir
    from calib.model.rig import load_rig
    from calib.model.transforms import xyz_rpy_matrix
    from calib.runs.run import calibrate_kind

    rig = load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                   robots_dir() / "ur10_points" / "ur10_points.toml")
    rng = np.random.default_rng(2)
    lo, hi = rig.sampling_ranges.T
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.005, np.deg2rad(0.5))
    data = points.simulate(rig, rng.uniform(lo, hi, (40, len(lo))), dk, xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, 0, 1]),
                           np.array([[0.03, -0.02, 0.08]]), rng, sigma=1e-4)
    from calib.report.results_json import calibration_results

    run = calibrate_kind(rig, data)
    report, doc = "\n".join(outputs.report_intro(run)), calibration_results(run)  # report.md's opening
    estimated = int(re.search(r"(\d+) parameters estimated", report).group(1))
    rank = int(re.search(r"the data determine (\d+) independent combinations", report).group(1))
    count = doc["parameter_count"]
    assert estimated == len(doc["parameters"]) == count["estimated"]
    assert rank == count["rank"] == doc["gauge"]["rank_without_gauge"] < estimated
    assert count["candidates"] == len(rig.parameters) == estimated + len(count["gauge"])
    assert "the prior holds the rest" in report


def test_parameter_chart_keeps_the_largest_errors_in_scaled_units():
    """More than MAX_BARS parameters: the chart keeps the largest errors, 1 mm weighing as 1 deg, in file order."""
    from calib.report.plots import MAX_BARS, largest

    n = 3 * MAX_BARS
    is_length = np.arange(n) % 2 == 0
    estimate = np.where(is_length, 1e-4, np.deg2rad(0.1))  # 0.1 mm and 0.1 deg: equal in scaled units
    big = np.arange(0, n, 3)[:MAX_BARS]  # lengths and angles alike
    estimate[big] = np.where(is_length[big], 2e-3, np.deg2rad(2.0))
    keep = largest(estimate, is_length)
    assert keep.tolist() == sorted(big.tolist())
    assert largest(estimate[:MAX_BARS], is_length[:MAX_BARS]).tolist() == list(range(MAX_BARS))


def test_the_calibrated_setup_is_the_input_setup_under_a_true_header(tmp_path):
    """Beside the calibrated URDF of a kind that fits its instrument (a UR10 tracker), the setup is the input setup
    byte for byte under a comment that says where the robot and the fitted instrument are; it loads as it is."""
    from calib.model.bundled import example_robot_data_dir
    from calib.model.rig import load_rig
    from calib.report.outputs import _calibrated_files

    urdf = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
    setup = tmp_path / "ur10.toml"
    text = '# my tracker\n[measurement]\nkind = "points"\nmarkers = { m1 = "tool0" }\nsigma = 0.0001  # [m]\n'
    setup.write_text(text)
    rig = load_rig(urdf, setup)
    files = _calibrated_files(rig, "<robot/>", None)
    written = files["ur10_robot_calibrated.toml"]
    header, body = written[: -len(text)], written[-len(text):]
    assert body == text and header.startswith("# Setup of the calibrated URDF")
    assert "results.json's" in header and "module" not in header
    assert all(line.startswith("#") for line in header.splitlines())
    (tmp_path / "again.toml").write_text(written)
    assert load_rig(urdf, tmp_path / "again.toml").parameters.names == rig.parameters.names
