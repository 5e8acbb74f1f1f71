"""The meshcat view of the rig: scene geometry, animation, HTML export, the CLI,
and real rendering in headless Chromium (static file and live server)."""

from __future__ import annotations

import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import umsgpack
from PIL import Image
from typer.testing import CliRunner

from calib.viz import show as viz
from calib.cli import app
from calib.model.bundled import example_robot_data_dir, mybot_urdf
from calib.errors import InputError
from calib.files import OutputExists
from calib.model.rig import load_rig
from calib.measurements.simulation import simulate, write_simulation
from calib.model.transforms import inverse
from calib.model.urdf import load_robot
from calib.model.urdf_writer import calibrated_urdf, write_calibrated_urdf
from calib.viz.draw import decompose, segments
from calib.viz.results import results_calibration
from calib.viz.robot import drawn_links
from calib.viz.scene import Palette, SceneOptions, auto_error_scale, build_scene, rgb


def simulated(rig, poses: int, seed: int):
    """What `calib show` draws without --measurements: ``poses`` seeded poses with the paper's errors and noise."""
    from calib.measurements.simulated import simulate_data
    from calib.measurements.stack import RigStack

    sim = simulate_data(RigStack.of(rig), poses, np.random.default_rng(seed), errors="paper")
    return sim.data.sets[sim.stack.names[0]]


def spots(scene):
    """The arrays behind a spots scene: measured spots, each model's beams and spots."""
    return scene.view.details

from browser import Browser, find_chromium, group_alive
from calib.measurements.kinds.laser_screen import laser_screen

ROOT = Path(__file__).resolve().parent.parent
PANDA_SETUP = ROOT / "robots" / "panda" / "panda.toml"
MESHES = "(() => { let n = 0; viewer.scene.traverse(o => { if (o.isMesh) n++; }); return n; })()"


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def dataset(mybot, tmp_path_factory):
    """12 simulated poses with the paper's errors, their CSV and a results.json holding the true errors."""
    folder = tmp_path_factory.mktemp("viz")
    sim = simulate(mybot, 12, np.random.default_rng(3), errors="paper")
    csv, truth = folder / "data.csv", folder / "data.truth.json"
    write_simulation(mybot, sim, csv, truth)
    results = folder / "results.json"
    entries = [{"name": n, "estimate": float(v), "std": 1e-4} for n, v in zip(mybot.parameters.names, sim.dk_true)]
    results.write_text(json.dumps({"parameters": entries}))
    return sim, csv, results


@pytest.fixture(scope="module")
def scene(mybot, dataset):
    """The scene of the data set with its calibration (the true errors)."""
    sim = dataset[0]
    return build_scene(mybot, sim.measurements, sim.dk_true, calibrated_urdf=calibrated_urdf(mybot, sim.dk_true))


def _messages(recorder, kind):
    return [umsgpack.unpackb(data) for k, _, data in recorder.messages if k == kind]


# ---------------------------------------------------------------- geometry
def test_segments_put_the_unit_cylinder_between_the_end_points(rng):
    """segments() maps meshcat's unit cylinder (y from -1/2 to 1/2) exactly onto a-b, with a proper rotation."""
    a, b = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    a[0], b[0] = [0, 0, 0], [3, 0, 0]  # along x, where the helper axis switches
    T = segments(a, b)
    np.testing.assert_allclose(T[:, :3, :3] @ [0, -0.5, 0] + T[:, :3, 3], a, atol=1e-12)
    np.testing.assert_allclose(T[:, :3, :3] @ [0, 0.5, 0] + T[:, :3, 3], b, atol=1e-12)
    _, _, scale = decompose(T)
    np.testing.assert_allclose(scale[:, 1], np.linalg.norm(b - a, axis=1), rtol=1e-12)
    R = T[:, :3, :3] / scale[:, None, :]
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_decompose_recomposes_the_placement(rng):
    """Position, quaternion (x, y, z, w) and scale given to the animation rebuild each placement."""
    import pinocchio as pin

    T = np.array([pin.SE3.Random().homogeneous for _ in range(10)])
    T[:, :3, :3] *= rng.uniform(0.1, 3.0, size=(10, 1, 3))
    position, quat, scale = decompose(T)
    for i in range(10):
        R = pin.Quaternion(quat[i, 3], *quat[i, :3]).toRotationMatrix()
        np.testing.assert_allclose(R * scale[i], T[i, :3, :3], atol=1e-12)
    np.testing.assert_allclose(position, T[:, :3, 3])


