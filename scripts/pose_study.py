"""Does choosing the poses beat measuring more random ones? A seeded experiment.

For each seed, on MyBot with the paper's errors (every length +10 mm, every
angle +1 deg) and the paper's camera noise (uniform on [-2 mm, 2 mm]):

* a held-out test set of 200 poses measurable by the actual robot;
* random designs: the first N of 50 random poses measurable by the actual
  robot (the paper's protocol: a random pose the actual robot cannot show is
  simply drawn again);
* selected designs from a 2000-pose candidate pool (``calib.analysis.pose_selection``, nominal
  model, robust margin of 2 prior sigmas), by D-optimality and by
  I-optimality (reference set: 500 other measurable poses). A chosen pose
  the actual robot cannot bring to the screen is lost, as on the rig; it is
  replaced by choosing again given the poses that were measured (``given=``),
  so that both arms measure N poses (``--no-replace``: keep the loss);
* ``+MAP`` arms: the same poses and measurements, estimated with the setup's
  prior (10 mm, 1 deg); ``-bayes+MAP``: the prior's information also in the
  selection criterion (Bayesian design).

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

from calib.threads import single_thread  # noqa: E402
from calib.analysis.accuracy import predicted_mean  # noqa: E402
from calib.model.bundled import mybot_urdf  # noqa: E402
from calib.estimators import Prior, calibrate  # noqa: E402
from calib.model.noise import NoiseModel  # noqa: E402
from calib.analysis.pose_selection import (PoolOptions, SelectionOptions, candidate_pool, design_covariance, select_poses,  # noqa: E402
                         without_poses)
from calib.measurements.kinds.laser_screen import laser_screen  # noqa: E402
from calib.model.rig import load_rig  # noqa: E402
from calib.measurements.simulation import sample_poses, simulate  # noqa: E402

ARMS = ("random", "random+MAP", "D", "D+MAP", "D-bayes+MAP", "I", "I+MAP", "I-bayes+MAP")
"""``X+MAP``: the poses of arm X, estimated with the prior; ``X-bayes+MAP``: poses chosen with the prior's
information in the criterion (Bayesian design), estimated with the prior."""
NOISE = NoiseModel("uniform", 0.002)
N_TEST, N_POOL, N_REFERENCE, N_RANDOM = 200, 2000, 500, 50


def measured_design(rig, pool, n, options, prior, reference, dk_true, replace: bool, max_rounds: int = 5):
    """Choose n poses; when ``replace``, re-choose the ones the actual robot cannot show, given the others.

    Returns:
        The measurable poses (n of them unless the rounds run out) and the number of chosen poses lost.
    """
    chosen = select_poses(rig, pool, n, options, prior=prior, reference=reference).q
    seen = laser_screen(rig).measurable(chosen, dk_true)
    kept, lost, tried = chosen[seen], int((~seen).sum()), chosen
    for _ in range(max_rounds if replace else 0):
        if len(kept) == n:
            break
        pool = without_poses(pool, tried)
        extra = select_poses(rig, pool, n - len(kept), options, prior=prior, reference=reference, given=kept).q
        ok = laser_screen(rig).measurable(extra, dk_true)
        kept, lost, tried = np.vstack([kept, extra[ok]]), lost + int((~ok).sum()), np.vstack([tried, extra])
    return kept, lost


def run_seed(seed: int, counts: tuple[int, ...], replace: bool = True, noise_draws: int = 1) -> dict:
    """Every arm and count for one seed: held-out error [m], poses lost, predicted error [m]."""
    with single_thread():
        rig = load_rig(mybot_urdf())
        dk_true = rig.parameters.paper_errors()
        prior = Prior.from_spec(rig)
        streams = np.random.SeedSequence(seed).spawn(4)
        rng_pool, rng_ref, rng_test, rng_random = (np.random.default_rng(s) for s in streams)
        test = sample_poses(rig, N_TEST, rng_test, dk_true=dk_true)
        true_test = laser_screen(rig).spots(test, dk_true)
        pool = candidate_pool(rig, rng_pool, PoolOptions(size=N_POOL))
        reference = candidate_pool(rig, rng_ref, PoolOptions(size=N_REFERENCE, robust_sigmas=0.0))
        random_q = sample_poses(rig, max(N_RANDOM, max(counts)), rng_random, dk_true=dk_true)
        out = {}
        for n in counts:
            designs = {"random": (random_q[:n], 0, 0.0)}
            for crit in ("D", "I"):
                for bayes in (False, True):
                    t = time.perf_counter()
                    q, lost = measured_design(rig, pool, n, SelectionOptions(criterion=crit.lower()),
                                              prior if bayes else None, reference, dk_true, replace)
                    designs[crit + ("-bayes" if bayes else "")] = (q, lost, time.perf_counter() - t)
            for k, (design, (q, lost, select_time)) in enumerate(designs.items()):
                # the noise of each (seed, N, design) has its own stream: the same across protocols and options
                rng_noise = np.random.default_rng([seed, n, k, 2024])
                arms = [a for a in ARMS if a.removesuffix("+MAP") == design]
                errors, converged = {a: [] for a in arms}, {a: [] for a in arms}
                for _ in range(noise_draws):  # one simulation, estimated with and without the prior
                    sim = simulate(rig, 0, rng_noise, errors=dk_true, noise=NOISE, q=q)
                    for arm in arms:
                        res = calibrate(rig, sim.measurements, "lm", sigma=NOISE.sigma,
                                        prior=prior if arm.endswith("+MAP") else None)
                        spots = laser_screen(rig).spots(test, res.estimate, check=False)
                        errors[arm].append(np.linalg.norm(spots - true_test, axis=-1).mean())
                        converged[arm].append(res.converged)
                for arm in arms:
                    C = design_covariance(rig, q, prior if arm.endswith("+MAP") else None)
                    predicted = float(predicted_mean(rig, test, np.zeros(len(dk_true)), C).mean())
                    out[f"{arm}/{n}"] = {"error": float(np.mean(errors[arm])), "lost": lost, "n_measured": len(q),
                                         "select_time": select_time, "predicted": predicted,
                                         "converged": float(np.mean(converged[arm]))}
        return out


def summarise(results: list[dict], counts: tuple[int, ...]) -> dict:
    """Mean (over seeds) of every metric, per arm and count."""
    table = {}
    for arm in ARMS:
        for n in counts:
            rows = [r[f"{arm}/{n}"] for r in results]
            table[(arm, n)] = {k: float(np.mean([row[k] for row in rows])) for k in rows[0]}
            errors = [row["error"] for row in rows]
            table[(arm, n)]["error_sd"] = float(np.std(errors, ddof=1)) if len(rows) > 1 else 0.0
            table[(arm, n)]["max_error"] = float(np.max([row["error"] for row in rows]))
    return table


def print_tables(table: dict, results: list[dict], counts: tuple[int, ...], n_seeds: int) -> None:
    mm = 1e3
    print(f"\nHeld-out mean distance error [mm], mean over {n_seeds} seeds (sd over seeds; worst seed)")
    print("| N | " + " | ".join(ARMS) + " |")
    print("|---:|" + "---:|" * len(ARMS))
    for n in counts:
        cells = [f"{table[(a, n)]['error'] * mm:.3f} ({table[(a, n)]['error_sd'] * mm:.2f}; "
                 f"{table[(a, n)]['max_error'] * mm:.2f})" for a in ARMS]
        print(f"| {n} | " + " | ".join(cells) + " |")
    print("\nPredicted (Cramér-Rao) mean distance error on the test poses [mm]; chosen poses the actual robot lost "
          "per design (replaced unless --no-replace)")
    print("| N | " + " | ".join(ARMS) + " |")
    print("|---:|" + "---:|" * len(ARMS))
    for n in counts:
        cells = [f"{table[(a, n)]['predicted'] * mm:.3f}; {table[(a, n)]['lost']:.1f}" for a in ARMS]
        print(f"| {n} | " + " | ".join(cells) + " |")
    print("\nTargets (lm; MAP = with the prior); difference = selected - random, paired by seed, mean ± SE:")
    for sel_n, rand_n in ((20, 30), (30, 50), (10, 20)):
        if ("random", rand_n) not in table or ("D", sel_n) not in table:
            continue
        r = table[("random", rand_n)]["error"] * mm
        for arm in ("D", "I", "D+MAP", "I+MAP", "D-bayes+MAP", "I-bayes+MAP"):
            s = table[(arm, sel_n)]["error"] * mm
            d = np.array([x[f"{arm}/{sel_n}"]["error"] - x[f"random/{rand_n}"]["error"] for x in results]) * mm
            se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
            verdict = "met" if s <= r else f"NOT met, by {s - r:.3f} mm ({100 * (s - r) / r:.0f}%)"
            print(f"  {arm:12s} {sel_n} poses: {s:.3f} mm vs random {rand_n}: {r:.3f} mm; difference "
                  f"{d.mean():+.3f} ± {se:.3f} mm -> {verdict}")
    failed = sum(1 for (a, n), row in table.items() if row.get("converged", 1.0) < 1.0)
    print(f"\nArm/N cells with an lm run that did not converge: {failed} of {len(table)}")
    print("\nMean selection time per design [s]: " + ", ".join(
        f"{a} {np.mean([table[(a, n)]['select_time'] for n in counts]):.2f}" for a in ("D", "D-bayes+MAP", "I",
                                                                                        "I-bayes+MAP")))


def plot(table: dict, counts: tuple[int, ...], n_seeds: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, ax = plt.subplots(figsize=(7, 4.5))
    style = {"random": ("k", "o", "-"), "random+MAP": ("k", "o", ":"), "D": ("tab:blue", "s", "-"),
             "D+MAP": ("tab:blue", "s", ":"), "I": ("tab:red", "^", "-"), "I+MAP": ("tab:red", "^", ":")}
    for arm in style:
        color, marker, ls = style[arm]
        y = np.array([table[(arm, n)]["error"] for n in counts]) * 1e3
        ax.plot(counts, y, color=color, marker=marker, ls=ls, label=arm)
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.set_xlabel("calibration poses N")
    ax.set_ylabel("held-out mean distance error [mm]")
    ax.set_title(f"MyBot, paper errors, uniform ±2 mm noise, lm; mean of {n_seeds} seeds", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def pool_losses(seed: int) -> tuple[float, float, int, int]:
    """Fraction of a 2000-pose pool, and poses of a D-optimal 30-pose design, the actual robot loses: plain, robust."""
    with single_thread():
        rig = load_rig(mybot_urdf())
        dk_true = rig.parameters.paper_errors()
        out = []
        for k in (0.0, 2.0):
            pool = candidate_pool(rig, np.random.default_rng([seed, 99]), PoolOptions(size=N_POOL, robust_sigmas=k))
            design = select_poses(rig, pool, 30).q
            out.append((float(np.mean(~laser_screen(rig).measurable(pool, dk_true))), int(np.sum(~laser_screen(rig).measurable(design, dk_true)))))
        return out[0][0], out[1][0], out[0][1], out[1][1]


def print_pool_losses(seeds: int, jobs: int) -> None:
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        rows = np.array(list(ex.map(pool_losses, range(seeds))))
    print(f"\nLost by the actual robot, mean over {seeds} seeds: pool {100 * rows[:, 0].mean():.1f} % without the "
          f"robust margin, {100 * rows[:, 1].mean():.1f} % with 2 sigma; a D-optimal 30-pose design "
          f"{rows[:, 2].mean():.1f} poses without, {rows[:, 3].mean():.1f} with (per seed: "
          f"{rows[:, 2].astype(int).tolist()} vs {rows[:, 3].astype(int).tolist()})")


def timing() -> None:
    """Wall time of `analyze` on 150 poses: API (median of 7) and the whole CLI process (median of 3)."""
    from calib.analysis.identifiability import analyze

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
    parser.add_argument("--no-replace", action="store_true",
                        help="do not re-choose selected poses the actual robot cannot bring to the screen")
    parser.add_argument("--noise-draws", type=int, default=1, help="noise draws per design (the score is their mean)")
    parser.add_argument("--from-json", type=Path, default=None, help="print and plot the results saved by --json")
    args = parser.parse_args()
    start = time.perf_counter()
    if args.from_json:  # tables and plot of an earlier run, no recomputation
        saved = json.loads(args.from_json.read_text())
        counts, results, args.seeds = tuple(saved["counts"]), saved["per_seed"], saved["seeds"]
        print(f"results of {args.from_json}: replace={saved['replace']}, noise_draws={saved['noise_draws']}")
    else:
        counts = tuple(sorted(args.counts))
        with ProcessPoolExecutor(max_workers=args.jobs) as ex:
            results = list(ex.map(run_seed, range(args.seeds), [counts] * args.seeds,
                                  [not args.no_replace] * args.seeds, [args.noise_draws] * args.seeds))
    table = summarise(results, counts)
    print_tables(table, results, counts, args.seeds)
    print(f"\nstudy wall time: {time.perf_counter() - start:.0f} s ({args.jobs} processes)")
    if args.json and not args.from_json:
        args.json.write_text(json.dumps({"counts": counts, "seeds": args.seeds, "replace": not args.no_replace,
                                         "noise_draws": args.noise_draws, "per_seed": results}, indent=1))
    if args.plot:
        plot(table, counts, args.seeds, args.plot)
        print(f"wrote {args.plot}")
    print_pool_losses(args.seeds, args.jobs)  # ~30 s; cheap enough to repeat with --from-json
    if not args.no_timing:
        timing()


if __name__ == "__main__":
    main()
