"""FIGAROH's two real data sets through calib: TIAGo's mocap marker (points) and TALOS's gripper flush on a table.

For each robot, models of growing size are trained on the shipped recording and reported beside FIGAROH's
published training figures: registration only (the nominal robot, the nuisance fitted), joint offsets, the
default full model, and the full model with joint elasticity. The held-out recordings are withheld, so our own
held-out estimate is a cross-validation within the shipped one: K seeded folds, each calibrated on the others
and scored on its poses with every estimate fixed (``transfer``), the figure being the RMS over all poses.
Finally the two default runs are timed as whole ``calib run`` processes (median of 3).

Usage: python scripts/figaroh_study.py [--folds 5] [--no-timing]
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

from calib.measurements.figaroh import read_figaroh
from calib.measurements.kinds import read_data
from calib.model.rig import load_rig
from calib.model.setup_file import load_setup
from calib.runs.kinds import KindRunOptions, calibrate_kind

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


def cross_validate(rig, data, folds: int, seed: int, key: str) -> float:
    """RMS over every pose of its fold's transfer figure ``key`` (an RMS), each fold calibrated on the others."""
    order = np.random.default_rng(seed).permutation(len(data))
    total, count = 0.0, 0
    for k in range(folds):
        test_idx = np.sort(order[k::folds])
        train_idx = np.setdiff1d(np.arange(len(data)), test_idx)
        run = calibrate_kind(rig, data.subset(train_idx), test=data.subset(test_idx))
        row = next(r for r in run.figures if r.set in ("testing", "testing: transfer") and r.model == "calibrated")
        total += row.poses * row.figures[key] ** 2
        count += row.poses
    return math.sqrt(total / count)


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
        cv = cross_validate(model, data, folds, 0, "rms_mm")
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
        cv = cross_validate(model, data, folds, 0, "height_rms_mm")
        rows.append((name, main_figure(run, "calibration")["height_rms_mm"], cv, None))
    return rows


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
        print(f"| {name} | {train:.3f} | {cv_text} | {'—' if theirs is None else theirs} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folds", type=int, default=5, help="cross-validation folds (default 5)")
    parser.add_argument("--no-timing", action="store_true", help="skip the timing of the two calib run processes")
    parser.add_argument("--timing-only", action="store_true", help="only time the two calib run processes")
    args = parser.parse_args()
    logging.disable(logging.WARNING)  # the URDFs' meshes are not shipped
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
