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
* ``startup``: whole-process wall times, interleaved run by run with the baseline
  ``python -c "import pinocchio"``: ``calib --help`` and ``calib analyze --poses 150``
  (medians of ``--startup-runs`` runs each, and the median of the per-pair ratios).

* ``mukca_5_placements_ms``: calibration of MUKCa's real Panda sockets data on five placements
  (321 poses, 26 base parameters + 30 socket coordinates, the physical prior's marginal, its scale λ and σ chosen
  from the data), as ``calib run`` does it (``mukca_5_placements_cpu_ms``: its CPU time, ``time.thread_time``),
  against ``mukca_5_placements_cold_ms`` (the same on a freshly loaded rig, whose nominal kinematics are not yet
  kept: one ``calib run`` process's fit) and ``mukca_5_placements_fixed_sigma_ms`` (``--fixed-sigma``: λ alone
  chosen), in the same run; its parts as the fit runs them: ``mukca_select_ms`` (gauge and base set, the base
  set's model included), ``mukca_rank_rule_ms`` (``unseen_directions`` on the fit's candidates problem),
  ``mukca_base_model_ms`` (making the base set's model from the candidates', ``KinematicModel.selecting``: no
  Pinocchio model is built) and ``mukca_estimate_ms`` (the normal-equations LM,
  λ and σ re-chosen within the run; ``mukca_estimate_fixed_sigma_ms``: at the setup's σ and prior scale);
  ``mukca_minpack_ms`` is scipy's MINPACK LM on the same problem at the setup's σ, for comparison; with
  ``mukca_floor_ms``, one bare ``pin.computeJointJacobians`` pass over the same poses on a Pinocchio model of
  the base set's own (the fit's model is a view of the candidates', whose virtual joints of the other errors stay
  at zero), and ``mukca_evaluations`` (normal-equations evaluations of the default fit;
  ``mukca_evaluations_fixed_sigma`` at the setup's σ and prior scale);
  ``mukca_evaluation_ms`` is one residual and Jacobian of the sockets problem, ``mukca_kinematics_ms``
  its placements and joint Jacobian (all poses at once), ``mukca_per_pose_kinematics_ms`` the same by one
  ``pin.computeJointJacobians`` per pose (the reference path, on the base set's own model), and ``mukca_fit_over_floor`` the ratio of
  the whole calibration to the floor.

The ``mukca`` figures are timed in turn, one call of each per round (``--repeats`` rounds), so that
the machine's load falls on the calibration and its floor alike.

* ``spots_image_ms``: ``calib spots`` on one 12-megapixel image (4096 x 3000 JPEG 95 of MyBot's screen, read
  from disk, markers, homography, spots, labels) on one core, against ``imread_blur_ms``: a plain
  ``cv2.imread`` + ``cv2.GaussianBlur`` (sigma 2 px) of the same file (``imread_ms``: the read alone);
  ``room_image_ms``: the same on an image of the rig in a room (scripts/camera_study.py --room: the board's edges
  and the wall, a lamp, vignetting, the arm in view) searched in the ``[screen]`` area, and
  ``room_extract_ms`` its extraction alone (decoded image in, labels out), against ``room_imread_blur_ms``.

* ``rosbag_import_<storage>_ms``: ``calib import rosbag``'s work (``import_bag``: read, decode, still windows,
  clock offset, postures, the checked points file) on a 10-minute ROS 2 bag (121 postures, 2 s moves and 3 s
  holds; ``/joint_states`` at 100 Hz, a ``PointStamped`` marker at 120 Hz: 132,000 messages), sqlite3 and mcap;
  against ``rosbag_read_<storage>_ms``, rosbags reading every message without decoding it (the floor), and
  ``rosbag_deserialize_<storage>_ms``, rosbags reading and deserializing every message (what a plain script
  costs); timed in turn, ``min(--repeats, 5)`` rounds; ``rosbag_import_<storage>_cpu_ms`` is the import's
  process CPU time (median), which the machine's load does not inflate.

* ``figaroh``: whole ``calib run`` processes (outputs included) on FIGAROH's TIAGo points and TALOS flush
  recordings (``tests/data/figaroh_*``), wall and CPU (user + system) medians, interleaved run by run with
  ``python -c "import pinocchio"``.

``--only startup``, ``--only mukca``, ``--only images``, ``--only rosbag`` or ``--only figaroh`` runs that section
alone; ``--only targets`` runs what the speed targets need (startup, figaroh, the MUKCa calibration and the spots
LSE on 150 poses) and prints each figure beside its target. Every full run ends with that list too.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import scipy.optimize

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from calib.measurements.kinds.laser_screen import laser_screen  # noqa: E402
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


def interleaved_medians_ms(fns: dict, repeats: int, untimed: dict | None = None) -> dict:
    """Median wall time [ms] of each ``fns[name]()``, the calls taken in turn (one of each per round, after one
    warm-up each), so that a change in the machine's load falls on all of them alike; ``untimed[name]()``, when
    given, runs after each call of ``fns[name]``, not timed (its preparation for the next call)."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    untimed = untimed or {}
    for name, fn in fns.items():
        fn()
        if name in untimed:
            untimed[name]()
    for _ in range(repeats):
        for name, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t) * 1e3)
            if name in untimed:
                untimed[name]()
    return {name: statistics.median(t) for name, t in times.items()}


def floor(rig, q, dk):
    """150 bare Pinocchio calls on the same augmented model."""
    chain = laser_screen(rig).model  # the spots' chain, in the screen frame
    model, data = chain.model, chain.data
    Q = chain.configurations(q, dk)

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


def wall_s(cmd: list[str]) -> float:
    """Wall time of one whole process [s], its output discarded."""
    return wall_cpu_s(cmd)[0]


def wall_cpu_s(cmd: list[str]) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of one whole process [s], its output discarded.

    On a shared machine the wall time includes the waits for a core; the CPU time does not. The process runs with
    Python's bytecode cache on, as on a user's machine (``PYTHONDONTWRITEBYTECODE`` dropped from its environment:
    with it set, every run compiles calib's modules again, about 0.3 s); a warm-up run writes the cache.
    """
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True, env=env)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime


def figaroh_runs(runs: int) -> dict:
    """Whole ``calib run`` processes on FIGAROH's TIAGo (points) and TALOS (flush) recordings, outputs included
    (calibrated URDF, scene.html, report.md, results.json), run in turn with ``import pinocchio``, after one
    warm-up each: medians of the wall and CPU times [s] and of the per-pair wall ratios."""
    import tempfile

    from calib.measurements.figaroh import read_figaroh

    data = ROOT / "tests" / "data"
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        left = Path(tmp) / "talos_left.csv"
        left.write_text(read_figaroh(data / "figaroh_talos" / "left_train.csv").to_csv())
        run = [py, "-m", "calib", "run", "--force"]
        commands = {
            "import_pinocchio": [py, "-c", "import pinocchio"],
            "figaroh_tiago_run": [*run, "--urdf", str(data / "figaroh_tiago" / "tiago_48_schunk.urdf"),
                                  "--setup", str(data / "figaroh_tiago" / "tiago.toml"),
                                  "--measurements", str(data / "figaroh_tiago" / "tiago_train_bl.csv"),
                                  "--out", str(Path(tmp) / "tiago")],
            "figaroh_talos_run": [*run, "--urdf", str(data / "figaroh_talos" / "talos_full_v2.urdf"),
                                  "--setup", str(data / "figaroh_talos" / "talos_left.toml"),
                                  "--measurements", str(left), "--out", str(Path(tmp) / "talos")]}
        times: dict[str, list[tuple[float, float]]] = {name: [] for name in commands}
        for cmd in commands.values():
            wall_cpu_s(cmd)
        for _ in range(runs):
            for name, cmd in commands.items():
                times[name].append(wall_cpu_s(cmd))
    out = {}
    for name, t in times.items():
        out[f"{name}_s"] = statistics.median(w for w, _ in t)
        out[f"{name}_cpu_s"] = statistics.median(c for _, c in t)
    base = [w for w, _ in times["import_pinocchio"]]
    for name in ("figaroh_tiago_run", "figaroh_talos_run"):
        out[f"{name}_over_import_pinocchio"] = statistics.median(w / b for (w, _), b in zip(times[name], base))
    return out


