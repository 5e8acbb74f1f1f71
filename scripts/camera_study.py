"""Spot accuracy of the image pipeline on rendered images of MyBot, and the figures of docs/camera.md.

    python scripts/camera_study.py [--poses 100] [--variant-poses 40] [--json FILE] [--figures DIR]
    python scripts/camera_study.py --end-to-end [--poses 150] [--work DIR]

The reference setting is robots/mybot/mybot.toml's camera: 4096 x 3000 px, f = 3500 px, k1 = -0.1, 3.8 m from the
screen, spot sigma 4 px, sensor noise 2/255, JPEG quality 95, MyBot with the paper's errors (every length +10 mm,
every angle +1 deg). Images show the true spots (no measurement noise is added), so every error is the pipeline's.
Each row of the table changes one thing from the reference: spot size, sensor noise or distortion (the distortion
changes both the renderer and the camera model given to the pipeline, as a calibrated camera would).

``--chessboard`` renders 15 views of a 9 x 6 board (30 mm squares) with the setup's camera, at full size and at
640 x 480 (the test's size), runs the ``calib camera`` fit and prints its errors against the renderer's model.

``--room`` renders the rig as a photo holds it (12 MP, JPEG 95): a grey board (albedo 0.7) that ends on a wall
darker (0.3) or lighter (0.95) than it, a bright lamp on the wall, vignetting, the arm and the laser module in front
of the screen; one image per pose with the three spots, and one per laser; and red spots on the grey board in colour
images (found in the red channel). It reports the acceptance of the images whose three spots lie on the board at
least 2 cm from the edge of the ``[screen]`` area, 5 cm from any marker and 2 cm from the arm in the image, the
reasons of every rejection, the labels, the errors against the renderer's truth and the time per image.

``--end-to-end`` runs the commands: ``calib simulate --images`` (with the setup's measurement noise), then
``calib run --images`` and ``calib run --measurements`` on the simulated CSV, and compares their held-out errors
(against the measured spots, as report.md shows them, and against the true spots from the truth file).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from calib.images.camera import CameraModel  # noqa: E402
from calib.images.extract import extract_image  # noqa: E402
from calib.images.render import RenderOptions, encode, render_spots, screen_scene  # noqa: E402
from calib.images.simulation import setup_camera  # noqa: E402
from calib.measurements.kinds.laser_screen import laser_screen  # noqa: E402
from calib.measurements.simulation import simulate  # noqa: E402
from calib.model.bundled import mybot_urdf  # noqa: E402
from calib.model.noise import NoiseModel  # noqa: E402
from calib.model.rig import load_rig  # noqa: E402

REFERENCE = {"spot_sigma_px": 4.0, "noise_255": 2.0, "k1": -0.1, "jpeg": 95}
VARIANTS = [("spot_sigma_px", 2.0), ("spot_sigma_px", 8.0), ("noise_255", 1.0), ("noise_255", 4.0),
            ("noise_255", 8.0), ("k1", 0.0), ("k1", -0.2), ("jpeg", None)]


def decode(data: bytes) -> np.ndarray:
    import cv2

    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)


def run_setting(rig, setting: dict, n: int, seed: int, keep_image: bool = False) -> dict:
    """Render n poses with ``setting``, extract, compare with the true spots."""
    camera, layout, pose = setup_camera(rig, for_rendering=True)
    camera = CameraModel(camera.size, camera.matrix, np.array([setting["k1"], 0, 0, 0, 0.0]))
    options = RenderOptions(spot_sigma_px=setting["spot_sigma_px"], noise=setting["noise_255"] / 255.0,
                            jpeg_quality=setting["jpeg"])
    t = time.perf_counter()
    scene = screen_scene(camera, pose, layout, options)
    scene_s = time.perf_counter() - t
    sim = simulate(rig, n, np.random.default_rng(seed), errors="paper", noise=NoiseModel("none"))
    _, beams = laser_screen(rig).beams(sim.measurements.q, sim.dk_true)
    predicted = laser_screen(rig).spots(sim.measurements.q)
    rng = np.random.default_rng(seed + 1)
    errors, rejected, wrong, times, example = [], {}, 0, [], None
    for i in range(n):
        gray = decode(encode(render_spots(scene, sim.true_spots[i], beams[i], rng), options.jpeg_quality))
        t = time.perf_counter()
        r = extract_image(gray, camera, layout, len(rig.frame_names), predicted[i])
        times.append(time.perf_counter() - t)
        if not r.accepted:
            for code in r.reasons:
                rejected[code] = rejected.get(code, 0) + 1
            continue
        e = r.spots_screen - sim.true_spots[i]
        nearest = np.argmin(np.linalg.norm(r.spots_screen[:, None] - sim.true_spots[i][None], axis=-1), axis=1)
        wrong += int(np.any(nearest != np.arange(len(rig.frame_names))))
        errors.append(e)
        if keep_image and example is None:
            example = (gray, r, sim.true_spots[i])
    e = np.array(errors).reshape(-1, 2) * 1e3
    d = np.linalg.norm(e, axis=1)
    out = {"setting": setting, "poses": n, "accepted": len(errors), "rejected": rejected, "wrong_labels": wrong,
           "rms_mm": float(np.sqrt(np.mean(d**2))) if len(d) else None, "max_mm": float(d.max()) if len(d) else None,
           "rms_per_axis_mm": e.std(axis=0).tolist() if len(d) else None,
           "median_extract_s": float(np.median(times)), "scene_s": scene_s,
           "mm_per_px": float(np.linalg.norm(pose.position - [0, *rig.setup.camera.look_at[1:]])
                              / camera.matrix[0, 0] * 1e3)}
    return out, example


ROOM = dict(white=0.7, board=(-1.85, -1.7, 2.45, 1.3), lamp=(2.2, 1.37, 0.04), vignetting=0.3, arm=0.25,
            jpeg_quality=95)
ROOM_SCENES = [("wall darker than the board", {"wall": 0.3}, False),
               ("wall lighter than the board", {"wall": 0.95}, False),
               ("one image per laser, dark wall", {"wall": 0.3}, True),
               ("red spots, colour JPEG, dark wall", {"wall": 0.3, "spot_bgr": (0.05, 0.1, 1.0)}, False)]


def room(rig, n: int, seed: int, per_laser_n: int) -> list[dict]:
    """Every room scene: acceptance on the eligible images, reasons, labels, errors, time."""
    import cv2

    from calib.images.extract import ExtractionOptions
    from calib.images.render import arm_mask
    from calib.images.search import ScreenArea, marker_distance

    camera, layout, pose = setup_camera(rig, for_rendering=True)
    area = ScreenArea.from_center(rig.setup.screen.center, rig.setup.screen.size)
    rows = []
    for title, extra, per_laser in ROOM_SCENES:
        options = RenderOptions(**{**ROOM, **extra})
        t = time.perf_counter()
        scene = screen_scene(camera, pose, layout, options)
        scene_s = time.perf_counter() - t
        spec = rig.setup.spots
        eo = ExtractionOptions.from_spec(spec, channel="red" if options.spot_bgr else spec.channel)
        m = per_laser_n if per_laser else n
        sim = simulate(rig, m, np.random.default_rng(seed), errors="paper", noise=NoiseModel("none"))
        origins, beams = laser_screen(rig).beams(sim.measurements.q, sim.dk_true)
        predicted = laser_screen(rig).spots(sim.measurements.q)
        rng = np.random.default_rng(seed + 1)
        mm_px = float(np.linalg.norm(pose.position - [0, *rig.setup.camera.look_at[1:]]) / camera.matrix[0, 0])
        out = {"scene": title, "poses": m, "per_laser": per_laser, "eligible": 0, "eligible_accepted": 0,
               "accepted": 0, "wrong_labels": 0, "rejected": {}, "eligible_rejected": {}, "errors_mm": [],
               "all_accepted_errors_mm": [], "times_s": [], "scene_s": scene_s}
        for i in range(m):
            truth = sim.true_spots[i]
            hidden = arm_mask(scene, origins[i, 0])
            clear = cv2.distanceTransform((~hidden).astype(np.uint8), cv2.DIST_L2, 5)
            px = camera.project(pose.to_camera(np.column_stack([np.zeros(len(truth)), truth])))
            inside = np.all((px >= 0) & (px < camera.size), axis=1)
            arm_m = [clear[int(p[1]), int(p[0])] * mm_px if ok else 0.0 for p, ok in zip(px, inside)]
            eligible = bool(area.inside_distance(truth).min() >= 0.02 and marker_distance(layout, truth).min() >= 0.05
                            and min(arm_m) >= 0.02)
            groups = [[j] for j in range(len(rig.frame_names))] if per_laser else [list(range(len(rig.frame_names)))]
            found, ok, reasons = [], True, []
            for beams_in in groups:
                image = render_spots(scene, truth[beams_in], beams[i, beams_in], rng, module_screen=origins[i, 0])
                data = encode(image, options.jpeg_quality)
                image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
                t = time.perf_counter()
                r = extract_image(image, camera, layout, len(beams_in), predicted[i, beams_in], eo, area=area)
                out["times_s"].append(time.perf_counter() - t)
                ok &= r.accepted
                reasons += list(r.reasons)
                if r.accepted:
                    found.append(r.spots_screen)
            out["eligible"] += eligible
            if not ok:
                for code in set(reasons):
                    out["rejected"][code] = out["rejected"].get(code, 0) + 1
                    if eligible:
                        out["eligible_rejected"][code] = out["eligible_rejected"].get(code, 0) + 1
                continue
            spots = np.concatenate(found)
            out["accepted"] += 1
            out["eligible_accepted"] += eligible
            nearest = np.argmin(np.linalg.norm(spots[:, None] - truth[None], axis=-1), axis=1)
            out["wrong_labels"] += int(np.any(nearest != np.arange(len(rig.frame_names))))
            e = (np.linalg.norm(spots - truth, axis=1) * 1e3).tolist()
            out["all_accepted_errors_mm"] += e
            if eligible:
                out["errors_mm"] += e
        e, a = np.array(out["errors_mm"]), np.array(out["all_accepted_errors_mm"])
        out.update({"rms_mm": float(np.sqrt(np.mean(e**2))) if len(e) else None,
                    "max_mm": float(e.max()) if len(e) else None,
                    "max_any_accepted_mm": float(a.max()) if len(a) else None,
                    "median_extract_s": float(np.median(out["times_s"])), "max_extract_s": float(max(out["times_s"]))})
        print(room_table([out]).splitlines()[-1], flush=True)
        rows.append(out)
    return rows


def room_table(rows: list[dict]) -> str:
    lines = ["| Scene | Poses | Eligible | Accepted (eligible) | Accepted (all) | Rejected, by reason | Wrong labels | "
             "RMS [mm] | Max [mm] | Max, any accepted [mm] | Median / max time [s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rej = ", ".join(f"{k}: {v}" for k, v in sorted(r["rejected"].items())) or "none"
        f = (lambda v: "—" if v is None else f"{v:.3f}")
        lines.append(f"| {r['scene']} | {r['poses']} | {r['eligible']} | {r['eligible_accepted']} "
                     f"({100 * r['eligible_accepted'] / max(r['eligible'], 1):.0f} %) | {r['accepted']} | {rej} | "
                     f"{r['wrong_labels']} | {f(r['rms_mm'])} | {f(r['max_mm'])} | {f(r['max_any_accepted_mm'])} | "
                     f"{r['median_extract_s']:.3f} / {r['max_extract_s']:.3f} |")
    return "\n".join(lines)


def table(rows: list[dict]) -> str:
    lines = ["| Spot σ [px] | Noise [/255] | k1 | JPEG | Poses | Rejected | Wrong labels | RMS [mm] | Max [mm] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s = r["setting"]
        lines.append(f"| {s['spot_sigma_px']:g} | {s['noise_255']:g} | {s['k1']:g} | {s['jpeg'] or 'PNG'} | "
                     f"{r['poses']} | {_rejected(r)} | {r['wrong_labels']} | "
                     f"{r['rms_mm']:.3f} | {r['max_mm']:.3f} |")
    return "\n".join(lines)


def _rejected(row: dict) -> str:
    n = row["poses"] - row["accepted"]
    return f"{n} ({', '.join(f'{k}: {v}' for k, v in row['rejected'].items())})" if n else "0"


def detections_figure(example, layout_path: Path, rig) -> None:
    """The reference image, shrunk, with markers, their ids and the labelled spots drawn; zooms on the spots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from calib.images.homography import detect_markers

    gray, result, truth = example
    camera, layout, _ = setup_camera(rig)
    found = detect_markers(gray, layout)
    fig = plt.figure(figsize=(12, 6.4))
    ax = fig.add_axes([0.0, 0.0, 0.62, 1.0])
    ax.imshow(gray, cmap="gray", vmin=0, vmax=255)
    for marker, quad in zip(found.ids, found.corners_px):
        ax.plot(*np.vstack([quad, quad[:1]]).T, color="lime", lw=1)
        ax.plot(*quad[0], "o", color="red", ms=3)
        ax.text(*quad.mean(axis=0), f"id {marker}", color="yellow", fontsize=8, ha="center", va="center")
    for name, px in zip(rig.frame_names, result.spots_px):
        ax.plot(*px, "+", color="cyan", ms=14, mew=1.2)
        ax.text(px[0] + 60, px[1] - 60, name, color="cyan", fontsize=10)
    ax.set_axis_off()
    ax.set_title("rendered 4096x3000 JPEG-95 image; markers (red dot: corner 0) and labelled spots", fontsize=9)
    for k, (name, px, yz, true) in enumerate(zip(rig.frame_names, result.spots_px, result.spots_screen, truth)):
        sub = fig.add_axes([0.68, 0.70 - 0.33 * k, 0.25, 0.24])
        c, r = int(px[0]), int(px[1])
        sub.imshow(gray[r - 20:r + 21, c - 20:c + 21], cmap="gray", extent=(c - 20.5, c + 20.5, r + 20.5, r - 20.5))
        sub.plot(*px, "+", color="cyan", ms=12)
        err = np.linalg.norm(yz - true) * 1e3
        sub.set_title(f"{name}: 41 x 41 px around the spot, error {err:.3f} mm", fontsize=8)
        sub.set_xticks([c - 15, c, c + 15])
        sub.set_yticks([r - 15, r, r + 15])
        sub.tick_params(labelsize=7)
    fig.savefig(layout_path, dpi=110)
    plt.close(fig)


