"""The files of ``calib run``, written from a :class:`~calib.runs.study.StudyRun` or a calibration run from one
measurement set or several, of any kind, :class:`~calib.runs.run.Run`.

:func:`output_names` is the one list of the files a run writes;
:func:`study_outputs` and :func:`calibration_outputs` build their contents
(the calibrated URDF once, shared by the file and the 3-D scene);
:func:`write_outputs` writes them all or none, after checking that none would
overwrite an input or (without ``force``) an existing file.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from calib.estimators import METHOD_NAMES
from calib.files import atomic_write_all, check_output_folder, check_writable
from calib.measurements.dataset import MeasurementSet
from calib.images.extract import REASONS
from calib.measurements.stack import RigStack, SetsData, stacked_urdf
from calib.model.rig import Rig, module_is_in_setup
from calib.model.urdf_writer import calibrated_setup, calibrated_urdf, with_fixed_links
from calib.report import plots as charts
from calib.report import run_tables, study_tables
from calib.report.results_json import calibration_results, dumps, parameter_count, study_results
from calib.report.tables import Table, markdown_row
from calib.runs.run import Run
from calib.runs.study import StudyRun
from calib.viz.scene import build_scene
from calib.viz.show import scene_html

SCENE_POSES = 30
"""Poses animated in ``scene.html`` (the file grows by about 13 kB a pose for MyBot)."""


def output_stem(rig: Rig | RigStack) -> str:
    """Stem of the calibrated files: the URDF file's stem (the ``<robot name>`` only for a URDF built in code)."""
    return Path(rig.robot.path).stem if rig.robot.path is not None else rig.robot.name


def urdf_name(rig: Rig | RigStack) -> str:
    """File name of the calibrated URDF."""
    return f"{output_stem(rig)}_calibrated.urdf"


def setup_name(rig: Rig | RigStack) -> str:
    """File name of the calibrated URDF's setup, beside it with the same stem."""
    return f"{output_stem(rig)}_calibrated.toml"


IMAGE_OUTPUTS = ("spots.csv", "spots_report.csv")
"""What a calibration from camera images writes besides (:func:`with_image_report`)."""


def output_names(rig: Rig | RigStack, study: bool, images: bool = False, plots: bool | None = None
                 ) -> tuple[str, ...]:
    """Every file a run writes: the study's (``study=True``) or a calibration's (``images``: from camera images).

    Both write the report, the JSON, the scene, the calibrated URDF and, when the rig's setup comes from a file,
    the calibrated setup beside it. The study also writes its accuracy plot and the parameter plot; a
    calibration writes the parameter plot when ``plots`` (``calib run --plots``: matplotlib takes longer than
    the rest of a run on a real robot's data).
    """
    plots = study if plots is None else plots
    names = ["report.md", "results.json", *(["parameters.png"] if plots else []), "scene.html", urdf_name(rig)]
    if rig.setup.path is not None:
        names.append(setup_name(rig))
    if study:
        names.append("accuracy.png")
    if images:
        names += IMAGE_OUTPUTS
    return tuple(names)


def with_image_report(output: RunOutput, extraction) -> RunOutput:
    """``output`` with the images' report in report.md and the extracted spots (``spots.csv``).

    Args:
        extraction: The :class:`calib.images.folder.FolderResult` the calibration's spots came from.
    """
    rows = [markdown_row((code, REASONS[code], n)) for code, n in extraction.reason_counts().items()]
    rejected = [f"{i.image} ({', '.join(i.reasons)})" for r in extraction.results for i in r.images if i.reasons]
    section = ["", "### Images", "", f"{extraction.summary()} (folder `{extraction.poses.folder}`). "
               "Every image is listed in `spots_report.csv`; `spots.csv` holds the extracted spots.", "",
               "| Reason | Meaning | Images |", "|---|---|---|", *rows, ""]
    if rejected:
        section += ["Rejected: " + "; ".join(rejected[:50]) + (" ..." if len(rejected) > 50 else ""), ""]
    files = dict(output.files)
    files["report.md"] = files["report.md"] + "\n".join(section)
    files["spots.csv"] = extraction.measurements_csv(("spots extracted by calib run --images",))
    # spots_report.csv (IMAGE_OUTPUTS) is not among the files: `calib run --images` writes it as soon as the images
    # are read, before the calibration, so that it is there whatever happens after
    return dataclasses.replace(output, files=files)


