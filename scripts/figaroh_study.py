"""FIGAROH's two real data sets through calib: TIAGo's mocap marker (points) and TALOS's gripper flush on a table.

For each robot, models of growing size are trained on the shipped recording and reported beside FIGAROH's
published training figures: registration only (the nominal robot, the nuisance fitted), joint offsets, the
default full model, and the full model with joint elasticity. The held-out recordings are withheld, so our own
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
from dataclasses import replace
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


def cross_validate(rig, data, folds: int, seed: int, key: str, options: KindRunOptions = KindRunOptions(),
                   name: str = "") -> float:
    """RMS over every pose of its fold's transfer figure ``key`` (an RMS), each fold calibrated on the others.

    A fold whose calibration is refused (IdentifiabilityError) is counted in ``REFUSED[name]`` and left out; NaN
    when every fold is.
    """
    order = np.random.default_rng(seed).permutation(len(data))
    total, count = 0.0, 0
    for k in range(folds):
        test_idx = np.sort(order[k::folds])
        train_idx = np.setdiff1d(np.arange(len(data)), test_idx)
        try:
            run = calibrate_kind(rig, data.subset(train_idx), options, test=data.subset(test_idx))
        except IdentifiabilityError:
            REFUSED[name] = REFUSED.get(name, 0) + 1
            continue
        row = next(r for r in run.figures if r.set in ("testing", "testing: transfer") and r.model == "calibrated")
        total += row.poses * row.figures[key] ** 2
        count += row.poses
    return math.sqrt(total / count) if count else math.nan


def tiago(folds: int) -> list[tuple[str, float, float, float | None]]:
    rig = load_rig(TIAGO / "tiago_48_schunk.urdf", TIAGO / "tiago.toml")
    data = read_data(TIAGO / "tiago_train_bl.csv", rig)
    elastic = ("torso_lift_joint", "arm_2_joint", "arm_3_joint", "arm_4_joint")
    models = {"joint offsets": joint_offsets(rig), "full": rig,
              f"full + elasticity ({', '.join(elastic)})": with_elasticity(rig, elastic)}
    rows = []
    first = calibrate_kind(rig, data)
    rows.append(("registration only", registration_figure(first)["rms_mm"], math.nan,
                 FIGAROH_TIAGO["registration only"]))
    for name, model in models.items():
        run = calibrate_kind(model, data)
        cv = cross_validate(model, data, folds, 0, "rms_mm", name=name)
        rows.append((name, main_figure(run, "calibration")["rms_mm"], cv, FIGAROH_TIAGO.get(name)))
    return rows


def talos(folds: int) -> list[tuple[str, float, float, float | None]]:
    rig = load_rig(TALOS / "talos_full_v2.urdf", TALOS / "talos_left.toml")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "left.csv"
        path.write_text(read_figaroh(TALOS / "left_train.csv").to_csv())
        data = read_data(path, rig)
    elastic = rig.joint_names
    offsets = joint_offsets(rig)
    models = {"joint offsets": offsets, "joint offsets + elasticity (15 joints)": with_elasticity(offsets, elastic),
              "full": rig, "full + elasticity (15 joints)": with_elasticity(rig, elastic)}
    first = calibrate_kind(rig, data)
    rows = [("registration only", registration_figure(first)["height_rms_mm"], math.nan, FIGAROH_TALOS)]
    for name, model in models.items():
        run = calibrate_kind(model, data)
        cv = cross_validate(model, data, folds, 0, "height_rms_mm", name=name)
        rows.append((name, main_figure(run, "calibration")["height_rms_mm"], cv, None))
    return rows


def with_prior(rig, length: float, angle_deg: float):
    """The rig whose setup's prior is ``length`` [m] and ``angle_deg`` [deg] per physical error."""
    return replace(rig, setup=replace(rig.setup, prior=replace(rig.setup.prior, length_sigma=length,
                                                                 angle_sigma=math.radians(angle_deg))))