def test_auto_error_scale_is_the_largest_1_2_5_step_that_fits():
    """The automatic error scale keeps the longest line within 15 % of the screen and is the largest such step."""
    size = np.array([3.0, 2.0])
    for longest, expected in [(0.3, 1.0), (0.004, 50.0), (0.0015, 200.0), (0.0, 1.0), (1.0, 1.0)]:
        errors = np.array([[[longest, 0.0], [0.0, longest / 2]]])
        assert auto_error_scale(errors, size) == expected


# ---------------------------------------------------------------- scene
def test_scene_predicts_the_rigs_spots_and_beams(mybot, dataset, scene):
    """Nominal and calibrated spots are the laser screen's spots without and with dk; each beam ends on its spot, on the screen."""
    sim = dataset[0]
    q = sim.measurements.q
    d = spots(scene)
    np.testing.assert_allclose(d.nominal.spots, laser_screen(mybot).spots(q), atol=1e-12)
    np.testing.assert_allclose(d.calibrated.spots, laser_screen(mybot).spots(q, sim.dk_true), atol=1e-12)
    p, z = laser_screen(mybot).beams(q, sim.dk_true)
    np.testing.assert_allclose(d.display.sources, p, atol=1e-12)
    ends = d.display.beam_ends
    assert np.all(ends[..., 0] == 0.0)
    along = np.einsum("nli,nli->nl", ends - p, z)
    np.testing.assert_allclose(ends, p + along[..., None] * z, atol=1e-9)  # on the beam line
    assert np.all(along > 0)
    assert scene.display is scene.calibrated and d.display is d.calibrated
    np.testing.assert_allclose(scene.mark("spots/calibrated/l2").points[:, 1:], d.calibrated.spots[:, 1], atol=0)


def test_calibration_with_true_errors_leaves_only_the_camera_noise(scene):
    """With the true errors the calibrated RMS error is the noise's (uniform 2 mm: about 1.6 mm); nominal is cm."""
    assert scene.view.rms["nominal"] > 0.02
    assert 0.8e-3 < scene.view.rms["calibrated"] < 2.5e-3
    assert scene.view.rms["calibrated"] == spots(scene).rms_error(spots(scene).calibrated)
    assert scene.view.error_scales["calibrated"] > scene.view.error_scales["nominal"]


def test_without_measurements_the_scene_is_simulated_with_paper_errors_and_seeded(mybot):
    """No measurement file: `calib show` simulates `poses` seeded poses; measured and nominal spots differ visibly,
    and the scene says it was simulated, with which seed."""
    a = build_scene(mybot, simulated(mybot, 5, 7), simulated_seed=7)
    b = build_scene(mybot, simulated(mybot, 5, 7), simulated_seed=7)
    c = build_scene(mybot, simulated(mybot, 5, 8), simulated_seed=8)
    assert a.simulated and a.n_poses == 5 and a.calibrated is None and a.seed == 7
    assert "seed 7" in viz.summary(a)[0] and "paper's errors" in viz.summary(a)[0]
    np.testing.assert_array_equal(spots(a).measured, spots(b).measured)
    assert not np.allclose(spots(a).measured, spots(c).measured)
    assert a.view.rms["nominal"] > 0.02  # > 2 cm: the paper's errors, not just noise


