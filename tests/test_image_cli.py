"""The image commands end to end: calib simulate --images, calib spots, calib run --images, calib camera."""

from __future__ import annotations

import json
import tomllib
from functools import lru_cache

import numpy as np
import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.measurements.dataset import read_measurements
from tests.image_helpers import SMALL_SETUP, small_rig

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@lru_cache(maxsize=None)
def simulated(tmp_root: str, poses: int = 80, render: str = ""):
    """calib simulate --images into tmp_root (cached per folder)."""
    from pathlib import Path

    root = Path(tmp_root)
    r = invoke("simulate", "--setup", SMALL_SETUP, "--poses", poses, "--seed", 5, "--out", root / "data.csv",
               "--images", root / "img", *(("--render", render) if render else ()))
    assert r.exit_code == 0, r.output
    return root


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory):
    return simulated(str(tmp_path_factory.mktemp("sim")))


def test_run_images_within_1_1_of_the_true_spots_plus_noise(sim_dir):
    """simulate --images -> run --images: the images accepted are exactly those whose spots all lie at least
    edge_margin_mm inside the screen area, and the held-out error is within 1.1x of run --measurements on the
    simulated CSV of the same poses (the true spots plus the same noise), for every beam; report.md lists the
    images."""
    setup = small_rig().setup
    low = setup.screen.center - setup.screen.size / 2
    spots = read_measurements(sim_dir / "data.csv", small_rig()).spots
    inside = np.minimum(spots - low, low + setup.screen.size - spots).min(axis=(1, 2))
    keep = inside >= setup.spots.edge_margin_mm * 1e-3
    assert 70 <= keep.sum() < 80  # the seed puts some spots near the edge
    lines = (sim_dir / "data.csv").read_text().splitlines()
    header = [l for l in lines if l.startswith("#")] + [lines[2]]
    rows = [l for l in lines[3:] if l and not l.startswith("#")]
    (sim_dir / "kept.csv").write_text("\n".join(header + [r for r, k in zip(rows, keep) if k]) + "\n")
    a = invoke("run", "--setup", SMALL_SETUP, "--images", sim_dir / "img", "--test-fraction", 0.2, "--out",
               sim_dir / "with_images")
    b = invoke("run", "--setup", SMALL_SETUP, "--measurements", sim_dir / "kept.csv", "--test-fraction", 0.2, "--out",
               sim_dir / "with_csv")
    assert a.exit_code == 0 and b.exit_code == 0, a.output + b.output
    def held_out(name: str) -> dict:
        doc = next(iter(json.loads((sim_dir / name / "results.json").read_text())["sets"].values()))["figures"]
        return next(f for f in doc if f["set"] == "testing" and f["model"] == "calibrated")

    img, csv = held_out("with_images"), held_out("with_csv")
    assert img["poses"] == csv["poses"] == round(0.2 * keep.sum())
    for laser in ("l1", "l2", "l3"):
        assert img[f"{laser}_mean_mm"] <= 1.1 * csv[f"{laser}_mean_mm"], laser
    report = (sim_dir / "with_images" / "report.md").read_text()
    assert "### Images" in report and f"{keep.sum()} of 80 poses accepted" in report
    table = (sim_dir / "with_images" / "spots_report.csv").read_text()
    assert table.count(",accepted,") == keep.sum() and table.count(",rejected,edge,") == 80 - keep.sum()


def test_spots_writes_a_measurement_file_the_reader_takes(sim_dir, tmp_path):
    """calib spots writes a CSV that read_measurements accepts, each row after its '# image' comment, with
    spots within 1 mm of the simulated ones; --jobs 2 gives the same file."""
    out1, out2 = tmp_path / "one.csv", tmp_path / "two.csv"
    folder = copy_folder(sim_dir / "img", tmp_path / "img", 12)
    r = invoke("spots", "--setup", SMALL_SETUP, "--images", folder, "--out", out1, "--report", tmp_path / "r.csv")
    assert r.exit_code == 0, r.output
    r = invoke("spots", "--setup", SMALL_SETUP, "--images", folder, "--out", out2, "--report",
               tmp_path / "r2.csv", "--jobs", 2)
    assert r.exit_code == 0, r.output
    assert out1.read_text() == out2.read_text()
    rig = small_rig()
    got, truth = read_measurements(out1, rig), read_measurements(sim_dir / "data.csv", rig)
    assert len(got) == 12 and np.abs(got.spots - truth.spots[:12]).max() < 1e-3
    lines = out1.read_text().splitlines()
    assert lines[lines.index(next(l for l in lines if not l.startswith("#"))) + 1].startswith("# image 0000.png")


