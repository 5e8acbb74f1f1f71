"""FIGAROH's two real data sets through calib: TIAGo's mocap marker (points) and TALOS's gripper flush on a table.

For each robot, models of growing size are trained on the shipped recording and reported beside FIGAROH's
published training figures: registration only (the nominal robot, the nuisance fitted), joint offsets, the
default full model (the prior's scale chosen from the data, :mod:`calib.estimators.evidence`), the full model with
joint elasticity, the same with the setup's prior as given, and a FIGAROH-like comparator of the full level in the
same folds (FIGAROH's own recipe: the base parameters of the regressor's QR, plain least squares, no prior).
TALOS's folds also give the transfer roll and pitch. The held-out recordings are withheld, so our own
held-out estimate is a cross-validation within the shipped one: K seeded folds, each calibrated on the others
and scored on its poses with every estimate fixed (``transfer``), the figure being the RMS over all poses.
Finally the two default runs are timed as whole ``calib run`` processes (median of 3).

With ``--variants``, the full model is also cross-validated as a demanding user would tune it, within the
shipped recordings only: the prior's strength (``[prior]`` length and angle σ), σ fixed at the setup's instead
of estimated, the base set instead of every candidate, and elasticity. A fold the rank rule refuses
(:func:`calib.analysis.gauge.unseen_directions`: too few postures for the selection) is counted and left out.

Usage: python scripts/figaroh_study.py [--folds 5] [--no-timing] [--variants]
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from calib.errors import IdentifiabilityError
from calib.measurements.figaroh import read_figaroh
from calib.measurements.kinds import read_data
from calib.model.rig import load_rig
from calib.model.setup_file import load_setup
from calib.runs.kinds import KindRunOptions
from calib.runs.run import calibrate_kind

ROOT = Path(__file__).resolve().parent.parent
TIAGO = ROOT / "tests" / "data" / "figaroh_tiago"
TALOS = ROOT / "tests" / "data" / "figaroh_talos"
AXIS_KIND = ("alpha", "beta", "theta")
FIGAROH_TIAGO = {"registration only": 3.37, "joint offsets": 2.88, "full": 1.75}
"""FIGAROH's published training RMS of the BL marker [mm] (tests/data/figaroh_tiago/README.md)."""
FIGAROH_TALOS = 13.434
"""FIGAROH's published training height RMS, table and contact tilt only, nominal robot [mm]."""


def joint_offsets(rig):
    """The rig with one offset per actuated joint: its local-model rotation (or translation) about its axis."""
    names = []
    for joint in rig.joints:
        k = int(np.argmax(np.abs(joint.axis)))
        names.append(f"{joint.name}.{'xyz'[k] if joint.type == 'prismatic' else AXIS_KIND[k]}")
    return rig.with_parameters(rig.parameter_set("custom", tuple(names), error_model="local"))


def with_elasticity(rig, joints: tuple[str, ...]):
    """The same rig whose setup lists ``joints`` as elastic."""
    return replace(rig, setup=replace(rig.setup, elasticity=joints))


def main_figure(run, set_name: str) -> dict:
    return next(row.figures for row in run.figures if row.set == set_name and row.model == "calibrated")


def registration_figure(run) -> dict:
    return next(row.figures for row in run.figures if row.set == "calibration" and row.model == "registration only")


REFUSED: dict[str, int] = {}
"""Folds the rank rule refused, per model name (filled by :func:`cross_validate`)."""

SETUP_PRIOR = KindRunOptions(prior_scale="setup")
"""The setup's prior as given (10 mm / 1 deg), no scale from the data: the default before the evidence rule."""
FIGAROH_LIKE = KindRunOptions(selection="base", use_prior=False, prior_scale="setup")
"""FIGAROH's full level as FIGAROH computes it: the identifiable (base) parameters of the QR of the regressor
(here the ordered QR of :mod:`calib.analysis.gauge`), plain least squares, no prior."""


