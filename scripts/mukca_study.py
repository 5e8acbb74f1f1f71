"""Calibration on MUKCa's real Panda data: held-out placements, nominal against calibrated.

Protocols over the six placements of ``robots/mukca_panda/panda_3``:

* leave-one-placement-out: train on five, test on the sixth;
* train-on-one: train on one placement, test on each of the five others.

Models: nominal URDF, calibrated (linear loss), calibrated with the robust
``soft_l1`` loss. Each held-out placement's socket centres are re-estimated with
the kinematics fixed. The calibrated URDF of every leave-one-out split is
loaded in plain Pinocchio, and its ``ball_link`` positions are checked to give
the same held-out figures.

Usage: python scripts/mukca_study.py [--plot docs/img/mukca_sockets.png] [--prior-scale setup] [--distance-sigma S]
"""

from __future__ import annotations

import argparse
import json
import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from calib.measurements.kinds import sockets
from calib.measurements.mukca import read_mukca
from calib.model.bundled import mukca_panda_dir
from calib.model.rig import load_rig
from calib.model.urdf_writer import calibrated_urdf
from calib.runs.kinds import KindRunOptions, fit

MODELS = {"calibrated": KindRunOptions(), "calibrated, soft_l1": KindRunOptions(loss="soft_l1")}


def pinocchio_figures(urdf_text: str, data: sockets.SocketSet, distance: float) -> tuple[float, float]:
    """Consistency RMS and distance error [m] of one placement from plain Pinocchio forward kinematics."""
    model = pin.buildModelFromXML(urdf_text)
    pdata = model.createData()
    frame = model.getFrameId("ball_link")
    points = []
    for q in data.q:
        pin.forwardKinematics(model, pdata, q_full(model, q))
        pin.updateFramePlacements(model, pdata)
        points.append(pdata.oMf[frame].translation.copy())
    points = np.array(points)
    centres = {s: points[data.socket == s].mean(axis=0) for s in ("0", "1")}
    rms = np.sqrt(np.mean([np.sum((p - centres[s]) ** 2) for p, s in zip(points, data.socket)]))
    return float(rms), abs(float(np.linalg.norm(centres["0"] - centres["1"])) - distance)