@dataclass(frozen=True, eq=False)
class RunOutput:
    """A run and everything written from it.

    Attributes:
        run: The study or calibration run (of laser spots, or of a kind with nuisance parameters).
        tables: The full tables of ``report.md``.
        terminal: The same figures condensed for a 100-column terminal.
        results: The JSON document (``results.json``).
        files: ``{file name: contents}`` (str or bytes), written by :func:`write_outputs`;
            its names are :func:`output_names`.
    """

    run: StudyRun | Run
    tables: tuple[Table, ...]
    terminal: tuple[Table, ...]
    results: dict
    files: dict[str, str | bytes] = field(repr=False)

    @property
    def rig(self) -> Rig | RigStack:
        return self.run.rig

    @property
    def converged(self) -> bool:
        """False when the calibration did not converge (exit code 1); a study always is."""
        return getattr(self.run, "converged", True)

    @property
    def message(self) -> str:
        """How the calibration ended, or empty for a study."""
        result = getattr(self.run, "result", None)
        return result.message if result is not None else ""


def _calibrated_files(rig: Rig | RigStack, urdf_text: str, setup_text: str | None) -> dict[str, str]:
    """The calibrated URDF and, beside it with the same stem, its setup (so that it loads as it is)."""
    files = {urdf_name(rig): urdf_text}
    if rig.setup.path is not None:
        files[setup_name(rig)] = setup_text if setup_text is not None else (
            "# Setup of the calibrated URDF beside it, copied unchanged: the calibrated robot is in the URDF's joint\n"
            "# origins; what the run fitted of the instrument (tracker, sockets, planes, ...) is in results.json's\n"
            "# geometry block.\n"
            + Path(rig.setup.path).read_text(encoding="utf-8"))
    return files


def _module_setup(rigs: Iterable[tuple[Rig, np.ndarray]]) -> str | None:
    """The calibrated setup of the first rig whose setup places the laser module (its ``dk``), else None."""
    for rig, dk in rigs:
        if rig.setup.path is not None and module_is_in_setup(rig):
            return calibrated_setup(rig, dk)
    return None


def _scene(rig: Rig, data: MeasurementSet, dk: np.ndarray, urdf_text: str) -> str:  # the study's
    """The meshcat scene of the first poses as a standalone HTML page (docs/visualization.md)."""
    shown = data.subset(np.arange(min(SCENE_POSES, len(data))))
    return scene_html(build_scene(rig, shown, dk, calibrated_urdf=urdf_text))


def _report(title: str, intro: list[str], tables: Iterable[Table], images: Iterable[tuple[str, str]]) -> str:
    parts = [f"# {title}", "", *intro, ""]
    for name, caption in images:
        parts += [f"![{caption}]({name})", ""]
    parts += [t.markdown() for t in tables]
    return "\n".join(parts)


def _checked(rig: Rig, files: dict[str, str | bytes], study: bool, plots: bool | None = None) -> dict[str, str | bytes]:
    expected = set(output_names(rig, study, plots=plots))
    if set(files) != expected:  # a programming error, not bad input
        raise RuntimeError(f"outputs {sorted(files)} differ from output_names {sorted(expected)}")
    return files