def variants(rig, data, folds: int, key: str, elastic: tuple[str, ...]) -> list[tuple[str, float, float, None]]:
    """The full model's variants, each trained on the whole recording and cross-validated (see the module doc)."""
    cases = [("full, defaults (prior 10 mm / 1 deg, σ estimated, every candidate)", rig, KindRunOptions())]
    for length, angle in ((0.020, 2.0), (0.005, 0.5), (0.002, 0.2), (0.001, 0.1), (0.0005, 0.05)):
        cases.append((f"full, prior {1e3 * length:g} mm / {angle:g} deg", with_prior(rig, length, angle),
                      KindRunOptions()))
    cases.append(("full, σ fixed at the setup's (prior weighed with the instrument's noise)", rig,
                  KindRunOptions(fixed_sigma=True)))
    cases.append(("full, base set (selection = \"base\")", rig, KindRunOptions(selection="base")))
    cases.append(("full + elasticity, prior 2 mm / 0.2 deg", with_elasticity(with_prior(rig, 0.002, 0.2), elastic),
                  KindRunOptions()))
    cases.append(("joint offsets (reference)", joint_offsets(rig), KindRunOptions()))
    rows = []
    for name, model, options in cases:
        try:
            train = main_figure(calibrate_kind(model, data, options), "calibration")[key]
        except IdentifiabilityError:
            train = math.nan
        rows.append((name, train, cross_validate(model, data, folds, 0, key, options, name=name), None))
    return rows


def tiago_variants(folds: int):
    rig = load_rig(TIAGO / "tiago_48_schunk.urdf", TIAGO / "tiago.toml")
    data = read_data(TIAGO / "tiago_train_bl.csv", rig)
    return variants(rig, data, folds, "rms_mm", ("torso_lift_joint", "arm_2_joint", "arm_3_joint", "arm_4_joint"))


def talos_variants(folds: int):
    rig = load_rig(TALOS / "talos_full_v2.urdf", TALOS / "talos_left.toml")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "left.csv"
        path.write_text(read_figaroh(TALOS / "left_train.csv").to_csv())
        data = read_data(path, rig)
    return variants(rig, data, folds, "height_rms_mm", rig.joint_names)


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


def print_rows(title: str, unit: str, rows) -> None:
    print(f"\n{title}")
    print(f"| model | training {unit} | cross-validated {unit} | FIGAROH training {unit} |")
    print("|---|---|---|---|")
    for name, train, cv, theirs in rows:
        cv_text = "—" if math.isnan(cv) else f"{cv:.3f}"
        if name in REFUSED:
            cv_text += f" ({REFUSED[name]} of the folds refused by the rank rule)"
        train_text = "refused" if math.isnan(train) else f"{train:.3f}"
        print(f"| {name} | {train_text} | {cv_text} | {'—' if theirs is None else theirs} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folds", type=int, default=5, help="cross-validation folds (default 5)")
    parser.add_argument("--no-timing", action="store_true", help="skip the timing of the two calib run processes")
    parser.add_argument("--timing-only", action="store_true", help="only time the two calib run processes")
    parser.add_argument("--variants", action="store_true", help="only the full model's variants, cross-validated")
    args = parser.parse_args()
    logging.disable(logging.WARNING)  # the URDFs' meshes are not shipped
    if args.variants:
        print_rows(f"TIAGo full-model variants ({args.folds}-fold cross-validation, seed 0)", "RMS [mm]",
                   tiago_variants(args.folds))
        print_rows(f"TALOS left chain full-model variants ({args.folds}-fold cross-validation, seed 0)",
                   "height RMS [mm]", talos_variants(args.folds))
        return
    if not args.timing_only:
        tables(args.folds)
    if not args.no_timing:
        timing()


def tables(folds: int) -> None:
    args = argparse.Namespace(folds=folds)
    print_rows(f"TIAGo, marker BL, 37 postures ({args.folds}-fold cross-validation, seed 0)", "RMS [mm]",
               tiago(args.folds))
    print_rows(f"TALOS left chain, gripper flush on the table, 21 postures ({args.folds}-fold cross-validation, "
               "seed 0)", "height RMS [mm]", talos(args.folds))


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
