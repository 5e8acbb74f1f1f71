"""Does choosing the poses beat measuring more random ones? The seeded experiment of issue 6.

For each seed, on MyBot with the paper's errors (every length +10 mm, every
angle +1 deg) and the paper's camera noise (uniform on [-2 mm, 2 mm]):

* a held-out test set of 200 poses measurable by the actual robot;
* random designs: the first N of 50 random poses measurable by the actual
  robot (the paper's protocol, which favours the random arm: a design
  chosen on the nominal model can lose poses the actual robot cannot show);
* selected designs from a 2000-pose candidate pool (``calib.poses``, nominal
  model, robust margin of 2 prior sigmas), by D-optimality and by
  I-optimality (reference set: 500 other measurable poses); poses the actual
  robot cannot bring to the screen are dropped, as they would be on the rig;
* "+ prior" arms: the setup's prior (10 mm, 1 deg) in the selection
  (Bayesian design) and in the estimate (MAP).

Every arm is calibrated with the damped ``lm`` method from the nominal
robot; the score is the mean distance between the calibrated model's spots
and the actual robot's noise-free spots over the test set, averaged over
beams, then over seeds.

Usage:
    PYTHONPATH=. python scripts/pose_study.py                 # 10 seeds, prints the tables
    PYTHONPATH=. python scripts/pose_study.py --plot docs/img/identifiability.png --json /tmp/study.json
    PYTHONPATH=. python scripts/pose_study.py --seeds 2 --counts 10 20   # a quick look
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from calib._blas import single_thread  # noqa: E402
from calib.accuracy import predicted_mean  # noqa: E402
from calib.data import mybot_urdf  # noqa: E402
from calib.estimators import Prior, calibrate  # noqa: E402
from calib.noise import NoiseModel  # noqa: E402
from calib.poses import PoolOptions, SelectionOptions, candidate_pool, design_covariance, select_poses  # noqa: E402
from calib.rig import load_rig  # noqa: E402
from calib.simulate import sample_poses, simulate  # noqa: E402

ARMS = ("random", "random+prior", "D", "D+prior", "I", "I+prior")
NOISE = NoiseModel("uniform", 0.002)
N_TEST, N_POOL, N_REFERENCE, N_RANDOM = 200, 2000, 500, 50


def run_seed(seed: int, counts: tuple[int, ...]) -> dict:
    """Every arm and count for one seed: held-out error [m], poses lost, predicted error [m]."""
    with single_thread():
        rig = load_rig(mybot_urdf())
        dk_true = rig.parameters.paper_errors()
        prior = Prior.from_spec(rig)
        streams = np.random.SeedSequence(seed).spawn(5)
        rng_pool, rng_ref, rng_test, rng_random, rng_noise = (np.random.default_rng(s) for s in streams)
        test = sample_poses(rig, N_TEST, rng_test, dk_true=dk_true)
        true_test = rig.spots(test, dk_true)
        pool = candidate_pool(rig, rng_pool, PoolOptions(size=N_POOL))
        reference = candidate_pool(rig, rng_ref, PoolOptions(size=N_REFERENCE, robust_sigmas=0.0))
        random_q = sample_poses(rig, max(N_RANDOM, max(counts)), rng_random, dk_true=dk_true)
        noise_seeds = iter(rng_noise.integers(0, 2**63, size=len(ARMS) * len(counts)))
        out = {}
        for n in counts:
            designs, times = {"random": random_q[:n]}, {}
            for crit in ("D", "I"):
                for with_prior in (False, True):
                    t = time.perf_counter()
                    sel = select_poses(rig, pool, n, SelectionOptions(criterion=crit.lower()),
                                       prior=prior if with_prior else None, reference=reference)
                    name = crit + ("+prior" if with_prior else "")
                    designs[name], times[name] = sel.q, time.perf_counter() - t
            designs["random+prior"] = designs["random"]
            for arm in ARMS:
                q = designs[arm]
                use_prior = arm.endswith("+prior")
                seen = rig.measurable(q, dk_true)
                sim = simulate(rig, 0, np.random.default_rng(next(noise_seeds)), errors=dk_true, noise=NOISE, q=q[seen])
                res = calibrate(rig, sim.measurements, "lm", sigma=NOISE.sigma, prior=prior if use_prior else None)
                err = np.linalg.norm(rig.spots(test, res.estimate, check=False) - true_test, axis=-1).mean()
                C = design_covariance(rig, q[seen], prior if use_prior else None)
                out[f"{arm}/{n}"] = {"error": float(err), "lost": int((~seen).sum()), "converged": bool(res.converged),
                                     "predicted": float(predicted_mean(rig, test, np.zeros(len(dk_true)), C).mean()),
                                     "select_time": times.get(arm, 0.0)}
        return out


def summarise(results: list[dict], counts: tuple[int, ...]) -> dict:
    """Mean (over seeds) of every metric, per arm and count."""
    table = {}
    for arm in ARMS:
        for n in counts:
            rows = [r[f"{arm}/{n}"] for r in results]
            table[(arm, n)] = {k: float(np.mean([row[k] for row in rows])) for k in rows[0]}
            table[(arm, n)]["error_sd"] = float(np.std([row["error"] for row in rows], ddof=1)) if len(rows) > 1 else 0.0
            table[(arm, n)]["max_error"] = float(np.max([row["error"] for row in rows]))
    return table


def print_tables(table: dict, counts: tuple[int, ...], n_seeds: int) -> None:
    mm = 1e3
    print(f"\nHeld-out mean distance error [mm], mean over {n_seeds} seeds (sd over seeds; worst seed)")
    print("| N | " + " | ".join(ARMS) + " |")
    print("|---:|" + "---:|" * len(ARMS))
    for n in counts:
        cells = [f"{table[(a, n)]['error'] * mm:.3f} ({table[(a, n)]['error_sd'] * mm:.2f}; "
                 f"{table[(a, n)]['max_error'] * mm:.2f})" for a in ARMS]
        print(f"| {n} | " + " | ".join(cells) + " |")
    print("\nPredicted (Cramér-Rao) mean distance error on the test poses [mm]; poses lost per design")
    print("| N | " + " | ".join(ARMS) + " |")
    print("|---:|" + "---:|" * len(ARMS))
    for n in counts:
        cells = [f"{table[(a, n)]['predicted'] * mm:.3f}; {table[(a, n)]['lost']:.1f}" for a in ARMS]
        print(f"| {n} | " + " | ".join(cells) + " |")
    print("\nTargets (lm, no prior unless stated):")
    err = {k: v["error"] * mm for k, v in table.items()}
    for sel_n, rand_n in ((20, 30), (30, 50), (10, 20)):
        if (("random", rand_n) not in err) or (("D", sel_n) not in err):
            continue
        r = err[("random", rand_n)]
        for arm in ("D", "I", "D+prior", "I+prior"):
            s = err[(arm, sel_n)]
            verdict = "met" if s <= r else f"NOT met by {s - r:.3f} mm ({100 * (s - r) / r:.0f}%)"
            print(f"  {arm} {sel_n} poses: {s:.3f} mm vs random {rand_n}: {r:.3f} mm -> {verdict}")
    print("\nMean selection time per design [s]: " + ", ".join(
        f"{a} {np.mean([table[(a, n)]['select_time'] for n in counts]):.2f}" for a in ("D", "D+prior", "I", "I+prior")))


def plot(table: dict, counts: tuple[int, ...], n_seeds: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    style = {"random": ("k", "o", "-"), "random+prior": ("k", "o", ":"), "D": ("tab:blue", "s", "-"),
             "D+prior": ("tab:blue", "s", ":"), "I": ("tab:red", "^", "-"), "I+prior": ("tab:red", "^", ":")}
    for arm in ARMS:
        color, marker, ls = style[arm]
        y = np.array([table[(arm, n)]["error"] for n in counts]) * 1e3
        ax.plot(counts, y, color=color, marker=marker, ls=ls, label=arm)
    ax.set_yscale("log")
    ax.set_xlabel("calibration poses N")
    ax.set_ylabel("held-out mean distance error [mm]")
    ax.set_title(f"MyBot, paper errors, uniform ±2 mm noise, lm; mean of {n_seeds} seeds")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def timing() -> None:
    """Wall time of `analyze` on 150 poses: API (median of 7) and the whole CLI process (median of 3)."""
    from calib.analysis import analyze

    rig = load_rig(mybot_urdf())
    q = sample_poses(rig, 150, np.random.default_rng(0))
    api = []
    for _ in range(7):
        t = time.perf_counter()
        analyze(rig, q)
        api.append(time.perf_counter() - t)
    cli = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(3):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "calib.cli", "analyze", "--poses", "150", "--json",
                            f"{tmp}/r{i}.json"], check=True, capture_output=True, cwd=ROOT,
                           env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
            cli.append(time.perf_counter() - t)
    print(f"\nanalyze, 150 poses: API median {np.median(api) * 1e3:.1f} ms; CLI process median {np.median(cli):.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--counts", type=int, nargs="+", default=[10, 15, 20, 30, 40, 50])
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (one seed each)")
    parser.add_argument("--plot", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None, help="write per-seed results here")
    parser.add_argument("--no-timing", action="store_true")
    args = parser.parse_args()
    counts = tuple(sorted(args.counts))
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as ex:
        results = list(ex.map(run_seed, range(args.seeds), [counts] * args.seeds))
    table = summarise(results, counts)
    print_tables(table, counts, args.seeds)
    print(f"\nstudy wall time: {time.perf_counter() - start:.0f} s ({args.jobs} processes)")
    if args.json:
        args.json.write_text(json.dumps({"counts": counts, "seeds": args.seeds, "per_seed": results}, indent=1))
    if args.plot:
        plot(table, counts, args.seeds, args.plot)
        print(f"wrote {args.plot}")
    if not args.no_timing:
        timing()


if __name__ == "__main__":
    main()
