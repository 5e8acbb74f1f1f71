"""Benchmarks of calib, each against a baseline measured in the same run.

    python scripts/bench.py [--json FILE] [--repeats N] [--quick]

Medians over repeats, in milliseconds:

* ``jacobian_150_ms``: spots + Jacobian (eq. 13) for 150 poses;
* ``floor_150_ms``: 150 bare ``pin.computeJointJacobians`` + ``pin.updateFramePlacements``
  on the same augmented model (what Pinocchio alone costs);
* ``spots_150_ms``: spots only, 150 poses;
* ``lse_case6_ms`` / ``ekf_case6_ms`` / ``lm_case6_ms``: time to convergence on the
  paper's case 6 (150 noise-free poses, paper errors), with iteration counts;
* ``scipy_fd_case6_ms``: the usual toolbox baseline, ``scipy.optimize.least_squares(method="lm")``
  with its own finite-difference Jacobian on the same residual, to the same solution;
* per case (10 ... 150 poses) and method, time to convergence;
* ``spots_image_ms``: ``calib spots`` on one 12-megapixel image (4096 x 3000 JPEG 95 of MyBot's screen, read
  from disk, markers, homography, spots, labels) on one core, against ``imread_blur_ms``: a plain
  ``cv2.imread`` + ``cv2.GaussianBlur`` (sigma 2 px) of the same file (``imread_ms``: the read alone).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import scipy.optimize

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from calib.threads import single_thread  # noqa: E402
from calib.model.bundled import mybot_urdf  # noqa: E402
from calib.estimators import Problem, calibrate  # noqa: E402
from calib.model.noise import NoiseModel  # noqa: E402
from calib.study.paper_figures import CASES  # noqa: E402
from calib.model.rig import load_rig  # noqa: E402
from calib.measurements.simulation import simulate  # noqa: E402


def median_ms(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` in ms, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def floor(rig, q, dk):
    """150 bare Pinocchio calls on the same augmented model."""
    model, data = rig.model.model, rig.model.data
    Q = rig.model.configurations(q, dk)

    def run():
        for qa in Q:
            pin.computeJointJacobians(model, data, qa)
            pin.updateFramePlacements(model, data)
    return run


def scipy_fd(problem: Problem):
    """scipy's MINPACK LM with its own forward-difference Jacobian, on the same residual."""
    def run():
        return scipy.optimize.least_squares(lambda x: -problem.residual(x), np.zeros(problem.n_parameters),
                                            method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    return run


def image_bench(repeats: int) -> dict:
    """One 12-MP image through the per-image pipeline, against imread (+ blur) of the same file, one core."""
    import tempfile

    import cv2

    from calib.images.extract import extract_image, read_gray
    from calib.images.render import RenderOptions, encode, render_spots, screen_scene
    from calib.images.simulation import setup_camera

    cv2.setNumThreads(1)
    rig = load_rig(mybot_urdf())
    sim = simulate(rig, 1, np.random.default_rng(0), errors="paper")
    camera, layout, pose = setup_camera(rig, for_rendering=True)
    scene = screen_scene(camera, pose, layout, RenderOptions())
    _, beams = rig.beams(sim.measurements.q, sim.dk_true)
    image = render_spots(scene, sim.measurements.spots[0], beams[0], np.random.default_rng(1))
    predicted = rig.spots(sim.measurements.q)[0]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "screen.jpg"
        path.write_bytes(encode(image, 95))
        result = extract_image(read_gray(path), camera, layout, 3, predicted)
        out = {"spots_image_ms": median_ms(lambda: extract_image(read_gray(path, camera), camera, layout, 3,
                                                                 predicted), repeats),
               "imread_ms": median_ms(lambda: cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), repeats),
               "imread_blur_ms": median_ms(lambda: cv2.GaussianBlur(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE),
                                                                    (0, 0), 2.0), repeats)}
    out["spots_image_accepted"] = float(result.accepted)
    out["spots_image_max_error_mm"] = float(np.abs(result.spots_screen - sim.measurements.spots[0]).max() * 1e3)
    out["spots_image_over_imread_blur"] = out["spots_image_ms"] / out["imread_blur_ms"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--quick", action="store_true", help="fewer repeats for the slow solvers")
    ap.add_argument("--only-images", action="store_true", help="run the image benchmark alone")
    args = ap.parse_args()
    if args.only_images:
        with single_thread():
            out = image_bench(args.repeats)
        for key, value in out.items():
            print(f"{key:34s} {value:12.4g}")
        if args.json:
            args.json.write_text(json.dumps(out, indent=1) + "\n")
        return
    slow = 3 if args.quick else 7
    out: dict = {}
    with single_thread():
        rig = load_rig(mybot_urdf())
        sim = simulate(rig, 150, np.random.default_rng(0), errors="paper", noise=NoiseModel("none"))
        q, dk = sim.measurements.q, sim.dk_true
        out["jacobian_150_ms"] = median_ms(lambda: rig.spots_and_jacobian(q, dk), args.repeats)
        out["floor_150_ms"] = median_ms(floor(rig, q, dk), args.repeats)
        out["spots_150_ms"] = median_ms(lambda: rig.spots(q, dk, check=False), args.repeats)
        out["jacobian_over_floor"] = out["jacobian_150_ms"] / out["floor_150_ms"]

        per_case: dict = {}
        for n in CASES:
            data = sim.measurements.subset(np.arange(n))
            row = {}
            for method in ("lse", "lm", "ekf"):
                result = calibrate(rig, data, method)
                row[method] = {"ms": median_ms(lambda: calibrate(rig, data, method), slow),
                               "iterations": result.iterations,
                               "max_abs_error": float(np.abs(result.estimate - dk).max())}
            per_case[n] = row
        out["cases"] = per_case
        case6 = per_case[150]
        for method in ("lse", "lm", "ekf"):
            out[f"{method}_case6_ms"] = case6[method]["ms"]
            out[f"{method}_case6_iterations"] = case6[method]["iterations"]
        problem = Problem(rig, sim.measurements)
        sol = scipy_fd(problem)()
        out["scipy_fd_case6_ms"] = median_ms(scipy_fd(problem), slow)
        out["scipy_fd_case6_nfev"] = int(sol.nfev)
        out["scipy_fd_case6_max_abs_error"] = float(np.abs(sol.x - dk).max())
        out["lse_speedup_vs_scipy_fd"] = out["scipy_fd_case6_ms"] / out["lse_case6_ms"]
        out["lm_speedup_vs_scipy_fd"] = out["scipy_fd_case6_ms"] / out["lm_case6_ms"]
        try:  # identifiability analysis, when the analysis module is present
            from calib.analysis.identifiability import analyze  # type: ignore

            out["analyze_150_ms"] = median_ms(lambda: analyze(rig, q), slow)
        except ImportError:
            pass
        out.update(image_bench(args.repeats))

    print(f"{'figure':34s} {'value':>12s}")
    for key, value in out.items():
        if key != "cases":
            print(f"{key:34s} {value:12.4g}")
    print("\ntime to convergence [ms] (iterations, max |dk error|), paper errors, no noise")
    print(f"{'poses':>6s} " + " ".join(f"{m:>28s}" for m in ("lse", "lm", "ekf")))
    for n, row in out["cases"].items():
        print(f"{n:6d} " + " ".join(f"{row[m]['ms']:10.2f} ({row[m]['iterations']:5d}, {row[m]['max_abs_error']:7.1e})"
                                    for m in ("lse", "lm", "ekf")))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
