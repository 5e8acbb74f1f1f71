"""`calib import rosbag` on a recorded calibration: 37 postures through a ROS 2 bag and back.

    python scripts/rosbag_study.py [--seed N] [--keep DIR]

The UR10 of example-robot-data with one tracker marker (robots/ur10_points), the actual robot off by
random errors (10 mm, 1 deg on every origin). The bag: 37 postures, /joint_states at 100 Hz, the
marker's PointStamped at 120 Hz with 0.1 mm noise per coordinate and a clock 0.7 s ahead of the
robot's, 2 s minimum-jerk moves, 3 s holds, 1e-5 rad joint noise, the joints published in reverse
order with a gripper joint that is not in the chain. For sqlite3 and mcap storage it prints:

* the postures recovered, the largest joint error against the held posture [rad], the largest
  marker error against the noise-free position [mm], the estimated clock offset [s], the import time;
* `calib run --test` on the imported file and on the postures written directly (the held postures
  and their noise-free marker positions), 50 held-out noise-free postures: each run's held-out RMS
  [mm], and the RMS and largest distance between the two calibrations' predicted held-out positions [mm];
* for scale, the same for the direct postures with the noise of a mean of the marker's samples added (the
  floor that averaging 0.1 mm noise leaves).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from calib.measurements.kinds import points, read_data  # noqa: E402
from calib.measurements.rosbag import ImportSpec, import_bag  # noqa: E402
from calib.measurements.rosbag.simulate import TOPICS, BagScenario, tool_measure, write_bag  # noqa: E402
from calib.model.bundled import example_robot_data_dir, robots_dir  # noqa: E402
from calib.model.rig import load_rig  # noqa: E402
from calib.model.transforms import xyz_rpy_matrix  # noqa: E402

UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
SETUP = robots_dir() / "ur10_points" / "ur10_points.toml"
TRACKER = xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0])
OFFSET = np.array([0.03, -0.02, 0.08])
N_POSTURES, N_TEST = 37, 50


def case(seed: int):
    """The rig, the actual errors, the postures, the held-out postures and the marker model."""
    rig = load_rig(UR10, SETUP)
    rng = np.random.default_rng(seed)
    lo, hi = rig.sampling_ranges.T
    q = rng.uniform(lo, hi, (N_POSTURES, len(lo)))
    q_test = rng.uniform(lo, hi, (N_TEST, len(lo)))
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(1))
    link_M_marker = np.eye(4)
    link_M_marker[:3, 3] = OFFSET
    return rig, dk, q, q_test, tool_measure(rig, dk, TRACKER, link_M_marker)


def calib_run(train: Path, test: Path, out: Path) -> dict:
    """`calib run --test` in its own process; its results.json."""
    subprocess.run([sys.executable, "-m", "calib", "run", "--urdf", str(UR10), "--setup", str(SETUP),
                    "--measurements", str(train), "--test", str(test), "--out", str(out), "--force"], check=True,
                   capture_output=True)
    return json.loads((out / "results.json").read_text())


def predicted(rig, train, doc: dict, test) -> np.ndarray:
    """(n_test, 3) held-out marker positions in the tracker frame that the run's estimate predicts [m]."""
    dk = np.zeros(len(rig.parameters))
    for p in doc["parameters"]:
        dk[rig.parameters.index(p["name"])] = p["estimate"]
    nu = {n["name"]: n["estimate"] for n in doc["nuisance"]}
    obs = points.PointObservation(rig, train)
    values = np.array([nu[n] for n in obs.nuisance.names])
    return points.PointObservation(rig, test, R0=obs.R0).predicted(dk, values)[:, 0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", type=Path, help="Keep the bags and files in this folder.")
    args = parser.parse_args()
    rig, dk, q, q_test, measure = case(args.seed)
    truth = measure(q)[:, :3]
    folder = args.keep or Path(tempfile.mkdtemp(prefix="rosbag_study_"))
    folder.mkdir(parents=True, exist_ok=True)
    markers = points.options(rig).markers
    direct = points.PointSet(rig.joint_names, markers, q, truth[:, None, :])
    test = points.PointSet(rig.joint_names, markers, q_test, measure(q_test)[:, None, :3])
    (folder / "direct.csv").write_text(direct.to_csv())
    (folder / "test.csv").write_text(test.to_csv())
    base = calib_run(folder / "direct.csv", folder / "test.csv", folder / "run_direct")
    base_pred = predicted(rig, direct, base, test)
    print(f"UR10, {N_POSTURES} postures, seed {args.seed}; direct file: held-out RMS "
          f"{base['sets']['testing']['rms_mm']:.4f} mm")
    for storage in ("sqlite3", "mcap"):
        bag = folder / f"bag_{storage}"
        if not bag.exists():
            write_bag(bag, rig.joint_names, q, measure, BagScenario(storage=storage), np.random.default_rng(args.seed))
        spec = ImportSpec("/joint_states", points=((TOPICS["point"][0], None, "m1"),))
        t = time.perf_counter()
        result = import_bag(bag, rig, spec)
        seconds = time.perf_counter() - t
        path = folder / f"imported_{storage}.csv"
        path.write_text(result.csv)
        got = read_data(path, rig)
        offset = next(iter(result.pairing.offsets.values())).seconds
        n = np.median([p.samples[TOPICS["point"][0]] for p in result.pairing.postures])
        rms = np.sqrt(np.mean((got.points[:, 0] - truth) ** 2))
        print(f"{storage}: {len(got)} of {N_POSTURES} postures, joints max {np.abs(got.q - q).max():.2e} rad, "
              f"marker max {np.linalg.norm(got.points[:, 0] - truth, axis=1).max() * 1e3:.4f} mm "
              f"(RMS per coordinate {rms * 1e3:.4f} mm; 0.1 mm / sqrt({int(n)} samples) = {0.1 / np.sqrt(n):.4f} mm), "
              f"clock offset {offset:+.4f} s (true +0.7), import {seconds:.2f} s")
        doc = calib_run(path, folder / "test.csv", folder / f"run_{storage}")
        gap = np.linalg.norm(predicted(rig, got, doc, test) - base_pred, axis=1)
        print(f"  calib run: held-out RMS {doc['sets']['testing']['rms_mm']:.4f} mm (direct "
              f"{base['sets']['testing']['rms_mm']:.4f} mm); distance between the two calibrations' held-out "
              f"predictions: RMS {np.sqrt(np.mean(gap ** 2)) * 1e3:.4f} mm, max {gap.max() * 1e3:.4f} mm")
    samples = np.array([p.samples[TOPICS["point"][0]] for p in result.pairing.postures])
    noisy = points.PointSet(rig.joint_names, markers, q, truth[:, None, :] + np.random.default_rng(args.seed + 1).normal(
        0, 1e-4 / np.sqrt(samples)[:, None, None], (N_POSTURES, 1, 3)))
    (folder / "direct_noisy.csv").write_text(noisy.to_csv())
    doc = calib_run(folder / "direct_noisy.csv", folder / "test.csv", folder / "run_direct_noisy")
    gap = np.linalg.norm(predicted(rig, noisy, doc, test) - base_pred, axis=1)
    print(f"for scale, the direct postures with the noise of a mean of {int(np.median(samples))} samples "
          f"(0.1 mm / sqrt(n)) added: held-out RMS {doc['sets']['testing']['rms_mm']:.4f} mm; distance to the direct "
          f"calibration's predictions: RMS {np.sqrt(np.mean(gap ** 2)) * 1e3:.4f} mm, max {gap.max() * 1e3:.4f} mm")
    if args.keep is None:
        print(f"(files in {folder})")


if __name__ == "__main__":
    main()