def convention_figure(path: Path) -> None:
    """A marker drawn on the screen's (y, z) axes for both facings, with OpenCV's corner numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from calib.images.markers import marker_layout
    from calib.model.setup_file import MarkerSpec

    fig, axes = plt.subplots(1, 2, figsize=(9, 4.3))
    for ax, facing in zip(axes, ("+x", "-x")):
        layout = marker_layout(MarkerSpec("DICT_4X4_50", 0.2, (0,), np.array([[0.0, 0.0]]), facing))
        cells = layout.cells(0)
        n = cells.shape[0]
        s = layout.size
        for row in range(n):
            for col in range(n):
                y0 = (col / n * s - s / 2) * layout.right
                z0 = s / 2 - (row + 1) / n * s
                w = s / n * layout.right
                ax.add_patch(plt.Rectangle((min(y0, y0 + w), z0), abs(w), s / n,
                                           color="white" if cells[row, col] else "black"))
        for k, (y, z) in enumerate(layout.corners()[0]):
            names = ["top-left", "top-right", "bottom-right", "bottom-left"]
            ax.plot(y, z, "o", color="red")
            ax.annotate(f"{k}: {names[k]}\n({'yc' if abs(y) < 1e-9 else ('yc+s/2' if y > 0 else 'yc-s/2')}, "
                        f"{'zc+s/2' if z > 0 else 'zc-s/2'})", (y, z), textcoords="offset points",
                        xytext=(8 if y > 0 else -8, 10 if z > 0 else -22), ha="left" if y > 0 else "right",
                        fontsize=8, color="darkred")
        ax.set_xlim(-0.25, 0.25)
        ax.set_ylim(-0.2, 0.2)
        ax.set_aspect("equal")
        ax.set_facecolor("#dddddd")
        ax.set_xlabel("y [m] (screen frame)")
        ax.set_ylabel("z [m]")
        ax.set_title(f'facing = "{facing}": read from the {facing} side\nright = {"+" if facing == "+x" else "-"}y, '
                     "up = +z (drawn as seen from +x)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


ROOM_RENDER = "white=0.7,wall=0.3,board=-1.85:-1.7:2.45:1.3,lamp=2.2:1.37:0.04,vignetting=0.3,arm=0.25"
"""``--render`` text of the dark-wall room scene (ROOM), for ``--end-to-end --room``."""


def end_to_end(poses: int, work: Path, seed: int, room: bool = False) -> dict:
    """simulate --images, run --images, run --measurements at full size; the held-out errors.

    With ``room``, the images show the room (board edges, wall, lamp, vignetting, arm) and ``run --measurements``
    reads the simulated CSV of the poses ``run --images`` accepted, so that both calibrate on the same poses.
    """
    work.mkdir(parents=True, exist_ok=True)
    calib = [sys.executable, "-m", "calib"]
    t = time.perf_counter()
    subprocess.run([*calib, "simulate", "--poses", str(poses), "--seed", str(seed), "--out", str(work / "data.csv"),
                    "--images", str(work / "img"), "--render", "jpeg_quality=95" + ("," + ROOM_RENDER if room else ""),
                    "--force"], check=True)
    render_s = time.perf_counter() - t
    t = time.perf_counter()
    subprocess.run([*calib, "run", "--images", str(work / "img"), "--out", str(work / "with_images"), "--force"],
                   check=True, stdout=subprocess.DEVNULL)
    images_s = time.perf_counter() - t
    csv = work / "data.csv"
    if room:  # the same poses as run --images: the rows of the accepted images
        report = (work / "with_images" / "spots_report.csv").read_text().splitlines()
        ok = {int(r.split(",")[1]) for r in report if ",accepted," in r}
        lines = csv.read_text().splitlines()
        head = [l for l in lines if l.startswith("#")] + [lines[2]]
        rows = [l for l in lines[3:] if l and not l.startswith("#")]
        from calib.images.poses import read_pose_images

        pose_lines = list(read_pose_images(work / "img", load_rig(mybot_urdf()).joint_names,
                                           load_rig(mybot_urdf()).frame_names).lines)
        csv = work / "data_accepted.csv"
        csv.write_text("\n".join(head + [r for r, line in zip(rows, pose_lines) if line in ok]) + "\n")
    subprocess.run([*calib, "run", "--measurements", str(csv), "--out", str(work / "with_csv"),
                    "--force"], check=True, stdout=subprocess.DEVNULL)
    rig = load_rig(mybot_urdf())
    truth = json.loads((work / "data.truth.json").read_text())
    dk_true = np.array([p["true"] for p in truth["parameters"]])
    out = {"poses": poses, "render_s": render_s, "run_images_s": images_s}
    for name in ("with_images", "with_csv"):
        res = json.loads((work / name / "results.json").read_text())
        estimate = np.array([p["estimate"] for p in res["parameters"]])
        from calib.measurements.dataset import read_measurements

        data = read_measurements(csv, rig)
        test = np.array(res["split"]["testing_lines"])
        if name == "with_images":  # lines are poses.csv lines: map them to the CSV's poses by joint values
            from calib.images.poses import read_pose_images

            pi = read_pose_images(work / "img", rig.joint_names, rig.frame_names)
            qs = pi.q[np.isin(pi.lines, test)]
        else:
            qs = data.q[np.isin(data.lines, test)]
        d = np.linalg.norm(laser_screen(rig).spots(qs, estimate, check=False) - laser_screen(rig).spots(qs, dk_true, check=False), axis=-1)
        out[name] = {"testing_after_vs_measured_mm": {l: res["sets"]["testing"]["after"][l]["mean"]
                                                      for l in rig.frame_names},
                     "testing_vs_true_mean_mm": float(d.mean() * 1e3), "accepted": res["sets"]["calibration"]["poses"]
                     + res["sets"]["testing"]["poses"]}
    out["ratio_vs_measured"] = {l: out["with_images"]["testing_after_vs_measured_mm"][l]
                                / out["with_csv"]["testing_after_vs_measured_mm"][l] for l in rig.frame_names}
    out["ratio_vs_true"] = out["with_images"]["testing_vs_true_mean_mm"] / out["with_csv"]["testing_vs_true_mean_mm"]
    return out


def chessboard(views: int, seed: int) -> dict:
    """calib camera's fit on rendered views, full size and 640 x 480, against the renderer's camera."""
    from calib.images.chessboard import Board, board_views, calibrate_camera, render_board
    from calib.images.render import pixel_grid

    rig = load_rig(mybot_urdf())
    full, _, _ = setup_camera(rig)
    small = CameraModel((640, 480), np.diag([640 / 4096, 640 / 4096, 1.0]) @ full.matrix, full.distortion)
    small = CameraModel(small.size, small.matrix + np.array([[0, 0, 319.5 - small.matrix[0, 2]],
                                                             [0, 0, 239.5 - small.matrix[1, 2]], [0, 0, 0]]),
                        small.distortion)
    out = {}
    for name, camera in (("4096x3000", full), ("640x480", small)):
        board, rng = Board(9, 6, 0.03), np.random.default_rng(seed)
        xy = camera.normalized(pixel_grid(camera))
        images = [(f"view{i:02d}", render_board(camera, board, r, t, rng, xy=xy))
                  for i, (r, t) in enumerate(board_views(board, camera, views, rng))]
        fit = calibrate_camera(images, board)
        k, k0 = fit.camera.matrix, camera.matrix
        out[name] = {"rms_px": fit.rms_px, "found": len(fit.per_view_rms_px),
                     **{f"{p}_error_percent": float(100 * (k[i, j] - k0[i, j]) / k0[i, j])
                        for p, (i, j) in (("fx", (0, 0)), ("fy", (1, 1)), ("cx", (0, 2)), ("cy", (1, 2)))},
                     "k1": float(fit.camera.distortion[0]), "k1_error": float(fit.camera.distortion[0]
                                                                              - camera.distortion[0])}
        print(name, json.dumps(out[name]), flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poses", type=int, default=100)
    ap.add_argument("--variant-poses", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--figures", type=Path, help="write camera_detections.png and corner_convention.png here")
    ap.add_argument("--end-to-end", action="store_true")
    ap.add_argument("--chessboard", action="store_true")
    ap.add_argument("--room", action="store_true", help="the rig in a room: board edge, wall, arm, lamp, light")
    ap.add_argument("--per-laser-poses", type=int, default=15)
    ap.add_argument("--work", type=Path, default=Path("camera_e2e"))
    args = ap.parse_args()
    import cv2

    cv2.setNumThreads(1)
    if args.chessboard:
        out = chessboard(15, args.seed)
    elif args.room and not args.end_to_end:
        rows = room(load_rig(mybot_urdf()), args.poses, args.seed, args.per_laser_poses)
        print(room_table(rows))
        out = {"rows": [{k: v for k, v in r.items() if k not in ("errors_mm", "all_accepted_errors_mm", "times_s")}
                        for r in rows]}
    elif args.end_to_end:
        out = end_to_end(args.poses, args.work, args.seed, args.room)
        print(json.dumps(out, indent=1))
    else:
        rig = load_rig(mybot_urdf())
        rows = []
        ref, example = run_setting(rig, REFERENCE, args.poses, args.seed, keep_image=args.figures is not None)
        rows.append(ref)
        print(table(rows), flush=True)
        for key, value in VARIANTS:
            row, _ = run_setting(rig, {**REFERENCE, key: value}, args.variant_poses, args.seed + 10)
            rows.append(row)
            print(table(rows[-1:]).splitlines()[-1], flush=True)
        print(table(rows))
        out = {"rows": rows}
        if args.figures is not None:
            args.figures.mkdir(parents=True, exist_ok=True)
            detections_figure(example, args.figures / "camera_detections.png", rig)
            convention_figure(args.figures / "corner_convention.png")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