def test_the_viewer_neither_simulates_nor_writes_urdfs(mybot, dataset):
    """The viewer draws what its caller passes: no calib.viz module imports the simulation or the URDF writer,
    and a calibration as dk without its URDF text is refused with a message saying what to pass."""
    import ast

    for path in (ROOT / "calib" / "viz").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                names = {a.name for a in node.names}
                assert node.module != "calib.measurements.simulation", path
                assert node.module != "calib.model.urdf_writer", path  # the URDF writer (and yourdfpy) stay out
    sim = dataset[0]
    with pytest.raises(InputError, match="calibrated_urdf="):
        build_scene(mybot, sim.measurements, sim.dk_true)


def test_results_file_gives_the_calibrated_errors(mybot, dataset, tmp_path):
    """results.json round-trips to dk; a file without parameters, a missing file or an unknown name is an InputError."""
    sim, _, results = dataset
    rig, dk = results_calibration(results, mybot)
    np.testing.assert_allclose(laser_screen(rig).spots(sim.measurements.q, dk), laser_screen(mybot).spots(sim.measurements.q, sim.dk_true),
                               atol=1e-12)
    partial = tmp_path / "partial.json"
    partial.write_text(json.dumps({"parameters": [{"name": "j2.x", "estimate": 0.01}]}))
    rig2, dk2 = results_calibration(partial, mybot)
    assert rig2.parameters.names == ("j2.x",) and dk2.tolist() == [0.01]
    bad = {"no_parameters.json": {"rms": 1.0}, "unknown.json": {"parameters": [{"name": "j99.x", "estimate": 0.0}]},
           "no_estimate.json": {"parameters": [{"name": "j2.x"}]}}
    for name, doc in bad.items():
        (tmp_path / name).write_text(json.dumps(doc))
        with pytest.raises(InputError) as err:
            results_calibration(tmp_path / name, mybot)
        assert err.value.path == tmp_path / name
    with pytest.raises(InputError, match="does not exist"):
        results_calibration(tmp_path / "missing.json", mybot)
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(InputError, match="not valid JSON"):
        results_calibration(tmp_path / "broken.json", mybot)


# ---------------------------------------------------------------- meshcat commands
def test_animation_has_one_discrete_key_per_pose_for_every_moving_node(scene):
    """The animation steps (discrete keys at t = 0..n-1) the beams, spots, error lines and every robot visual."""
    recorder = viz.record(scene)
    (anim,) = _messages(recorder, "set_animation")
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert anim["options"]["play"] is True  # three.js scrubs only actions that have played
    n = scene.n_poses
    for path in ["/meshcat/calib/beams/l1", "/meshcat/calib/spots/measured/l2", "/meshcat/calib/spots/nominal/l3",
                 "/meshcat/calib/spots/calibrated/l1", "/meshcat/calib/errors/calibrated/l3",
                 "/meshcat/robot/visuals/laser_module_0"]:
        tracks = {t["name"]: t for t in clips[path]["tracks"]}
        assert set(tracks) == {".position", ".quaternion", ".scale"}
        assert [k["time"] for k in tracks[".position"]["keys"]] == list(range(n))
        assert tracks[".position"]["interpolation"] == 2300  # THREE.InterpolateDiscrete
    beam = {t["name"]: t for t in clips["/meshcat/calib/beams/l2"]["tracks"]}
    mid = (spots(scene).display.sources[:, 1] + spots(scene).display.beam_ends[:, 1]) / 2
    np.testing.assert_allclose([k["value"] for k in beam[".position"]["keys"]], mid, atol=1e-12)
    tip = {t["name"]: t for t in clips["/meshcat/calib/errors/nominal/l1"]["tracks"]}
    d = spots(scene)
    length = np.linalg.norm(d.errors(d.nominal)[:, 0], axis=1) * scene.view.error_scales["nominal"]
    np.testing.assert_allclose([k["value"][1] for k in tip[".scale"]["keys"]], length, rtol=1e-9)