TARGETS = (("mukca_5_placements_ms", 30.0, "MUKCa five placements [ms]"),
           ("lse_case6_ms", 8.0, "spots LSE on 150 poses [ms]"),
           ("calib_analyze_150_s", 0.5, "`calib analyze --poses 150`, whole process [s]"),
           ("figaroh_tiago_run_s", 1.5, "`calib run` TIAGo points, whole process, outputs included [s]"),
           ("figaroh_talos_run_s", 1.5, "`calib run` TALOS flush, whole process, outputs included [s]"))
"""The speed targets: (figure, bound, what)."""


def print_targets(out: dict) -> None:
    """Each measured figure beside its target (same-run medians)."""
    flat = {**out, **out.get("startup", {}), **out.get("figaroh", {})}
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"\ntargets (same-run medians; load average now {load} on {os.cpu_count()} cores)")
    for key, bound, what in TARGETS:
        if key in flat:
            verdict = "met" if flat[key] <= bound else "NOT met"
            cpu = key[: -len("_s")] + "_cpu_s" if key.endswith("_s") else None  # a whole process's CPU time
            busy = f"  (CPU {flat[cpu]:.3f} s)" if cpu in flat else ""
            print(f"  {what:64s} {flat[key]:9.3f}  target <= {bound:g}: {verdict}{busy}")


def startup(runs: int) -> dict:
    """Whole-process wall and CPU times [s] of the CLI against ``import pinocchio``, run in turn, after one warm-up
    each (medians; the CPU time, user + system, does not count the waits for a core on a shared machine)."""
    py = sys.executable
    commands = {"import_pinocchio": [py, "-c", "import pinocchio"],
                "calib_help": [py, "-m", "calib", "--help"],
                "calib_analyze_150": [py, "-m", "calib", "analyze", "--poses", "150"]}
    times: dict[str, list[float]] = {name: [] for name in commands}
    cpu: dict[str, list[float]] = {name: [] for name in commands}
    for cmd in commands.values():
        wall_s(cmd)
    for _ in range(runs):
        for name, cmd in commands.items():
            wall, used = wall_cpu_s(cmd)
            times[name].append(wall)
            cpu[name].append(used)
    out = {f"{name}_s": statistics.median(t) for name, t in times.items()}
    out.update({f"{name}_cpu_s": statistics.median(t) for name, t in cpu.items()})
    base = times["import_pinocchio"]
    out["help_over_import_pinocchio"] = statistics.median(h / b for h, b in zip(times["calib_help"], base))
    out["analyze_over_import_pinocchio"] = statistics.median(a / b for a, b in zip(times["calib_analyze_150"], base))
    return out