def q_full(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """The full configuration of the URDF model (fingers at 0) from the 7 arm joints."""
    out = pin.neutral(model)
    for i, value in enumerate(q, start=1):
        out[model.joints[model.getJointId(f"panda_joint{i}")].idx_q] = value
    return out


def split_rows(rig, data, train: list[str], tests: list[str], check_pinocchio: bool) -> list[dict]:
    rows = []
    fits = {name: fit(rig, data.of_placements(train), options) for name, options in MODELS.items()}
    for test in tests:
        held = data.of_placements([test])
        base = fits["calibrated"].rig
        nominal = sockets.evaluate_placements(base, held, np.zeros(len(base.parameters)))[0]
        row = {"train": train, "test": test, "poses": len(held),
               "nominal": [nominal.consistency_rms, nominal.distance_error]}
        for name, cal in fits.items():
            f = sockets.evaluate_placements(cal.rig, held, cal.result.dk)[0]
            row[name] = [f.consistency_rms, f.distance_error]
            row[f"{name} time_s"] = cal.result.wall_time
        if check_pinocchio:
            cal = fits["calibrated"]
            row["pinocchio"] = pinocchio_figures(calibrated_urdf(cal.rig, cal.result.dk), held, 0.050)
        rows.append(row)
    return rows


def summary(rows: list[dict]) -> dict:
    out = {}
    for model in ("nominal", *MODELS):
        values = np.array([r[model] for r in rows]) * 1e3
        out[model] = {"median_rms_mm": float(np.median(values[:, 0])), "median_distance_mm": float(np.median(values[:, 1])),
                      "max_rms_mm": float(values[:, 0].max()), "max_distance_mm": float(values[:, 1].max())}
    for model in MODELS:
        out[model]["every_placement_improves_rms"] = bool(all(r[model][0] < r["nominal"][0] for r in rows))
        out[model]["every_placement_improves_distance"] = bool(all(r[model][1] < r["nominal"][1] for r in rows))
    return out


def markdown(rows: list[dict], title: str) -> str:
    head = ("| Train | Test | Poses | RMS nominal | RMS calibrated | RMS soft_l1 | Dist. err. nominal | "
            "Dist. err. calibrated | Dist. err. soft_l1 |")
    lines = [f"**{title}** (mm)", "", head, "|" + "---|" * 9]
    for r in rows:
        train = r["train"][0] if len(r["train"]) == 1 else "all others"
        v = [r[m] for m in ("nominal", *MODELS)]
        lines.append(f"| {train} | {r['test']} | {r['poses']} | " + " | ".join(f"{x[0] * 1e3:.3f}" for x in v) + " | "
                     + " | ".join(f"{x[1] * 1e3:.3f}" for x in v) + " |")
    s = summary(rows)
    lines.append("| **median** | | | " + " | ".join(f"**{s[m]['median_rms_mm']:.3f}**" for m in ("nominal", *MODELS))
                 + " | " + " | ".join(f"**{s[m]['median_distance_mm']:.3f}**" for m in ("nominal", *MODELS)) + " |")
    return "\n".join(lines) + "\n"


def plot(rig, data, test: str, path: Path) -> None:
    import matplotlib  # optional heavy dependency, only for the figure

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train = [p for p in data.placements if p != test]
    cal = fit(rig, data.of_placements(train))
    held = data.of_placements([test])
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.2))  # own scales: the calibrated cloud is 15x smaller
    for ax, (label, dk) in zip(axes, (("nominal URDF", np.zeros(len(cal.rig.parameters))),
                                      ("calibrated on the 5 other placements", cal.result.dk))):
        obs = sockets.SocketObservation(cal.rig, held, with_distances=False)
        p = obs.points(dk)
        c = obs._means(p)
        d = (p - c[obs.group]) * 1e3
        for g, (_, socket) in enumerate(obs.groups):
            ax.scatter(d[obs.group == g, 0], d[obs.group == g, 1], s=12, label=f"socket {socket}")
        ax.add_patch(plt.Circle((0, 0), 0.25, fill=False, ls="--", color="k"))
        ax.set_title(f"{label}\nRMS {np.sqrt(np.mean(np.sum(d ** 2, axis=1))):.2f} mm")
        ax.set_xlabel("x - centre [mm]")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y - centre [mm]")
    axes[1].legend(loc="upper right")
    fig.suptitle(f"MUKCa Panda, held-out placement '{test}': ball FK positions about their socket centre "
                 "(dashed: 0.25 mm)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None, help="Write every figure to this JSON file.")
    parser.add_argument("--plot", type=Path, default=None, help="Write the before/after figure (PNG).")
    parser.add_argument("--prior-scale", choices=("evidence", "setup"), default=None,
                        help="[prior] scale for the run (default: the setup's, i.e. evidence)")
    parser.add_argument("--distance-sigma", type=float, default=None,
                        help="measurement.distance_sigma [m] for the run (default: the setup's, i.e. sigma)")
    args = parser.parse_args()
    if args.prior_scale is not None:
        for name, options in MODELS.items():
            MODELS[name] = replace(options, prior_scale=args.prior_scale)
    logging.disable(logging.WARNING)  # the shipped URDF references meshes that are not shipped
    folder = mukca_panda_dir()
    setup = folder / "mukca_panda.toml"
    if args.distance_sigma is not None:
        import tempfile

        text = setup.read_text().replace("[measurement]\n", f"[measurement]\ndistance_sigma = {args.distance_sigma!r}\n", 1)
        setup = Path(tempfile.mkdtemp()) / "mukca_panda.toml"
        setup.write_text(text)
    rig = load_rig(folder / "mukca_panda.urdf", setup)
    data = read_mukca(folder / "panda_3")
    places = list(data.placements)
    loo = [r for test in places for r in split_rows(rig, data, [p for p in places if p != test], [test], True)]
    one = [r for train in places for r in split_rows(rig, data, [train], [p for p in places if p != train], False)]
    print(markdown(loo, "Leave one placement out: train on the five others, test on the one named"))
    print(markdown(one, "Train on one placement, test on each other"))
    gap = max(max(abs(a - b) for a, b in zip(r["pinocchio"], r["calibrated"])) for r in loo)
    print(f"plain Pinocchio on the calibrated URDFs: largest difference from the estimator's figures {gap:.2e} m")
    times = [r["calibrated time_s"] for r in loo]
    print(f"calibration time on five placements (linear loss): median {np.median(times) * 1e3:.0f} ms")
    print(json.dumps({"leave_one_out": summary(loo), "train_on_one": summary(one)}, indent=1))
    if args.json:
        args.json.write_text(json.dumps({"leave_one_out": loo, "train_on_one": one, "pinocchio_gap_m": gap}, indent=1))
    if args.plot:
        plot(rig, data, places[0], args.plot)


if __name__ == "__main__":
    main()