def test_robot_visuals_follow_the_rigs_kinematics(mybot, scene):
    """MyBot's laser-module visual (from Pinocchio's URDF model) sits on the rig's laser origins at every pose."""
    clips = {a["path"]: a["clip"] for a in _messages(viz.record(scene), "set_animation")[0]["animations"]}
    tracks = {t["name"]: t for t in clips["/meshcat/robot/visuals/laser_module_0"]["tracks"]}
    module = np.array([k["value"] for k in tracks[".position"]["keys"]])
    nominal = build_scene(mybot, scene_measurements(scene))  # the drawn robot is the display model: calibrated
    assert not np.allclose(module, spots(nominal).display.sources[:, 0], atol=1e-3)
    np.testing.assert_allclose(module, spots(scene).display.sources[:, 0], atol=1e-9)


def scene_measurements(scene):
    from calib.measurements.dataset import MeasurementSet

    return MeasurementSet(scene.nominal.rig.joint_names, spots(scene).laser_names, scene.q, spots(scene).measured)


def test_panda_is_placed_by_the_screen_placement(tmp_path):
    """Panda (meshes, module from the setup): the robot node is inverse(root_M_screen), the module box on the lasers;
    a calibrated copy written elsewhere still finds its package:// meshes."""
    urdf = example_robot_data_dir() / "panda_description/urdf/panda.urdf"
    rig = load_rig(urdf, PANDA_SETUP)
    scene = build_scene(rig, simulated(rig, 3, 1), simulated_seed=1)
    recorder = viz.record(scene)
    placed = {m["path"]: np.array(m["matrix"]).reshape(4, 4).T for m in _messages(recorder, "set_transform")}
    np.testing.assert_allclose(placed["/meshcat/robot"], inverse(laser_screen(rig).screen.root_M_screen), atol=1e-12)
    np.testing.assert_allclose(spots(scene).display.modules[:, :3, 3], spots(scene).display.sources[:, 0], atol=1e-12)
    meshes = [m for m in _messages(recorder, "set_object") if m["path"].startswith("/meshcat/robot/visuals/")]
    assert len(meshes) >= 10  # link0..link7, hand, fingers: the DAE meshes were found through package://
    cal = write_calibrated_urdf(tmp_path / "panda_calibrated.urdf", rig, rig.parameters.paper_errors())
    cal_scene = build_scene(rig, scene_measurements(scene), calibrated=load_rig(cal, PANDA_SETUP))
    cal_meshes = [m for m in _messages(viz.record(cal_scene), "set_object")
                  if m["path"].startswith("/meshcat/robot/visuals/")]
    assert len(cal_meshes) == len(meshes)


def test_write_html_is_standalone_and_refuses_to_overwrite(mybot, dataset, tmp_path):
    """The HTML inlines meshcat's viewer (no external script), and is not written over an existing file or an input."""
    sim, csv, _ = dataset
    out = viz.write_html(mybot, tmp_path / "scene.html", measurements=sim.measurements)
    text = out.read_text()
    assert "MeshCat.Viewer" in text and "handle_command_bytearray" in text
    assert not re.search(r"<script[^>]+src=", text) and "http://" not in text.split("<script>")[0]
    with pytest.raises(OutputExists):
        viz.write_html(mybot, out, measurements=sim.measurements)
    viz.write_html(mybot, out, measurements=sim.measurements, force=True)
    with pytest.raises(InputError, match="input"):
        viz.write_html(mybot, csv, measurements=sim.measurements, force=True, inputs=[csv])


def test_python_show_serves_on_localhost_until_closed(mybot):
    """viz.show() returns a running server on 127.0.0.1 that serves the viewer page; leaving the block ends it."""
    from urllib.request import urlopen

    with viz.show(mybot, simulated(mybot, 2, 0)) as viewer:
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/static/", viewer.url)
        assert viewer.running and viewer.pid in _processes("meshcat.servers.zmqserver")
        with urlopen(viewer.url, timeout=10) as page:
            assert b"MeshCat.Viewer" in page.read()
        assert "calibCommand" in viewer.html()
    assert not viewer.running
    assert viewer.pid not in _processes("meshcat.servers.zmqserver")
    viewer.close()  # twice is fine