# ------------------------------------------------------------------ study
def study_outputs(run: StudyRun) -> RunOutput:
    """The study's tables, JSON, plots, calibrated URDF, scene and report."""
    rig, o, first = run.rig, run.options, run.first
    noise = run.noise.label()
    tables = study_tables.report_tables(run)
    results = study_results(run)
    urdf_text = calibrated_urdf(rig, first.estimate)
    title = f"{rig.robot.name}: estimated against true errors, {run.largest_case} noisy poses (seed {first.seed})"
    files: dict[str, str | bytes] = {
        "accuracy.png": charts.accuracy_png(run.figures, rig.frame_names, run.paper,
                                           f"{rig.robot.name}: accuracy after calibration (noise {noise})"),
        "parameters.png": charts.parameters_png(rig.parameters.names, rig.parameters.is_length, first.estimate,
                                               first.std, first.dk_true, title),
        **_calibrated_files(rig, urdf_text, _module_setup([(rig, first.estimate)])),
        "scene.html": _scene(rig, first.measurements, first.estimate, urdf_text),
    }
    intro = [f"Simulated study of the paper's Section V on `{rig.robot.name}` ({len(rig.parameters)} parameters, "
             f"{o.n_poses} measurable poses, errors `{o.errors}`, noise {noise}, "
             f"{o.trials} trial(s) from seed {o.seed}).",
             "With several trials every figure is mean ± standard deviation over the seeds.",
             "Estimators: LM is damped least squares (Levenberg-Marquardt, our default); GN is Gauss-Newton, the "
             "paper's LSE; the EKF is the paper's.",
             f"The calibrated URDF `{urdf_name(rig)}` holds the LM estimate of the {run.largest_case}-pose "
             "noisy case of the first trial.",
             f"`scene.html` shows the rig in 3-D (meshcat, no server needed) for the first {SCENE_POSES} poses: "
             "measured, nominal and calibrated spots, and magnified error lines."]
    files["report.md"] = _report(f"calib run — {rig.robot.name}", intro, tables,
                                 [("accuracy.png", "Fig. 4: accuracy after calibration"),
                                  ("parameters.png", "estimated against true errors")])
    files["results.json"] = dumps(results)
    return RunOutput(run, tables, study_tables.terminal_tables(run), results, _checked(rig, files, study=True))


# ------------------------------------------------------------------ calibration
def calibration_outputs(run: Run, plots: bool = False) -> RunOutput:
    """The report, JSON, scene, calibrated URDF (and setup) of a calibration from one measurement set or several,
    and with ``plots`` the parameter plot.

    The calibrated URDF writes every estimated origin of every set's chain in place (an origin two sets share
    once) and adds each estimated frame (markers, the tracked frame, the touching point) as a fixed link; beside
    it goes the setup (with the laser module's estimated placement when the setup places the module).
    """
    rig, result, base = run.rig, run.result, run.base
    status = "converged" if result.converged else "did NOT converge — the file holds the last good estimate"
    tables = run_tables.report_tables(run)
    results = calibration_results(run)
    urdf_text = calibrated_urdf(base, result.dk) if not run.several else stacked_urdf(base, result.dk)
    setup_text = _module_setup((s.base, s.result.dk) for s in run.sets.values())
    files: dict[str, str | bytes] = {
        **_calibrated_files(rig, with_fixed_links(urdf_text, run.all_fixed_links()), setup_text),
        "scene.html": _run_scene(run, urdf_text),
    }
    if plots:
        files["parameters.png"] = charts.parameters_png(base.parameters.names, base.parameters.is_length, result.dk,
                                                        result.std[: len(base.parameters)], None,
                                                        f"{rig.robot.name}: estimated errors ({status})")
    intro = report_intro(run)
    if not plots:
        intro.append("`calib run --plots` also draws the estimated errors (± 2σ) in `parameters.png`.")
    what = "several measurement sets" if run.several else run.kind
    files["report.md"] = _report(f"calib run — {rig.robot.name} ({what})", intro, tables,
                                 [("parameters.png", "estimated errors ± 2σ")] if plots else [])
    files["results.json"] = dumps(results)
    return RunOutput(run, tables, run_tables.terminal_tables(run), results,
                     _checked(rig, files, study=False, plots=plots))


def _not_seen(blind) -> str:
    """The report's sentence on the directions that move the tool point and that the data do not see at all."""
    if not blind:
        return ""
    return (f" The data do not see {len(blind)} direction{'s' if len(blind) > 1 else ''} that move the tool point at "
            "all; the prior keeps them at nominal, so the calibrated URDF is no better there than the nominal one: "
            + "; ".join(f"`{d.describe()}`" for d in blind) + " (results.json `not_seen`).")


