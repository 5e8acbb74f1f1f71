"""The figures of docs/estimators.md, re-runnable: python scripts/estimator_study.py [--seeds 10]

1. Noise-free recovery and iterations per case (LSE, LM, EKF) against the paper's Table III.
2. With the paper's noise: held-out mean distance error against the Cramér–Rao prediction,
   averaged over seeds, beside the paper's Table IV (testing set).
3. Why an EKF could beat LSE: its prior or early stopping. The EKF stopped after a fixed number
   of iterations, and MAP least squares with the setup's prior, against converged LSE.
4. Online EKF against the batch estimate.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from calib.measurements.kinds.laser_screen import laser_screen  # noqa: E402
from calib.threads import single_thread  # noqa: E402
from calib.analysis.accuracy import distance_stats, predicted_mean  # noqa: E402
from calib.model.bundled import mybot_urdf  # noqa: E402
from calib.estimators import EKFOptions, Prior, calibrate  # noqa: E402
from calib.model.noise import NoiseModel  # noqa: E402
from calib.study.paper_figures import CASES, TABLE_III, TABLE_IV  # noqa: E402
from calib.model.rig import load_rig  # noqa: E402
from calib.measurements.simulation import simulate  # noqa: E402

NOISE = NoiseModel("uniform", 0.002)


def held_out(rig, sim, n, result):
    q = sim.measurements.q[n:]
    return distance_stats(laser_screen(rig).spots(q, result.estimate, check=False), sim.true_spots[n:], rig.frame_names).mean * 1e3


def noise_free(rig, seeds):
    print("\n## 1. Noise-free: max |dk - dk_true| and iterations (median over seeds; worst error)\n")
    print("| poses | GN it. | GN worst err | GN seeds not recovered | LM it. | LM worst err | EKF it. (median, min–max) | EKF worst err | paper LSE (GN) it. | paper EKF it. |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n in CASES:
        rows = {m: [] for m in ("lse", "lm", "ekf")}
        for seed in seeds:
            sim = simulate(rig, n, np.random.default_rng(1000 + seed), errors="paper", noise=NoiseModel("none"))
            for m in rows:
                r = calibrate(rig, sim.measurements, m)
                rows[m].append((r.iterations, np.abs(r.estimate - sim.dk_true).max()))
        it = {m: np.array([a for a, _ in v]) for m, v in rows.items()}
        err = {m: np.array([b for _, b in v]) for m, v in rows.items()}
        print(f"| {n} | {np.median(it['lse']):.0f} | {err['lse'].max():.1e} | {(err['lse'] > 1e-9).sum()}/{len(seeds)} | "
              f"{np.median(it['lm']):.0f} | {err['lm'].max():.1e} | {np.median(it['ekf']):.0f} ({it['ekf'].min()}–{it['ekf'].max()}) | "
              f"{err['ekf'].max():.1e} | {TABLE_III[n]['lse'][0]} | {TABLE_III[n]['ekf'][0]:,} |")


def noisy(rig, seeds):
    print("\n## 2. Paper noise (uniform ±2 mm): testing-set mean distance [mm], mean over seeds (l1 / l2 / l3)\n")
    print("| poses | LM (ours) | Cramér–Rao prediction | ours / prediction | EKF (ours) | paper LSE | paper EKF |")
    print("|---|---|---|---|---|---|---|")
    fmt = lambda v: " / ".join(f"{x:.2f}" for x in v)
    for n in (10, 30, 50, 70, 100):
        act, pred, ekf = [], [], []
        for seed in seeds:
            sim = simulate(rig, 150, np.random.default_rng(seed), errors="paper", noise=NOISE)
            cal = sim.measurements.subset(np.arange(n))
            r = calibrate(rig, cal, "lm", sigma=NOISE.sigma)
            e = calibrate(rig, cal, "ekf", sigma=NOISE.sigma)
            act.append(held_out(rig, sim, n, r))
            ekf.append(held_out(rig, sim, n, e))
            pred.append(predicted_mean(rig, sim.measurements.q[n:], r.estimate, r.covariance) * 1e3)
        a, p, k = np.mean(act, 0), np.mean(pred, 0), np.mean(ekf, 0)
        pl = [TABLE_IV["testing"]["lse"][n][l]["mean"] for l in ("l1", "l2", "l3")]
        pe = [TABLE_IV["testing"]["ekf"][n][l]["mean"] for l in ("l1", "l2", "l3")]
        print(f"| {n} | {fmt(a)} | {fmt(p)} | {fmt(a / p)} | {fmt(k)} | {fmt(pl)} | {fmt(pe)} |")


def ekf_advantage(rig, seeds):
    print("\n## 3. Where could an EKF advantage come from? Testing-set mean distance [mm], all beams, mean over seeds\n")
    print("| poses | LM converged | EKF converged | EKF stopped at 10 it. | EKF at 30 it. | EKF at 100 it. | MAP (prior 10 mm, 1°) |")
    print("|---|---|---|---|---|---|---|")
    for n in (10, 30, 50):
        out = {k: [] for k in ("lse", "ekf", "e10", "e30", "e100", "map")}
        for seed in seeds:
            sim = simulate(rig, 150, np.random.default_rng(seed), errors="paper", noise=NOISE)
            cal = sim.measurements.subset(np.arange(n))
            out["lse"].append(held_out(rig, sim, n, calibrate(rig, cal, "lm", sigma=NOISE.sigma)).mean())
            out["ekf"].append(held_out(rig, sim, n, calibrate(rig, cal, "ekf", sigma=NOISE.sigma)).mean())
            for k, it in (("e10", 10), ("e30", 30), ("e100", 100)):
                r = calibrate(rig, cal, "ekf", sigma=NOISE.sigma, options=EKFOptions(max_iterations=it))
                out[k].append(held_out(rig, sim, n, r).mean())
            r = calibrate(rig, cal, "lm", sigma=NOISE.sigma, prior=Prior.from_spec(rig))
            out["map"].append(held_out(rig, sim, n, r).mean())
        print(f"| {n} | " + " | ".join(f"{np.mean(out[k]):.2f}" for k in out) + " |")


def online(rig, seeds):
    print("\n## 4. Online EKF after all poses against the batch MAP estimate (same prior)\n")
    print("| poses | max |online − batch| / online σ (worst over seeds) |")
    print("|---|---|")
    for n in (30, 60, 100):
        worst = 0.0
        for seed in seeds:
            sim = simulate(rig, n, np.random.default_rng(200 + seed), errors="paper", noise=NOISE)
            prior = Prior.from_spec(rig)
            o = calibrate(rig, sim.measurements, "online-ekf", sigma=NOISE.sigma, prior=prior)
            b = calibrate(rig, sim.measurements, "lm", sigma=NOISE.sigma, prior=prior)
            worst = max(worst, float(np.max(np.abs(o.estimate - b.estimate) / o.std)))
        print(f"| {n} | {worst:.3f} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    args = ap.parse_args()
    seeds = list(range(args.seeds))
    with single_thread():
        rig = load_rig(mybot_urdf())
        noise_free(rig, seeds)
        noisy(rig, seeds)
        ekf_advantage(rig, seeds)
        online(rig, seeds)


if __name__ == "__main__":
    main()