# ---------------------------------------------------------------- CLI
def test_cli_show_html_writes_the_scene_and_says_it_simulated(tmp_path):
    """`calib show --html` writes the file, says the poses are simulated with the paper's errors, starts no server."""
    out = tmp_path / "s.html"
    result = CliRunner().invoke(app, ["show", "--html", str(out), "--poses", "3"])
    assert result.exit_code == 0, result.output
    assert "3 simulated poses" in result.output and "paper's errors" in result.output
    assert "meshcat viewer" not in result.output
    assert out.stat().st_size > 100_000
    again = CliRunner().invoke(app, ["show", "--html", str(out), "--poses", "3"])
    assert again.exit_code == 2 and "--force" in again.output


def test_cli_show_with_results_and_calibrated_urdf(mybot, dataset, tmp_path):
    """--results and --calibrated-urdf both add the calibrated spots; both together, or a bad results file, exit 2."""
    sim, csv, results = dataset
    cal = write_calibrated_urdf(tmp_path / "cal.urdf", mybot, sim.dk_true)
    runner = CliRunner()
    for extra in (["--results", str(results)], ["--calibrated-urdf", str(cal), "--setup", str(mybot.setup.path)]):
        out = tmp_path / f"{extra[0][2:]}.html"
        result = runner.invoke(app, ["show", "--measurements", str(csv), "--html", str(out), *extra])
        assert result.exit_code == 0, result.output
        rms = float(re.search(r"calibrated model: RMS spot error ([0-9.]+) mm", result.output).group(1))
        assert rms < 2.5
    both = runner.invoke(app, ["show", "--results", str(results), "--calibrated-urdf", str(cal)])
    assert both.exit_code == 2 and "not both" in both.output
    (tmp_path / "bad.json").write_text("{}")
    bad = runner.invoke(app, ["show", "--results", str(tmp_path / "bad.json"), "--html", str(tmp_path / "b.html")])
    assert bad.exit_code == 2 and "parameters" in bad.output
    assert not (tmp_path / "b.html").exists()


# ---------------------------------------------------------------- browser
def _chromium() -> str:
    """The Chromium executable (the autouse fixture in conftest.py has skipped or failed the test without one)."""
    exe = find_chromium()
    assert exe is not None
    return exe


def _processes(word: str) -> set[int]:
    """Pids whose command line contains ``word``."""
    found = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if word.encode() in (entry / "cmdline").read_bytes():
                    found.add(int(entry.name))
            except OSError:
                pass
    return found


def _near(pixels: np.ndarray, color: tuple[int, int, int], tol: int = 8) -> int:
    return int(np.sum(np.all(np.abs(pixels.astype(int) - color) <= tol, axis=-1)))


def _check_rendered(png: bytes, palette: Palette) -> dict[str, int]:
    """Assert the picture shows the screen plane and the beams, and is not blank; return the pixel counts."""
    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    flat = pixels.reshape(-1, 3)
    colors, counts = np.unique(flat, axis=0, return_counts=True)
    counts_by = {"screen": _near(pixels, palette.screen_on_background()), "beam": _near(pixels, rgb(palette.beam)),
                 "colors": len(colors), "dominant": int(counts.max()), "total": len(flat)}
    assert counts_by["screen"] > 0.03 * counts_by["total"], counts_by
    assert counts_by["beam"] > 150, counts_by
    assert counts_by["colors"] > 50 and counts_by["dominant"] < 0.97 * counts_by["total"], counts_by  # not blank
    return counts_by