def report_intro(run: Run) -> list[str]:
    """The opening paragraphs of a calibration's ``report.md``: data, method, status, what was estimated (the
    numbers of ``results.json``'s ``parameter_count``), σ and the scene."""
    o, result = run.options, run.result
    rig = next(iter(run.stack.rigs.values()))
    status = "converged" if result.converged else "did NOT converge — the file holds the last good estimate"
    count = parameter_count(run)
    gauge = ", ".join(count["gauge"]) or "none (the instrument is known)"
    how = (f"with {METHOD_NAMES[o.method]}, loss `{o.loss}`, prior {'on' if o.use_prior else 'off'}: {status}; "
           f"{result.message}")
    if run.several:
        described = ", ".join(f"`{n}` ({s.kind}, {len(s.data)} calibration poses, "
                              f"{len(s.test) if s.test is not None else 0} held-out poses, {_held_out_source(s, o)})"
                              for n, s in run.sets.items())
        first = f"Calibration of `{rig.robot.name}` from {len(run.sets)} measurement sets: {described}, {how}"
        what = (f"One vector of {count['estimated']} robot errors over the union of the sets' parameters "
                f"({count['selection']} selection of {count['candidates']} candidates), with {count['nuisance']} "
                "nuisance parameters (each set's own)")
    else:
        s = run.only
        first = (f"Calibration of `{rig.robot.name}` from `{s.data.source}` ({s.kind}, {len(s.data)} calibration "
                 f"poses, {len(s.test) if s.test is not None else 0} held-out poses, {_held_out_source(s, o)}) {how}")
        what = (f"{count['estimated']} parameters estimated ({count['selection']} selection of {count['candidates']} "
                f"candidates) with {count['nuisance']} nuisance parameters")
    if count["base_first_order_sigma_m"]:
        what += (" (every candidate: a base set fitted these data only to first order, σ "
                 + ", ".join(f"{v * 1e3:.4g} mm" + ("" if len(count["base_first_order_sigma_m"]) == 1 else f" ({n})")
                             for n, v in count["base_first_order_sigma_m"].items()) + ")")
    intro = [first,
             f"Gauge fixed at nominal: {gauge}. {what}; the data determine {count['rank']} independent combinations "
             "of them (the rank once the nuisance is fitted)"
             + (", the prior holds the rest" if count["rank"] < count["estimated"] else "") + " (docs/running.md)."
             + _not_seen(run.calibration.blind),
             *(_sigma_line(s, run.several) for s in run.sets.values()),
             *[t for t in (_prior_scale_text(run),) if t],
             *(_away_line(s, run.several) for s in run.sets.values() if s.workspace is not None),
             f"`scene.html` shows the first {SCENE_POSES} calibration poses{' of each set' if run.several else ''} "
             "in 3-D (meshcat, no server needed) with the calibrated kinematics (docs/visualization.md)."]
    held = any(s.testing is not None or any(f.set.startswith("testing") for f in s.figures)
               for s in run.sets.values())
    if not held:
        intro.append("No pose is held out: give --test FILE or --test-fraction for a held-out figure.")
    return intro


def _run_scene(run: Run, urdf_text: str) -> str:
    """The scene of the first :data:`SCENE_POSES` calibration poses of each set, with the estimated geometry."""
    shown = {name: s.data.subset(np.arange(min(SCENE_POSES, len(s.data)))) for name, s in run.sets.items()}
    if not run.several:
        s = run.only
        return scene_html(build_scene(run.base, shown[s.name], run.result.dk, calibrated_urdf=urdf_text,
                                      geometry_given=s.geometry))
    return scene_html(build_scene(run.base, SetsData(shown), run.result.dk, calibrated_urdf=urdf_text,
                                  geometry_given={name: s.geometry for name, s in run.sets.items()}))


