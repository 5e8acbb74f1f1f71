"""calib init -> simulate -> run on four example-robot-data arms, over several seeds.

For each arm and seed: the starter setup's measurable fraction and parameter
count, then the held-out mean distance between the calibrated URDF's spots and
the true (noise-free) spots, against the Cramér-Rao prediction of ``calib run``,
and the nominal URDF's error on the same poses.

    PYTHONPATH=. python scripts/any_arm.py --seeds 5 --poses 60
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from calib.analysis.auto_selection import load_calibration_rig
from calib.cli import app
from calib.measurements.dataset import read_measurements
from calib.measurements.kinds.laser_screen import laser_screen
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig

ARMS = {
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef"),
    "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
    "z1": ("z1_description/urdf/z1.urdf", "gripperStator"),
    "so101": ("so_arm_description/urdf/so101.urdf", "gripper_frame_link"),
}


def invoke(*args) -> str:
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exit_code != 0:
        sys.exit(f"calib {' '.join(map(str, args))} exited {result.exit_code}:\n{result.output}")
    return result.output


def one(arm: str, seed: int, poses: int, folder: Path) -> dict:
    path, mount = ARMS[arm]
    urdf = example_robot_data_dir() / path
    setup, csv, out = folder / f"{arm}.toml", folder / f"{arm}_{seed}.csv", folder / f"out_{arm}_{seed}"
    init = invoke("init", "--urdf", urdf, "--mount", mount, "--out", setup, "--force")
    invoke("simulate", "--urdf", urdf, "--setup", setup, "--poses", poses, "--seed", seed, "--out", csv, "--force")
    invoke("run", "--urdf", urdf, "--setup", setup, "--measurements", csv, "--out", out, "--force")
    results = json.loads((out / "results.json").read_text())
    rig, _ = load_calibration_rig(urdf, setup)
    truth = json.loads(csv.with_suffix(".truth.json").read_text())
    dk_true = rig.parameters.vector({p["name"]: p["true"] for p in truth["parameters"]})
    data = read_measurements(csv, rig)
    q = data.q[np.isin(data.lines, results["split"]["testing_lines"])]
    calibrated = load_rig(out / f"{urdf.stem}_calibrated.urdf", out / f"{urdf.stem}_calibrated.toml")
    true_spots = laser_screen(rig).spots(q, dk_true, check=False)
    after = 1e3 * np.linalg.norm(laser_screen(calibrated).spots(q, check=False) - true_spots, axis=-1).mean()
    nominal = 1e3 * np.linalg.norm(laser_screen(rig).spots(q, check=False) - true_spots, axis=-1).mean()
    predicted = float(np.mean(list(results["sets"]["testing"]["predicted_model_error"].values())))
    fraction = float(re.search(r"measurable: ([0-9.]+)%", init).group(1))
    return {"arm": arm, "seed": seed, "measurable_pct": fraction, "parameters": len(rig.parameters),
            "nominal_mm": nominal, "after_mm": after, "predicted_mm": predicted, "ratio": after / predicted}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--poses", type=int, default=60)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for arm in ARMS:
            for seed in range(args.seeds):
                rows.append(one(arm, seed, args.poses, Path(tmp)))
                r = rows[-1]
                print(f"{arm:7s} seed {seed}: {r['parameters']} parameters, measurable {r['measurable_pct']:.1f} %, "
                      f"nominal {r['nominal_mm']:.2f} mm, held-out {r['after_mm']:.3f} mm, predicted "
                      f"{r['predicted_mm']:.3f} mm, ratio {r['ratio']:.2f}", flush=True)
    for arm in ARMS:
        ratios = [r["ratio"] for r in rows if r["arm"] == arm]
        print(f"{arm:7s}: ratio median {np.median(ratios):.2f}, max {max(ratios):.2f} over {len(ratios)} seeds")


if __name__ == "__main__":
    main()