def test_one_image_per_laser(tmp_path):
    """--render per_laser=1 writes image_<laser> columns; calib spots labels each spot by its image."""
    root = simulated(str(tmp_path), 6, "per_laser=1,jpeg_quality=95")
    assert (root / "img" / "poses.csv").read_text().count("image_l1,image_l2,image_l3") == 1
    r = invoke("spots", "--setup", SMALL_SETUP, "--images", root / "img", "--out", root / "s.csv")
    assert r.exit_code == 0, r.output
    rig = small_rig()
    assert np.abs(read_measurements(root / "s.csv", rig).spots
                  - read_measurements(root / "data.csv", rig).spots).max() < 2e-3


def copy_folder(src, dst, n=3):
    dst.mkdir()
    lines = (src / "poses.csv").read_text().splitlines()
    header = next(i for i, l in enumerate(lines) if not l.startswith("#"))
    (dst / "poses.csv").write_text("\n".join(lines[header:header + 1 + n]) + "\n")
    for line in lines[header + 1:header + 1 + n]:
        name = line.split(",")[0]
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


@pytest.mark.parametrize("damage, expect", [
    ("missing", "image '0001.png' is not in"),
    ("unreadable", "0001.png: the image cannot be read"),
    ("unknown_column", "unknown column 'jj1'"),
    ("no_poses", "poses.csv: the poses file does not exist"),
    ("not_a_number", "'abc' is not a number"),
])
def test_bad_image_folders_exit_2(sim_dir, tmp_path, damage, expect):
    """Missing or unreadable images and bad poses.csv files exit 2 with a message naming the file."""
    folder = copy_folder(sim_dir / "img", tmp_path / "img")
    poses = folder / "poses.csv"
    if damage == "missing":
        (folder / "0001.png").unlink()
    elif damage == "unreadable":
        (folder / "0001.png").write_bytes(b"not an image at all")
    elif damage == "unknown_column":
        poses.write_text(poses.read_text().replace("j1,", "jj1,", 1))
    elif damage == "no_poses":
        poses.unlink()
    elif damage == "not_a_number":
        lines = poses.read_text().splitlines()
        cells = lines[2].split(",")
        cells[3] = "abc"
        lines[2] = ",".join(cells)
        poses.write_text("\n".join(lines) + "\n")
    r = invoke("spots", "--setup", SMALL_SETUP, "--images", folder, "--out", tmp_path / "out.csv")
    assert r.exit_code == 2, r.output
    assert expect in " ".join(r.output.split()), r.output
    assert "Traceback" not in r.output and not (tmp_path / "out.csv").exists()


@pytest.mark.parametrize("old, new, key", [
    ("matrix = [[546.875, 0.0, 319.5], [0.0, 546.875, 239.5], [0.0, 0.0, 1.0]]",
     "matrix = [[546.875, 0.0, 319.5], [0.0, 546.875, 239.5]]", "camera.matrix"),
    ("distortion = [-0.1, 0.0, 0.0, 0.0, 0.0]", "distortion = [-0.1, 0.0, 0.0]", "camera.distortion"),
    ("size = [640, 480]", "size = [640.5, 480]", "camera.size"),
    ('up = [0.0, 0.0, 1.0]', 'up = [0.0, 0.0, 1.0]\nfocal = 3', "camera.focal"),
    ('dictionary = "DICT_4X4_50"', 'dictionary = "DICT_4X4_55"', "screen.markers.dictionary"),
    ('facing = "-x"', 'facing = "x"', "screen.markers.facing"),
    ("ids = [0, 1, 2, 3, 4, 5]", "ids = [0, 1, 2, 3, 4]", "screen.markers.centers"),
])
def test_bad_camera_or_marker_keys_exit_2(sim_dir, tmp_path, old, new, key):
    """A camera section of the wrong shape, an unknown key or an unknown dictionary exits 2 naming the key."""
    text = SMALL_SETUP.read_text()
    assert old in text
    setup = tmp_path / "bad.toml"
    setup.write_text(text.replace(old, new))
    r = invoke("spots", "--setup", setup, "--images", sim_dir / "img", "--out", tmp_path / "out.csv")
    assert r.exit_code == 2, r.output
    assert f"key '{key}'" in " ".join(r.output.split()) and str(setup.name) in r.output, r.output