@dataclass(frozen=True)
class Row:
    """One model of a table: its training figures and its cross-validated ones (NaN: none, or every fold refused).

    Attributes:
        name: The model.
        train: ``{figure: value}`` on the whole recording (empty when refused).
        cv: ``{figure: RMS over every pose of its fold}``.
        scale: The prior's scale λ of the training run (NaN without a prior).
        theirs: FIGAROH's published training figure [mm], or None.
    """

    name: str
    train: dict
    cv: dict
    scale: float
    theirs: float | None = None


def cross_validate(rig, data, folds: int, seed: int, keys: tuple[str, ...], options: KindRunOptions = KindRunOptions(),
                   name: str = "") -> dict[str, float]:
    """``{key: RMS over every pose of its fold's transfer figure key}`` (each an RMS), each fold calibrated on the
    others.

    A fold whose calibration is refused (IdentifiabilityError) is counted in ``REFUSED[name]`` and left out; NaN
    when every fold is.
    """
    order = np.random.default_rng(seed).permutation(len(data))
    total, count = dict.fromkeys(keys, 0.0), 0
    for k in range(folds):
        test_idx = np.sort(order[k::folds])
        train_idx = np.setdiff1d(np.arange(len(data)), test_idx)
        try:
            run = calibrate_kind(rig, data.subset(train_idx), options, test=data.subset(test_idx))
        except IdentifiabilityError:
            REFUSED[name] = REFUSED.get(name, 0) + 1
            continue
        row = next(r for r in run.figures if r.set in ("testing", "testing: transfer") and r.model == "calibrated")
        for key in keys:
            total[key] += row.poses * row.figures[key] ** 2
        count += row.poses
    return {key: math.sqrt(total[key] / count) if count else math.nan for key in keys}


def model_row(name: str, rig, data, folds: int, keys: tuple[str, ...], options: KindRunOptions = KindRunOptions(),
              theirs: float | None = None) -> Row:
    """The training figures of ``rig`` on the whole recording and its cross-validated ones (seed 0)."""
    try:
        run = calibrate_kind(rig, data, options)
        train, scale = main_figure(run, "calibration"), run.calibration.prior_scale.value
    except IdentifiabilityError:
        train, scale = {}, math.nan
    return Row(name, train, cross_validate(rig, data, folds, 0, keys, options, name=name),
               scale if options.use_prior else math.nan, theirs)


def tiago(folds: int) -> list[Row]:
    rig = load_rig(TIAGO / "tiago_48_schunk.urdf", TIAGO / "tiago.toml")
    data = read_data(TIAGO / "tiago_train_bl.csv", rig)
    elastic = ("torso_lift_joint", "arm_2_joint", "arm_3_joint", "arm_4_joint")
    keys = ("rms_mm",)
    first = calibrate_kind(rig, data)
    rows = [Row("registration only (tracker pose and marker offset fitted)", registration_figure(first), {},
                math.nan, FIGAROH_TIAGO["registration only"]),
            model_row("joint offsets", joint_offsets(rig), data, folds, keys, theirs=FIGAROH_TIAGO["joint offsets"]),
            model_row("full (default: prior scale from the data)", rig, data, folds, keys, theirs=FIGAROH_TIAGO["full"]),
            model_row("full + elasticity (torso lift, arm 2, 3, 4)", with_elasticity(rig, elastic), data, folds, keys),
            model_row("full, the setup's prior as given (prior scale = \"setup\")", rig, data, folds, keys,
                      SETUP_PRIOR),
            model_row("full + elasticity, the setup's prior as given", with_elasticity(rig, elastic), data, folds,
                      keys, SETUP_PRIOR),
            model_row("FIGAROH-like full: base set, plain least squares, no prior", rig, data, folds, keys,
                      FIGAROH_LIKE, theirs=FIGAROH_TIAGO["full"])]
    return rows