def mukca(repeats: int) -> dict:
    """Calibration on five of MUKCa's six placements, its parts and its same-run floor."""
    import logging

    from calib.analysis.gauge import base_prior, select_base, unseen_directions
    from calib.estimators.evidence import EvidenceRule
    from calib.estimators.lm_normal import normal_lm
    from calib.measurements.mukca import read_mukca
    from calib.model.bundled import mukca_panda_dir
    from calib.runs.fit import SIGMA_FLOOR, KindRunOptions, fit

    logging.disable(logging.WARNING)  # the shipped URDF references meshes that are not shipped
    folder = mukca_panda_dir()
    rig = load_rig(folder / "mukca_panda.urdf", folder / "mukca_panda.toml")
    data = read_mukca(folder / "panda_3")
    train = data.of_placements(data.placements[1:])
    cal = fit(rig, train)
    selection = select_base(rig, train)
    base, prior = selection.rig, base_prior(selection)
    result = normal_lm(Problem(base, train, prior=prior, sigma=2e-4), sigma=2e-4)
    own = base.with_parameters(base.parameters).model  # the base set's own Pinocchio model (the fit's is a view)
    model, pdata = own.model, own.data
    Q = own.configurations(train.q, result.dk)
    shared = Problem(rig, train)  # the candidates' problem of a fit: the base selection's projection kept
    select_base(rig, train, problem=shared)
    cold = []  # freshly loaded rigs (their model built, no kinematics kept): a `calib run` process's one fit

    def fresh():
        cold.append(rig.with_parameters(rig.parameters))
        cold[-1].model  # noqa: B018 (built outside the timed call)

    def bare():
        for qa in Q:
            pin.computeJointJacobians(model, pdata, qa)

    def evaluation():  # a new dk each time, so that no kept kinematics is reused
        dk = result.dk * (1.0 + 1e-9 * next(counter))
        return observation.evaluate(dk, result.nuisance_estimate)

    def estimate():  # the default fit's estimation: λ and σ chosen by the evidence within the one run
        problem = Problem(base, train, prior=prior, sigma=2e-4)
        return normal_lm(problem, sigma=2e-4, retune=EvidenceRule(prior, SIGMA_FLOOR * 2e-4, 2e-4))

    counter = itertools.count()
    observation = Problem(base, train).observation
    fresh()
    cpu: list[float] = []

    def timed_fit():
        c = time.thread_time()
        fit(rig, train)
        cpu.append((time.thread_time() - c) * 1e3)

    out = interleaved_medians_ms({
        "mukca_5_placements_ms": timed_fit,
        "mukca_5_placements_cold_ms": lambda: fit(cold.pop(), train),
        "mukca_5_placements_fixed_sigma_ms": lambda: fit(rig, train, KindRunOptions(fixed_sigma=True)),
        "mukca_select_ms": lambda: select_base(rig, train),
        "mukca_rank_rule_ms": lambda: unseen_directions(rig, train, problem=shared),
        "mukca_base_model_ms": lambda: rig.model.selecting(base.parameters),
        "mukca_estimate_ms": estimate,
        "mukca_estimate_fixed_sigma_ms": lambda: normal_lm(Problem(base, train, prior=prior, sigma=2e-4),
                                                           sigma=2e-4),
        "mukca_minpack_ms": lambda: calibrate(base, train, "lm", sigma=2e-4, prior=prior),
        "mukca_floor_ms": bare,
        "mukca_evaluation_ms": evaluation,
        "mukca_kinematics_ms": lambda: base.model.last_placements_and_joint_jacobian(train.q, result.dk),
        "mukca_per_pose_kinematics_ms": lambda: own.reference_placements_and_joint_jacobian(train.q, result.dk),
    }, repeats, untimed={"mukca_5_placements_cold_ms": fresh})
    out.update({"mukca_5_placements_cpu_ms": statistics.median(cpu[1:]),
                "mukca_evaluations": cal.result.iterations, "mukca_evaluations_fixed_sigma": result.iterations,
                "mukca_poses": len(train), "mukca_fit_over_floor": out["mukca_5_placements_ms"] / out["mukca_floor_ms"]})
    return out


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
    _, beams = laser_screen(rig).beams(sim.measurements.q, sim.dk_true)
    image = render_spots(scene, sim.measurements.spots[0], beams[0], np.random.default_rng(1))
    predicted = laser_screen(rig).spots(sim.measurements.q)[0]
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
    out.update(room_image_bench(rig, sim, beams, predicted, repeats))
    return out