def _held_out_source(s, options) -> str:
    """Where a set's held-out poses come from, in a few words."""
    if s.split is not None and s.split.test_source:
        return f"from `{s.split.test_source}`"
    if s.test is not None:
        return f"test fraction {options.test_fraction:g}, seed {options.seed}"
    return "none held out"


def _away_line(s, several: bool = False) -> str:
    """One sentence: the correction against its predicted error away from the data (results.json
    ``away_from_data``, :mod:`calib.analysis.workspace_check`)."""
    text = s.workspace.sentence() + " (results.json `away_from_data`; docs/identifiability.md, \"Away from the data\")"
    return f"Set `{s.name}`: {text}" if several else text


def _sigma_line(s, several: bool = False) -> str:
    """One sentence: the σ a set used, and how it was obtained."""
    est = s.calibration.sigma_estimate
    how = {"estimated": "estimated from the set's own residuals over its redundancy, iterated with the fit",
           "floor": "the estimate's floor, 1e-3 of the setup's: the data are fitted exactly",
           "evidence": "estimated from the set's own residuals over its redundancy, chosen with the prior's scale by "
                       "the evidence",
           "setup": "the setup's, kept fixed", "given": "given, kept fixed",
           "setup (online EKF)": "the setup's, kept: the online EKF takes the poses one at a time"}
    text = how.get(est.source, est.source) if est is not None else "the setup's"
    setup = f"; the setup's {est.setup * 1e3:.4g} mm" if est is not None and est.source != "setup" else ""
    dof = f", redundancy {est.dof}" if est is not None else ""
    who = f"Set `{s.name}`: σ" if several else "σ"
    return (f"{who} = {s.calibration.sigma * 1e3:.4g} mm per coordinate ({text}{setup}{dof}): it weighs the set's "
            "rows against the prior on the physical errors" + (" and the other sets'" if several else "")
            + ", sets its outlier threshold and scales the uncertainties and the predictions.")


def _prior_scale_text(run: Run) -> str:
    """One sentence on the prior's scale λ (the setup's as given, or chosen from the data; empty without a prior)."""
    if not run.options.use_prior:
        return ""
    scale, prior = run.calibration.prior_scale, run.stack.setup.prior
    size = (f"{scale.value * prior.length_sigma * 1e3:.3g} mm and {math.degrees(scale.value * prior.angle_sigma):.3g} "
            f"deg per physical error; the data determine {scale.effective_parameters:.1f} robot directions")
    if scale.rule == "setup":
        return f"The prior is the setup's as given (λ = 1): {size}."
    return f"The prior's scale was chosen from the data (the evidence): λ = {scale.value:.3g} times the setup's, {size}."


# ------------------------------------------------------------------ writing
def check_outputs(out_dir: Path, names: Iterable[str], *, force: bool, inputs: Iterable[Path]) -> None:
    """Fail before any work when the folder cannot be created or written, or an output would overwrite an input,
    or an existing file without ``force``."""
    out_dir = check_output_folder(out_dir)
    inputs = [p for p in inputs if p is not None]
    for name in names:
        path = out_dir / name
        if out_dir.exists():
            check_writable(path, force=force, inputs=inputs)
        else:
            for item in inputs:
                if Path(item).resolve() == path.resolve():
                    check_writable(path, force=force, inputs=inputs)


def write_outputs(output: RunOutput, out_dir: str | Path, *, force: bool = False,
                  inputs: Iterable[str | Path] = ()) -> list[Path]:
    """Write every file of ``output`` into ``out_dir`` (created if missing), all or none.

    Every file goes to a temporary file first; the renames follow with Ctrl-C
    held back (:func:`calib.files.atomic_write_all`), so an interrupted run leaves
    the old outputs or the complete new ones.
    """
    out_dir = Path(out_dir)
    inputs = [Path(p) for p in inputs if p is not None]
    check_outputs(out_dir, output.files, force=force, inputs=inputs)
    out_dir.mkdir(parents=True, exist_ok=True)
    return atomic_write_all({out_dir / name: data for name, data in output.files.items()}, force=force, inputs=inputs)
