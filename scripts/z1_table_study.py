"""A Z1 (example-robot-data) touching a table at z = 30 mm, or the table and a wall at x = 0.30 m: what known planes buy.

60 simulated touches, errors 2 mm / 0.2 deg, the tool point 5 cm along the gripper. For each selection (the
default every-candidate one, the same with the base's placement kept at nominal (``[parameters] keep_nominal``),
and link lengths with joint offsets) and each set of planes (the table with its
distance estimated, the table known: ``[measurement] planes = { table = { normal = [0, 0, 1], d = 0.030 } }``, the
table and the wall both known, the touches shared between them), at 0 and 0.1 mm noise: whether the run
is refused, and the tool point's RMS error against the true robot over 184 random poses of the workspace, after a
rigid fit (the calibrated and the nominal robot), in mm; with the default prior (its scale chosen from the data,
:mod:`calib.estimators.evidence`) and with the setup's 10 mm / 1 deg as given; and the run's own check away from
the data (:mod:`calib.analysis.workspace_check`: the measured link's origin over 200 poses within the joint ranges,
predicted error against the correction).

Usage: python scripts/z1_table_study.py
"""

from __future__ import annotations

import logging
import sys
import tempfile
from pathlib import Path

import numpy as np

from calib.analysis.gauge import gauge_names
from calib.analysis.workspace_check import workspace_check
from calib.errors import IdentifiabilityError
from calib.measurements.kinds import plane
from calib.model.bundled import example_robot_data_dir
from calib.model.rig import load_rig
from calib.runs.kinds import KindRunOptions, fit

Z1 = example_robot_data_dir() / "z1_description/urdf/z1.urdf"
SETUP = '[measurement]\nkind = "plane"\npoint_link = "gripperStator"\noffset = [0.05, 0.0, 0.0]\nsigma = 0.0001\n'
KNOWN = 'planes = { table = { normal = [0, 0, 1], d = 0.030 } }\n'
KNOWN_WALL = 'planes = { table = { normal = [0, 0, 1], d = 0.030 }, wall = { normal = [1, 0, 0], d = 0.30 } }\n'
BASE = '[parameters]\nkeep_nominal = ["base_static_joint.xyz", "joint1.xyz"]\n'
TABLE = {"table": (np.array([0.0, 0.0, 1.0]), 0.030)}
TABLE_AND_WALL = {**TABLE, "wall": (np.array([1.0, 0.0, 0.0]), 0.30)}
LENGTHS = ('[parameters]\npreset = "custom"\nestimate = ["joint2.z", "joint3.x", "joint4.x", "joint4.z", "joint5.x", '
           '"joint2.beta", "joint3.beta"]\n')


def rigid_rms(a: np.ndarray, b: np.ndarray) -> float:
    """RMS distance [m] between point sets (n, 3) after the rigid motion that best maps ``a`` on ``b``."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    R = (U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt).T
    return float(np.sqrt(np.mean(np.sum(((a - ca) @ R.T + cb - b) ** 2, axis=1))))


def case(folder: Path, text: str, noise: float, options: KindRunOptions = KindRunOptions(), planes: dict = TABLE) -> str:
    setup = folder / "z1.toml"
    setup.write_text(text)
    rig = load_rig(Z1, setup)
    rng = np.random.default_rng(0)
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.002, np.deg2rad(0.2))
    gauge = set(gauge_names(rig))
    dk[[i for i, name in enumerate(rig.parameters.names) if name in gauge]] = 0.0  # the base where the URDF says
    lo, hi = rig.sampling_ranges.T
    data = plane.simulate(rig, rng.uniform(lo, hi, (300, len(lo))), dk, np.array([0.05, 0.0, 0.0]), planes,
                          np.array(list(planes))[np.arange(300) % len(planes)], rng, noise)
    inside = np.flatnonzero(np.all((data.q >= lo) & (data.q <= hi), axis=1))
    data = data.subset(inside[:60])
    try:
        cal = fit(rig, data, options)
    except IdentifiabilityError as error:
        text = str(error)
        how = "the overall scale" if "the overall scale: no robot" in text else \
            "undetermined" if "cannot determine" in text else text[text.index("(predicted") + 1: text.index(" mm)") + 3]
        return f"refused ({how}: {', '.join(f'`{name}`' for name in error.unidentifiable[:3])})"
    estimate = dict(zip(cal.rig.parameters.names, cal.result.dk))
    dk_hat = np.array([estimate.get(name, 0.0) for name in rig.parameters.names])
    q = np.random.default_rng(5).uniform(lo, hi, (184, len(lo)))

    def points(d, offset):
        M = rig.model.tool_placements(q, d)[:, 0]
        return M[:, :3, :3] @ offset + M[:, :3, 3]

    true = points(dk, np.array([0.05, 0.0, 0.0]))
    nominal = rigid_rms(points(np.zeros_like(dk), np.array([0.05, 0.0, 0.0])), true)
    calibrated = rigid_rms(points(dk_hat, cal.result.nuisance_estimate[:3]), true)
    p = len(cal.rig.parameters)
    check = workspace_check(cal.rig, cal.result.dk, cal.result.covariance[:p, :p])
    verdict = "passes" if check.determined else "**fails**"
    return (f"calibrated {1e3 * calibrated:.3f} mm (nominal {1e3 * nominal:.3f} mm); check {verdict}: "
            f"{1e3 * check.predicted:.2f} mm predicted for a {1e3 * check.correction:.2f} mm correction")


def main() -> None:
    logging.disable(logging.WARNING)
    print("| selection | planes | noise | default (prior scale from the data) | the setup's prior as given |\n"
          "|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for selection, extra in (("every candidate (default)", ""), ("every candidate, the base kept at nominal", BASE),
                                 ("link lengths and joint offsets", LENGTHS)):
            for table, known, planes in (("table, distance estimated", "", TABLE), ("table known", KNOWN, TABLE),
                                         ("table and wall known", KNOWN_WALL, TABLE_AND_WALL)):
                for noise in (0.0, 1e-4):
                    text = SETUP + known + extra
                    print(f"| {selection} | {table} | {1e3 * noise:g} mm | {case(Path(tmp), text, noise, planes=planes)} | "
                          f"{case(Path(tmp), text, noise, KindRunOptions(prior_scale='setup'), planes)} |")
                    sys.stdout.flush()


if __name__ == "__main__":
    main()