def talos_data(rig):
    """TALOS's shipped recording, imported from FIGAROH's layout."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "left.csv"
        path.write_text(read_figaroh(TALOS / "left_train.csv").to_csv())
        return read_data(path, rig)


def talos(folds: int) -> list[Row]:
    rig = load_rig(TALOS / "talos_full_v2.urdf", TALOS / "talos_left.toml")
    data = talos_data(rig)
    elastic = rig.joint_names
    offsets = joint_offsets(rig)
    keys = ("height_rms_mm", "roll_rms_deg", "pitch_rms_deg")
    first = calibrate_kind(rig, data)
    return [Row("registration only (table and contact tilts fitted, nominal robot)", registration_figure(first), {},
                math.nan, FIGAROH_TALOS),
            model_row("joint offsets (15)", offsets, data, folds, keys),
            model_row("joint offsets + elasticity (15 compliances)", with_elasticity(offsets, elastic), data, folds,
                      keys),
            model_row("full (default: prior scale from the data)", rig, data, folds, keys),
            model_row("full + elasticity (15 compliances)", with_elasticity(rig, elastic), data, folds, keys),
            model_row("full, the setup's prior as given", rig, data, folds, keys, SETUP_PRIOR),
            model_row("full + elasticity, the setup's prior as given", with_elasticity(rig, elastic), data, folds,
                      keys, SETUP_PRIOR),
            model_row("FIGAROH-like full: base set, plain least squares, no prior", rig, data, folds, keys,
                      FIGAROH_LIKE),
            model_row("FIGAROH-like full + elasticity", with_elasticity(rig, elastic), data, folds, keys,
                      FIGAROH_LIKE)]


def with_prior(rig, length: float, angle_deg: float):
    """The rig whose setup's prior is ``length`` [m] and ``angle_deg`` [deg] per physical error."""
    return replace(rig, setup=replace(rig.setup, prior=replace(rig.setup.prior, length_sigma=length,
                                                                 angle_sigma=math.radians(angle_deg))))


def variants(rig, data, folds: int, keys: tuple[str, ...], elastic: tuple[str, ...]) -> list[Row]:
    """The full model's variants, each trained on the whole recording and cross-validated (see the module doc).

    The fixed priors are the setup's as given (``prior_scale = "setup"``): the scale the default chooses from
    the data is the first row.
    """
    cases = [("full, default (prior scale from the data, σ with it, every candidate)", rig, KindRunOptions()),
             ("full, prior 10 mm / 1 deg as given (σ estimated)", rig, SETUP_PRIOR)]
    for length, angle in ((0.020, 2.0), (0.005, 0.5), (0.002, 0.2), (0.001, 0.1), (0.0005, 0.05)):
        cases.append((f"full, prior {1e3 * length:g} mm / {angle:g} deg as given", with_prior(rig, length, angle),
                      SETUP_PRIOR))
    cases.append(("full, σ fixed at the setup's, prior as given", rig, replace(SETUP_PRIOR, fixed_sigma=True)))
    cases.append(("full, base set (selection = \"base\"), default", rig, KindRunOptions(selection="base")))
    cases.append(("full + elasticity, prior 2 mm / 0.2 deg as given",
                  with_elasticity(with_prior(rig, 0.002, 0.2), elastic), SETUP_PRIOR))
    cases.append(("joint offsets (reference), default", joint_offsets(rig), KindRunOptions()))
    return [model_row(name, model, data, folds, keys, options) for name, model, options in cases]


def tiago_variants(folds: int):
    rig = load_rig(TIAGO / "tiago_48_schunk.urdf", TIAGO / "tiago.toml")
    data = read_data(TIAGO / "tiago_train_bl.csv", rig)
    return variants(rig, data, folds, ("rms_mm",), ("torso_lift_joint", "arm_2_joint", "arm_3_joint", "arm_4_joint"))


def talos_variants(folds: int):
    rig = load_rig(TALOS / "talos_full_v2.urdf", TALOS / "talos_left.toml")
    return variants(rig, talos_data(rig), folds, ("height_rms_mm",), rig.joint_names)