def test_setup_without_camera_exits_2(tmp_path):
    """calib simulate --images on a setup without [camera] exits 2 naming the section, before writing anything."""
    setup = tmp_path / "no_camera.toml"
    setup.write_text(SMALL_SETUP.read_text().split("[camera]")[0])
    r = invoke("simulate", "--poses", 3, "--out", tmp_path / "d.csv", "--images", tmp_path / "img",
               "--setup", setup)
    assert r.exit_code == 2 and "camera" in r.output, r.output
    assert not (tmp_path / "d.csv").exists() and not (tmp_path / "img").exists()


@lru_cache(maxsize=None)
def chessboard_folder(root: str, n: int):
    from pathlib import Path

    import cv2

    from calib.images.chessboard import Board, board_views, render_board
    from calib.images.render import RenderOptions, pixel_grid
    from calib.images.simulation import setup_camera

    camera, _, _ = setup_camera(small_rig())
    board, rng = Board(9, 6, 0.03), np.random.default_rng(11)
    xy = camera.normalized(pixel_grid(camera))
    folder = Path(root)
    for i, (r, t) in enumerate(board_views(board, camera, n, rng)):
        cv2.imwrite(str(folder / f"view{i:02d}.png"), render_board(camera, board, r, t, rng,
                                                                   RenderOptions(supersample=4), xy))
    return folder, camera


def test_camera_recovers_the_renderer(tmp_path):
    """15 rendered chessboard views: fx, fy, cx, cy within 0.5 % and k1 within 0.01 of the renderer's; the file
    written is a camera file the setup can name."""
    folder, truth = chessboard_folder(str(tmp_path), 15)
    out = tmp_path / "camera.toml"
    r = invoke("camera", "--images", folder, "--board", "9x6", "--square", 0.03, "--out", out)
    assert r.exit_code == 0, r.output
    assert "overall RMS" in r.output and r.output.count("RMS reprojection error") == 15
    from calib.images.camera import load_camera_file

    got = load_camera_file(out)
    k, k0 = got.matrix, truth.matrix
    for (i, j) in ((0, 0), (1, 1), (0, 2), (1, 2)):
        assert abs(k[i, j] - k0[i, j]) <= 0.005 * k0[i, j], (i, j, k[i, j], k0[i, j])
    assert abs(got.distortion[0] - truth.distortion[0]) < 0.01
    assert tomllib.loads(out.read_text())["views"] == 15


def test_camera_refuses_too_few_views(tmp_path):
    """Two views cannot determine the model: exit 2, no file."""
    folder, _ = chessboard_folder(str(tmp_path), 2)
    out = tmp_path / "camera.toml"
    r = invoke("camera", "--images", folder, "--board", "9x6", "--square", 0.03, "--out", out)
    assert r.exit_code == 2 and "at least 3" in r.output and not out.exists(), r.output


def test_camera_refuses_views_that_leave_the_model_undetermined(tmp_path):
    """Three nearly identical views leave the distortion undetermined: exit 2 naming the parameter."""
    import cv2

    folder, _ = chessboard_folder(str(tmp_path), 1)
    for i in (1, 2):
        cv2.imwrite(str(folder / f"copy{i}.png"), cv2.imread(str(folder / "view00.png")))
    r = invoke("camera", "--images", folder, "--board", "9x6", "--square", 0.03, "--out", tmp_path / "c.toml")
    assert r.exit_code == 2 and "do not determine" in r.output, r.output


def test_camera_bad_board_option_exits_2(tmp_path):
    """--board must be COLSxROWS."""
    r = invoke("camera", "--images", tmp_path, "--board", "nine", "--square", 0.03, "--out", tmp_path / "c.toml")
    assert r.exit_code == 2 and "--board" in r.output


