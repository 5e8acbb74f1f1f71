"""MyBot: preset auto (34 of the 48 local parameters) against the paper's 34, on the same data, over seeds.

Per seed: the paper's Section V protocol (every paper parameter off by
10 mm / 1 deg, 150 measurable poses, uniform ±2 mm noise), calibrated by LM
once with the paper preset and once with preset auto; the held-out model
error is the mean distance between each calibrated model's spots and the true
spots on 100 other measurable poses.

    PYTHONPATH=. python scripts/auto_vs_paper.py --seeds 10
"""

from __future__ import annotations

import argparse

import numpy as np

from calib.analysis.auto_selection import resolve_parameters
from calib.estimators import calibrate
from calib.measurements.kinds.laser_screen import laser_screen
from calib.measurements.simulation import sample_poses, simulate
from calib.model.bundled import mybot_urdf
from calib.model.rig import load_rig
from calib.model.setup_file import parse_setup_text


def auto_rig(paper):
    """MyBot with ``preset = "auto"`` instead of the paper's."""
    text = paper.setup.path.read_text().replace('preset = "paper"', 'preset = "auto"')
    return resolve_parameters(load_rig(mybot_urdf(), parse_setup_text(text, paper.setup.path)))[0]


def held_out(rig, dk, truth, dk_true, q) -> float:
    """Mean model error [mm] at poses q."""
    return 1e3 * float(np.linalg.norm(laser_screen(rig).spots(q, dk, check=False) - laser_screen(truth).spots(q, dk_true, check=False),
                                      axis=-1).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--poses", type=int, default=150)
    args = parser.parse_args()
    paper = load_rig(mybot_urdf())
    auto = auto_rig(paper)
    print(f"auto: {len(auto.parameters)} parameters ({auto.parameters.error_model}); paper: {len(paper.parameters)}")
    rows = []
    for seed in range(args.seeds):
        rng = np.random.default_rng(seed)
        sim = simulate(paper, args.poses, rng, errors="paper")
        q_test = sample_poses(paper, 100, rng, dk_true=sim.dk_true)
        row = [held_out(rig, calibrate(rig, sim.measurements, "lm").estimate, paper, sim.dk_true, q_test)
               for rig in (paper, auto)]
        rows.append(row)
        print(f"seed {seed}: paper {row[0]:.4f} mm, auto {row[1]:.4f} mm, difference {row[1] - row[0]:+.1e} mm")
    rows = np.array(rows)
    d = rows[:, 1] - rows[:, 0]
    print(f"mean over {args.seeds} seeds: paper {rows[:, 0].mean():.4f} ± {rows[:, 0].std(ddof=1):.4f} mm, auto "
          f"{rows[:, 1].mean():.4f} ± {rows[:, 1].std(ddof=1):.4f} mm; difference {d.mean():+.1e} ± "
          f"{d.std(ddof=1) / np.sqrt(len(d)):.1e} mm (mean ± standard error)")


if __name__ == "__main__":
    main()