def time_run(urdf: Path, setup: Path, measurements: Path, repeats: int = 3) -> tuple[float, float]:
    """Median wall time and median CPU time (user + system) [s] of a whole `calib run` process, outputs included.

    On a shared machine the wall time includes the waits for a core; the CPU time does not.
    """
    walls, cpus = [], []
    with tempfile.TemporaryDirectory() as out:
        for _ in range(repeats):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "calib", "run", "--urdf", str(urdf), "--setup", str(setup),
                            "--measurements", str(measurements), "--out", out, "--force"], check=True,
                           capture_output=True)
            walls.append(time.perf_counter() - start)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return statistics.median(walls), statistics.median(cpus)


def print_rows(title: str, rows: list[Row], keys: tuple[str, ...], names: tuple[str, ...]) -> None:
    """A Markdown table: training and cross-validated figures ``keys`` (headed ``names``), λ, FIGAROH's figure."""
    print(f"\n{title}")
    print("| model | " + " | ".join(f"training {n}" for n in names[:1]) + " | "
          + " | ".join(f"cross-validated {n}" for n in names) + " | prior scale λ (training) | FIGAROH training |")
    print("|---|" + "---|" * (2 + len(names) + 1))
    for row in rows:
        cv = [f"{row.cv[k]:.3f}" if k in row.cv and not math.isnan(row.cv[k]) else "—" for k in keys]
        if row.name in REFUSED:
            cv[0] += f" ({REFUSED[row.name]} of {FOLDS} folds refused by the rank rule)"
        train = f"{row.train[keys[0]]:.3f}" if row.train else "refused"
        scale = "—" if math.isnan(row.scale) else f"{row.scale:.3g}"
        print(f"| {row.name} | {train} | {' | '.join(cv)} | {scale} | {'—' if row.theirs is None else row.theirs} |")


FOLDS = 5
"""Cross-validation folds (``--folds``)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folds", type=int, default=5, help="cross-validation folds (default 5)")
    parser.add_argument("--no-timing", action="store_true", help="skip the timing of the two calib run processes")
    parser.add_argument("--timing-only", action="store_true", help="only time the two calib run processes")
    parser.add_argument("--variants", action="store_true", help="only the full model's variants, cross-validated")
    args = parser.parse_args()
    global FOLDS
    FOLDS = args.folds
    logging.disable(logging.WARNING)  # the URDFs' meshes are not shipped
    if args.variants:
        print_rows(f"TIAGo full-model variants ({args.folds}-fold cross-validation, seed 0)",
                   tiago_variants(args.folds), ("rms_mm",), ("RMS [mm]",))
        print_rows(f"TALOS left chain full-model variants ({args.folds}-fold cross-validation, seed 0)",
                   talos_variants(args.folds), ("height_rms_mm",), ("height RMS [mm]",))
        return
    if not args.timing_only:
        tables(args.folds)
    if not args.no_timing:
        timing()


def tables(folds: int) -> None:
    print_rows(f"TIAGo, marker BL, 37 postures ({folds}-fold cross-validation, seed 0)", tiago(folds), ("rms_mm",),
               ("RMS [mm]",))
    print_rows(f"TALOS left chain, gripper flush on the table, 21 postures ({folds}-fold cross-validation, seed 0; "
               "transfer: the training table kept)", talos(folds), ("height_rms_mm", "roll_rms_deg", "pitch_rms_deg"),
               ("height RMS [mm]", "roll RMS [deg]", "pitch RMS [deg]"))


def timing() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        left = Path(tmp) / "left.csv"
        left.write_text(read_figaroh(TALOS / "left_train.csv").to_csv())
        t_tiago = time_run(TIAGO / "tiago_48_schunk.urdf", TIAGO / "tiago.toml", TIAGO / "tiago_train_bl.csv")
        t_talos = time_run(TALOS / "talos_full_v2.urdf", TALOS / "talos_left.toml", left)
    print(f"\nwhole `calib run` processes, median of 3 (wall / CPU user+system), load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: TIAGo {t_tiago[0]:.2f} s / {t_tiago[1]:.2f} s, "
          f"TALOS {t_talos[0]:.2f} s / {t_talos[1]:.2f} s")


if __name__ == "__main__":
    main()