def _render(browser: Browser, url: str, expected_meshes: int) -> None:
    browser.open(url)
    browser.wait_for(f"typeof viewer !== 'undefined' && {MESHES} >= {expected_meshes}", timeout=60)
    browser.evaluate("viewer.animator.pause(); viewer.animator.seek(0)")  # hold pose 0
    browser.evaluate("viewer.scene_tree.find(['meshcat', 'calib', 'legend']).set_property('visible', false)")
    browser.evaluate("viewer.set_dirty()")
    browser.next_frames(4)


def _hide(browser: Browser, *path: str) -> None:
    browser.evaluate(f"viewer.scene_tree.find({list(path)!r}).set_property('visible', false); viewer.set_dirty()")
    browser.next_frames(4)


@pytest.mark.browser
def test_static_html_renders_in_headless_chromium(mybot, scene, tmp_path):
    """The file, opened from disk, draws the screen and beams (hiding them removes their colours) and scrubs poses."""
    _chromium()
    out = viz.write_html(mybot, tmp_path / "scene.html", measurements=scene_measurements(scene),
                         dk=scene.calibrated.dk, calibrated_urdf=scene.calibrated.urdf)
    n_meshes = 15 + 3 + 3 * 3 + 2 * 3 + 1  # robot visuals, beams, spots, error lines, screen
    with Browser(1200, 900) as browser:
        _render(browser, out.as_uri(), n_meshes)
        png = browser.screenshot()
        (tmp_path / "static.png").write_bytes(png)
        seen = _check_rendered(png, scene.options.palette)
        k = 5
        browser.evaluate(f"viewer.animator.seek({k})")
        position = browser.evaluate("viewer.scene_tree.find(['meshcat', 'calib', 'beams', 'l3']).object.position"
                                    ".toArray()")
        shown = spots(scene).display
        np.testing.assert_allclose(position, (shown.sources[k, 2] + shown.beam_ends[k, 2]) / 2, atol=1e-6)
        _hide(browser, "meshcat", "calib", "beams")
        _hide(browser, "meshcat", "calib", "screen")
        pixels = np.asarray(Image.open(io.BytesIO(browser.screenshot())).convert("RGB"))
        chromium_group = browser.process.pid
    assert _near(pixels, rgb(scene.options.palette.beam)) < 0.05 * seen["beam"]
    assert _near(pixels, scene.options.palette.screen_on_background()) < 0.01 * seen["screen"]
    assert not group_alive(chromium_group)