def room_image_bench(rig, sim, beams, predicted, repeats: int) -> dict:
    """One 12-MP image of the rig in a room (board edges, wall, lamp, arm): read + extract, and extract alone."""
    import importlib.util
    import tempfile

    import cv2

    from calib.images.extract import ExtractionOptions, extract_image, read_image
    from calib.images.render import RenderOptions, encode, render_spots, screen_scene
    from calib.images.search import ScreenArea
    from calib.images.simulation import setup_camera

    spec = importlib.util.spec_from_file_location("camera_study", Path(__file__).parent / "camera_study.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    camera, layout, pose = setup_camera(rig, for_rendering=True)
    scene = screen_scene(camera, pose, layout, RenderOptions(**{**study.ROOM, "wall": 0.3}))
    origins, _ = laser_screen(rig).beams(sim.measurements.q, sim.dk_true)
    area = ScreenArea.from_center(rig.setup.screen.center, rig.setup.screen.size)
    options = ExtractionOptions.from_spec(rig.setup.spots)
    image = render_spots(scene, sim.measurements.spots[0], beams[0], np.random.default_rng(1),
                         module_screen=origins[0, 0])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "room.jpg"
        path.write_bytes(encode(image, 95))
        decoded = read_image(path, camera)
        result = extract_image(decoded, camera, layout, 3, predicted, options, area=area)
        out = {"room_image_ms": median_ms(lambda: extract_image(read_image(path, camera), camera, layout, 3,
                                                                predicted, options, area=area), repeats),
               "room_extract_ms": median_ms(lambda: extract_image(decoded, camera, layout, 3, predicted, options,
                                                                  area=area), repeats),
               "room_imread_blur_ms": median_ms(lambda: cv2.GaussianBlur(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE),
                                                                         (0, 0), 2.0), repeats)}
    out["room_image_accepted"] = float(result.accepted)
    out["room_extract_over_imread_blur"] = out["room_extract_ms"] / out["room_imread_blur_ms"]
    return out