def test_camera_page_example_runs(tmp_path, monkeypatch):
    """docs/camera.md's Python example runs and prints an accepted image with spots within 1 mm."""
    import contextlib
    import io
    import re
    from pathlib import Path

    monkeypatch.chdir(tmp_path)
    page = Path(__file__).resolve().parent.parent / "docs" / "camera.md"
    blocks = re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)
    assert len(blocks) == 1
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(blocks[0], "camera.md", "exec"), {})
    assert out.getvalue().split() == ["True", "6", "True"]


@pytest.mark.parametrize("args, expect", [
    (("simulate", "--poses", 2, "--render", "spot_size=3"), "unknown render setting"),
    (("simulate", "--poses", 2, "--render", "jpeg_quality=0"), "between 1 and 100"),
    (("run", "--measurements", "x.csv"), "not both"),
])
def test_bad_image_options_exit_2(tmp_path, args, expect):
    """A bad --render setting, or --images with --measurements, exits 2 before any output."""
    out = ("--out", tmp_path / "d.csv") if args[0] == "simulate" else ("--out", tmp_path / "res")
    r = invoke(*args, "--setup", SMALL_SETUP, "--images", tmp_path / "img", *out)
    assert r.exit_code == 2 and expect in r.output, r.output
    assert not any(tmp_path.iterdir())


def test_report_written_when_no_image_is_accepted(sim_dir, tmp_path):
    """A [spots] contrast no spot reaches: calib spots exits 2 without the measurement file, and the report is
    there, every image rejected as missing, with one summary line per reason and the homography's residual."""
    setup = tmp_path / "setup.toml"
    text = SMALL_SETUP.read_text()
    setup.write_text(text.replace("[spots]\n", "[spots]\nmin_contrast = 0.9\n"))
    out, report = tmp_path / "spots.csv", tmp_path / "report.csv"
    r = invoke("spots", "--setup", setup, "--images", sim_dir / "img", "--out", out, "--report", report)
    assert r.exit_code == 2 and "no image was accepted" in r.output
    assert not out.exists()
    lines = report.read_text().splitlines()
    assert "# missing: 80 images: a spot is missing" in lines
    rows = [l for l in lines if not l.startswith("#")][1:]
    assert len(rows) == 80 and all(",rejected,missing," in row for row in rows)
    header = lines[[i for i, l in enumerate(lines) if not l.startswith("#")][0]].split(",")
    rms = [float(row.split(",")[header.index("homography_rms_px")]) for row in rows]
    assert max(rms) < 1.0


def _blank_folder(sim_dir, dst, n=3):
    """A copy of n poses whose images are all grey (no marker, no spot: every image is rejected)."""
    import cv2

    folder = copy_folder(sim_dir / "img", dst, n)
    for image in folder.glob("*.png"):
        gray = cv2.imread(str(image), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(image), np.full_like(gray, 128))
    return folder


def test_every_image_rejected_writes_the_report_first(sim_dir, tmp_path):
    """When no image is accepted, `calib spots` and `calib run --images` exit 2 naming the per-image report, and
    that report is written (every image with its reason); no measurement file, no calibration output."""
    folder = _blank_folder(sim_dir, tmp_path / "img")
    r = invoke("spots", "--setup", SMALL_SETUP, "--images", folder, "--out", tmp_path / "s.csv", "--report",
               tmp_path / "why.csv")
    assert r.exit_code == 2, r.output
    assert f"see the reasons in the report {tmp_path / 'why.csv'}" in r.output.replace("\n", "")
    assert not (tmp_path / "s.csv").exists()
    rows = [l for l in (tmp_path / "why.csv").read_text().splitlines() if l.startswith("000")]
    assert len(rows) == 3 and not any("accepted" in l for l in rows), rows
    out = tmp_path / "run_out"
    r = invoke("run", "--setup", SMALL_SETUP, "--images", folder, "--out", out)
    assert r.exit_code == 2, r.output
    assert sorted(p.name for p in out.iterdir()) == ["spots_report.csv"]
    assert (out / "spots_report.csv").read_text() == (tmp_path / "why.csv").read_text()