@pytest.mark.browser
def test_live_server_renders_and_ends_with_the_command(tmp_path):
    """`calib show` serves a page Chromium renders; on Ctrl-C, or after --duration, no server or browser remains."""
    _chromium()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "calib.cli", "show", "--poses", "4", "--seed", "2"]
    proc = subprocess.Popen(cmd + ["--duration", "120"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    try:
        lines = []
        while not any("meshcat viewer" in line for line in lines):
            line = proc.stdout.readline()
            assert line, f"calib show exited: {proc.stderr.read()}"
            lines.append(line)
        match = re.search(r"server pid (\d+)\): (http://127\.0\.0\.1:\d+/static/)", lines[-1])
        pid, url = int(match.group(1)), match.group(2)
        with Browser(1200, 900) as browser:
            _render(browser, url, 15 + 3 + 3 * 2 + 3 + 1)
            png = browser.screenshot()
            (tmp_path / "live.png").write_bytes(png)
            _check_rendered(png, Palette())
            chromium_group = browser.process.pid
        assert pid in _processes("meshcat.servers.zmqserver")  # still serving
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "meshcat server stopped" in out
    assert pid not in _processes("meshcat.servers.zmqserver")
    assert not group_alive(chromium_group)
    t0 = time.monotonic()
    quick = subprocess.run(cmd + ["--duration", "0.5"], capture_output=True, text=True, env=env, timeout=60)
    assert quick.returncode == 0 and "serving for 0.5 s" in quick.stdout, quick.stderr
    assert time.monotonic() - t0 < 30
    quick_pid = int(re.search(r"server pid (\d+)\)", quick.stdout).group(1))
    assert quick_pid not in _processes("meshcat.servers.zmqserver")


def test_killed_show_takes_its_server_along():
    """Even a SIGKILLed `calib show` (no cleanup runs) leaves no meshcat server: it dies with its parent."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "calib.cli", "show", "--poses", "2", "--duration", "120"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        line = ""
        while "server pid" not in line:
            line = proc.stdout.readline()
            assert line, "calib show exited before serving"
        pid = int(re.search(r"server pid (\d+)\)", line).group(1))
        assert pid in _processes("meshcat.servers.zmqserver")
        proc.kill()
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10
        while pid in _processes("meshcat.servers.zmqserver") and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pid not in _processes("meshcat.servers.zmqserver")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_copied_urdf_finds_example_robot_data_meshes_and_missing_meshes_only_drop_visuals(tmp_path, caplog):
    """A Panda URDF copied out of example-robot-data still finds its package:// meshes; a mesh found nowhere
    costs its visual alone (one warning), not the scene."""
    source = example_robot_data_dir() / "panda_description/urdf/panda.urdf"
    copied = tmp_path / "panda.urdf"
    copied.write_text(source.read_text())
    rig = load_rig(copied, PANDA_SETUP)
    meshes = [m for m in _messages(viz.record(build_scene(rig, simulated(rig, 2, 1), simulated_seed=1)), "set_object")
              if m["path"].startswith("/meshcat/robot/visuals/")]
    assert len(meshes) >= 10
    broken = tmp_path / "broken" / "panda.urdf"
    broken.parent.mkdir()
    text = source.read_text()
    first = text.index('filename="', text.index("<visual>")) + len('filename="')
    broken.write_text(text[:first] + "package://nowhere/" + text[first:])
    with caplog.at_level("WARNING", logger="calib"):
        rig = load_rig(broken, PANDA_SETUP)
        recorder = viz.record(build_scene(rig, simulated(rig, 2, 1), simulated_seed=1))
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING" and "mesh" in r.getMessage()]
    assert len(warnings) == 1 and "package://nowhere/" in warnings[0], warnings
    assert any(m["path"] == "/meshcat/robot" for m in _messages(recorder, "set_transform"))


# ---------------------------------------------------------------- a small scene file
def test_static_html_embeds_each_large_value_once():
    """Two commands carrying the same mesh file put it in the page once (gzipped); cutting the commands around it
    and putting them back together gives the recorded bytes exactly."""
    import base64
    import gzip

    from calib.viz.server import static_html

    mesh = bytes(range(256)) * 64  # 16 kB
    messages = [(kind, path, umsgpack.packb({"type": kind, "path": path, "object": {"geometries": [{"data": data}]}}))
                for kind, path, data in (("set_object", "/a", mesh), ("set_object", "/b", mesh),
                                         ("set_object", "/c", "text " * 1000), ("set_transform", "/a", b"x"))]
    page = static_html(messages)
    blobs = re.search(r"var calibBlobs = \[(.*?)\];", page, re.S).group(1)
    blobs = [gzip.decompress(base64.b64decode(b)) for b in re.findall(r'"([^"]+)"', blobs)]
    assert sorted(blobs, key=len) == [("text " * 1000).encode(), mesh]
    calls = re.findall(r"calibCommand\((.*?)\);\n", page)
    assert len(calls) == 4
    for (_, _, data), call in zip(messages, calls):
        parts = [blobs[int(p)] if p.isdigit() else base64.b64decode(p.strip('"')) for p in call.split(", ")]
        assert b"".join(parts) == data


BAXTER = example_robot_data_dir() / "baxter_description/urdf/baxter.urdf"


def test_drawn_links_are_the_chain_its_tool_and_its_base():
    """Baxter's right arm: the scene draws that arm, its gripper and the base it stands on (pedestal, torso), not
    the left arm or the head; Kinova's fingers, which hang from the last link beside the mount, move with it."""
    robot = load_robot(BAXTER)
    links = drawn_links(robot, robot.chain("right_hand_link"))
    assert {"base", "torso", "pedestal", "right_upper_shoulder", "right_hand_link", "right_gripper_base_link",
            "r_gripper_l_finger_tip"} <= links
    assert not links & {"left_upper_shoulder", "left_hand_link", "left_gripper_base_link", "head", "screen"}
    kinova = load_robot(example_robot_data_dir() / "kinova_description/robots/kinova.urdf")
    assert drawn_links(kinova, kinova.chain("j2s6s200_end_effector")) == set(kinova.links)
    mybot = load_robot(mybot_urdf())
    module = next(j.parent for j in mybot.joints.values() if j.child == "l1")
    assert drawn_links(mybot, mybot.chain(module)) == set(mybot.links)  # an arm alone is drawn whole


def test_baxter_scene_is_small_and_all_links_draws_the_rest(tmp_path):
    """Baxter's standalone scene is at most 10 MB by default; --all-links adds the other arm and the head (more
    robot visuals) and stays small too, since the left arm's meshes are the right arm's."""
    setup = tmp_path / "baxter.toml"
    runner = CliRunner()
    assert runner.invoke(app, ["init", "--urdf", str(BAXTER), "--mount", "right_hand_link", "--out",
                               str(setup)]).exit_code == 0
    sizes, visuals = {}, {}
    for name, extra in (("default", []), ("all", ["--all-links"])):
        page = tmp_path / f"{name}.html"
        result = runner.invoke(app, ["show", "--urdf", str(BAXTER), "--setup", str(setup), "--poses", "2",
                                     "--html", str(page), *extra])
        assert result.exit_code == 0, result.output
        text = page.read_text()
        sizes[name], visuals[name] = len(text.encode()), text.count("calibCommand(")
    assert sizes["default"] <= 10e6 and sizes["all"] <= 10e6
    assert visuals["all"] > visuals["default"] + 20


def test_only_the_drawn_links_meshes_are_loaded(tmp_path):
    """Baxter's left arm: the view loads the meshes of the drawn links alone (the other arm's and the head's are
    not read at all), and draws exactly what loading every mesh and then dropping the others drew."""
    import pinocchio as pin

    from calib.measurements.kinds.marks import Model
    from calib.model.rig import load_rig
    from calib.viz.robot import RobotView, drawn_links, package_dirs

    urdf = example_robot_data_dir() / "baxter_description/urdf/baxter.urdf"
    setup = tmp_path / "baxter.toml"
    setup.write_text('[chain]\nbase = "torso"\n[measurement]\nkind = "points"\nmarkers = { m1 = "left_hand_link" }\n')
    rig = load_rig(urdf, setup)
    text = urdf.read_text()
    view = RobotView(Model("nominal", rig, np.zeros(len(rig.parameters)), text))
    model = pin.buildModelFromXML(text)
    every = pin.buildGeomFromUrdfString(model, text, pin.GeometryType.VISUAL, package_dirs=package_dirs(urdf))
    keep = drawn_links(rig.robot, rig.chain)
    expected = sorted(str(g.name) for g in every.geometryObjects if model.frames[g.parentFrame].name in keep)
    drawn = sorted(str(g.name) for g in view.visual_model.geometryObjects)
    assert drawn == expected and 0 < len(drawn) < every.ngeoms
    assert not any("right" in model.frames[g.parentFrame].name for g in view.visual_model.geometryObjects)
    from lxml import etree

    from calib.viz.robot import only_visuals_of
    loaded = etree.fromstring(only_visuals_of(text, keep).encode())  # what Pinocchio is given to load
    with_visuals = {link.get("name") for link in loaded.iter("link") if link.find("visual") is not None}
    assert with_visuals and with_visuals <= keep and "right_upper_shoulder" not in with_visuals