def rosbag_bench(repeats: int) -> dict:
    """A 10-minute bag through `import_bag`, against rosbags' bare read and read + deserialize, sqlite3 and mcap."""
    import tempfile

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from calib.measurements.rosbag import ImportSpec, import_bag
    from calib.measurements.rosbag.simulate import BagScenario, tool_measure, write_bag
    from calib.model.bundled import example_robot_data_dir, robots_dir

    rig = load_rig(example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf",
                   robots_dir() / "ur10_points" / "ur10_points.toml")
    rng = np.random.default_rng(0)
    lo, hi = rig.sampling_ranges.T
    q = rng.uniform(lo, hi, (121, len(lo)))
    measure = tool_measure(rig, np.zeros(len(rig.parameters)), np.eye(4), np.eye(4))
    spec = ImportSpec("/joint_states", points=(("/tracker/point", None, "m1"),))
    typestore = get_typestore(Stores.ROS2_HUMBLE)

    def read(path: Path, deserialize: bool):
        def run():
            with AnyReader([path], default_typestore=typestore) as reader:
                for connection, _, raw in reader.messages():
                    if deserialize:
                        reader.deserialize(raw, connection.msgtype)
        return run

    out: dict = {}
    rounds = min(repeats, 5)
    with tempfile.TemporaryDirectory() as tmp:
        for storage in ("sqlite3", "mcap"):
            path = Path(tmp) / storage
            write_bag(path, rig.joint_names, q, measure, BagScenario(storage=storage), np.random.default_rng(1))
            result = import_bag(path, rig, spec)
            out[f"rosbag_postures_{storage}"] = len(result.pairing.postures)
            out[f"rosbag_messages_{storage}"] = sum(len(s.t) for s in result.streams)
            out[f"rosbag_duration_{storage}_s"] = float(result.streams[0].t[-1] - result.streams[0].t[0])
            cpu = []

            def timed_import():
                c = time.process_time()
                import_bag(path, rig, spec)
                cpu.append((time.process_time() - c) * 1e3)

            ms = interleaved_medians_ms({"import": timed_import, "read": read(path, False),
                                         "deserialize": read(path, True)}, rounds)
            out.update({f"rosbag_{k}_{storage}_ms": v for k, v in ms.items()})
            out[f"rosbag_import_{storage}_cpu_ms"] = statistics.median(cpu[1:])
            out[f"rosbag_import_over_read_{storage}"] = ms["import"] / ms["read"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--quick", action="store_true", help="fewer repeats for the slow solvers")
    ap.add_argument("--startup-runs", type=int, default=5)
    ap.add_argument("--only", choices=("startup", "mukca", "images", "rosbag", "figaroh", "targets"),
                    help="run one section alone (targets: the sections with a speed target: startup, figaroh, "
                         "mukca, spots LSE)")
    args = ap.parse_args()
    if args.only == "rosbag":
        with single_thread():
            out = rosbag_bench(args.repeats)
        for key, value in out.items():
            print(f"{key:34s} {value:12.4g}")
        if args.json:
            args.json.write_text(json.dumps(out, indent=1) + "\n")
        return
    if args.only == "images":
        with single_thread():
            out = image_bench(args.repeats)
        for key, value in out.items():
            print(f"{key:34s} {value:12.4g}")
        if args.json:
            args.json.write_text(json.dumps(out, indent=1) + "\n")
        return
    slow = 3 if args.quick else 7
    out: dict = {}
    if args.only == "targets":
        out["startup"] = startup(args.startup_runs)
        out["figaroh"] = figaroh_runs(args.startup_runs)
        with single_thread():
            out.update(mukca(args.repeats))
            rig = load_rig(mybot_urdf())
            sim = simulate(rig, 150, np.random.default_rng(0), errors="paper", noise=NoiseModel("none"))
            out["lse_case6_ms"] = median_ms(lambda: calibrate(rig, sim.measurements, "lse"), args.repeats)
        print_targets(out)
        if args.json:
            args.json.write_text(json.dumps(out, indent=1) + "\n")
        return
    if args.only in (None, "figaroh"):
        out["figaroh"] = figaroh_runs(args.startup_runs)
        print("whole `calib run` processes on FIGAROH's data [s], median of runs interleaved with the baseline")
        for key, value in out["figaroh"].items():
            print(f"  {key:40s} {value:10.3f}")
    if args.only == "figaroh":
        if args.json:
            args.json.write_text(json.dumps(out, indent=1) + "\n")
        return
    if args.only in (None, "startup"):
        out["startup"] = startup(args.startup_runs)
        print("whole-process wall time [s], median of runs interleaved with the baseline")
        for key, value in out["startup"].items():
            print(f"  {key:34s} {value:10.3f}")
    if args.only == "startup":
        if args.json:
            args.json.write_text(json.dumps(out, indent=1) + "\n")
        return
    with single_thread():
        out.update(mukca(args.repeats))
    if args.only == "mukca":
        for key, value in out.items():
            print(f"{key:34s} {value:12.4g}")
        return
    with single_thread():
        rig = load_rig(mybot_urdf())
        sim = simulate(rig, 150, np.random.default_rng(0), errors="paper", noise=NoiseModel("none"))
        q, dk = sim.measurements.q, sim.dk_true
        out["jacobian_150_ms"] = median_ms(lambda: laser_screen(rig).spots_and_jacobian(q, dk), args.repeats)
        out["floor_150_ms"] = median_ms(floor(rig, q, dk), args.repeats)
        out["spots_150_ms"] = median_ms(lambda: laser_screen(rig).spots(q, dk, check=False), args.repeats)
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
        out.update(rosbag_bench(args.repeats))

    print(f"{'figure':34s} {'value':>12s}")
    for key, value in out.items():
        if key not in ("cases", "startup", "figaroh"):
            print(f"{key:34s} {value:12.4g}")
    print("\ntime to convergence [ms] (iterations, max |dk error|), paper errors, no noise")
    print(f"{'poses':>6s} " + " ".join(f"{m:>28s}" for m in ("lse", "lm", "ekf")))
    for n, row in out["cases"].items():
        print(f"{n:6d} " + " ".join(f"{row[m]['ms']:10.2f} ({row[m]['iterations']:5d}, {row[m]['max_abs_error']:7.1e})"
                                    for m in ("lse", "lm", "ekf")))
    print_targets(out)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
