"""What `calib show` draws for the measurement kinds with nuisance parameters: the recorded meshcat scene of
MUKCa's sockets file and of a simulated points file, the results' geometry, and the command."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
import umsgpack
from typer.testing import CliRunner

from calib.cli import app
from calib.errors import InputError
from calib.measurements.kinds import plane, points, poses, sockets
from calib.measurements.kinds.geometry import KindGeometry
from calib.measurements.mukca import read_mukca
from calib.model.bundled import example_robot_data_dir, mukca_panda_dir, robots_dir
from calib.model.rig import load_rig
from calib.model.transforms import xyz_rpy_matrix
from calib.model.urdf_writer import calibrated_urdf
from calib.report.outputs import calibration_outputs, output_names, write_outputs
from calib.runs.run import calibrate_kind
from calib.viz import show as viz
from calib.viz.results import results_calibration, results_geometry
from calib.viz.scene import build_scene

FOLDER = mukca_panda_dir()
UR10 = example_robot_data_dir() / "ur_description/urdf/ur10_robot.urdf"
TRACKER = xyz_rpy_matrix([2.0, 0.5, -0.3], [0.3, -0.2, 2.0])
OFFSET = np.array([[0.03, -0.02, 0.08]])


def _transforms(recorder) -> dict[str, np.ndarray]:
    """``{node path: (4, 4)}`` of every set_transform the recording holds (the last one of each node)."""
    out = {}
    for kind, path, data in recorder.messages:
        if kind == "set_transform":
            out[path] = np.array(umsgpack.unpackb(data)["matrix"], dtype=float).reshape(4, 4).T  # column-major
    return out


def _objects(recorder) -> set[str]:
    return {path for kind, path, _ in recorder.messages if kind == "set_object"}


@pytest.fixture(scope="module")
def mukca():
    logging.disable(logging.WARNING)  # the shipped URDF names meshes that are not shipped
    rig = load_rig(FOLDER / "mukca_panda.urdf", FOLDER / "mukca_panda.toml")
    data = read_mukca(FOLDER / "panda_3")
    yield rig, data.of_placements(["backleft", "frontright"]), data.of_placements(["backcenter"])
    logging.disable(logging.NOTSET)


def test_sockets_scene_draws_fk_points_and_centres(mukca):
    """Nominal scene of a sockets file: one sphere per pose at the ball's FK position, one centre per socket and
    placement where the fit puts it, coloured by placement and socket; the current-pose marker moves."""
    rig, train, _ = mukca
    scene = build_scene(rig, train)
    recorder = viz.record(scene)
    placed, objects = _transforms(recorder), _objects(recorder)
    fk = sockets.SocketObservation(rig, train).points(np.zeros(len(rig.parameters)))
    assert rig.setup.screen is None  # no screen: the scene frame is the URDF root frame
    colours = set()
    for place in ("backleft", "frontright"):
        for sock in ("0", "1"):
            rows = np.flatnonzero((train.placement == place) & (train.socket == sock))
            base = f"/meshcat/calib/sockets/{place}/{sock}"
            nodes = [f"{base}/points/{i}" for i in range(len(rows))]
            assert all(n in objects for n in nodes) and f"{base}/points/{len(rows)}" not in objects
            np.testing.assert_allclose([placed[n][:3, 3] for n in nodes], fk[rows], atol=1e-12)
            centre = placed[f"{base}/centre/0"][:3, 3]
            np.testing.assert_allclose(centre, scene.geometry.centres[(place, sock)], atol=1e-12)
            assert np.linalg.norm(centre - fk[rows].mean(axis=0)) < 1e-3  # the fit is near the mean
            colours.add(scene.mark(f"sockets/{place}/{sock}/points").color)
    assert len(colours) == 4
    c = scene.geometry.centres
    means = {s: fk[(train.placement == "backleft") & (train.socket == s)].mean(axis=0) for s in "01"}
    # the 50 mm pair distance is one residual of the fit beside ~30 per centre: it pulls the centres towards
    # 50 mm apart (0.141 mm off instead of the means' 0.150 mm)
    assert abs(np.linalg.norm(c[("backleft", "0")] - c[("backleft", "1")]) - 0.050) < abs(
        np.linalg.norm(means["0"] - means["1"]) - 0.050)
    (anim,) = [umsgpack.unpackb(d) for k, _, d in recorder.messages if k == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    keys = {t["name"]: t for t in clips["/meshcat/calib/sockets/current"]["tracks"]}[".position"]["keys"]
    np.testing.assert_allclose([k["value"] for k in keys], fk, atol=1e-12)
    (ball,) = [path for path in clips if path.startswith("/meshcat/robot/") and "ball_link" in path]
    keys = {t["name"]: t for t in clips[ball]["tracks"]}[".position"]["keys"]
    np.testing.assert_allclose([k["value"] for k in keys], fk, atol=1e-9)  # the robot's ball sits on its FK point
    assert 2.5e-3 < scene.rms < 5e-3  # nominal kinematics: millimetres off the centres (MUKCa: 3.6 mm)


def test_sockets_scene_from_results(mukca, tmp_path):
    """With a kind run's results.json: the calibrated FK points, the run's socket centres for its placements and
    re-fitted centres for a held-out one; the held-out RMS is the run's figure."""
    rig, train, held = mukca
    run = calibrate_kind(rig, train)
    written = write_outputs(calibration_outputs(run), tmp_path)
    assert sorted(p.name for p in written) == sorted(output_names(rig, study=False))
    assert (tmp_path / "scene.html").stat().st_size > 100_000
    results = tmp_path / "results.json"
    cal_rig, dk = results_calibration(results, rig)
    geo = results_geometry(results)
    for key, centre in run.geometry.centres.items():
        np.testing.assert_allclose(geo.centres[key], centre, atol=1e-15)
    both = train.subset(np.arange(len(train)))
    scene = build_scene(cal_rig, both, dk, calibrated_urdf=calibrated_urdf(cal_rig, dk), geometry_given=geo)
    placed = _transforms(viz.record(scene))
    assert scene.model.name == "calibrated"
    np.testing.assert_allclose(placed["/meshcat/calib/sockets/backleft/1/centre/0"][:3, 3],
                               run.geometry.centres[("backleft", "1")], atol=1e-15)
    fk = sockets.SocketObservation(run.base, train).points(run.result.dk)
    first = np.flatnonzero((train.placement == "frontright") & (train.socket == "0"))[0]
    np.testing.assert_allclose(placed["/meshcat/calib/sockets/frontright/0/points/0"][:3, 3], fk[first], atol=1e-12)
    out = build_scene(cal_rig, held, dk, calibrated_urdf=calibrated_urdf(cal_rig, dk), geometry_given=geo)
    assert ("backcenter", "0") not in geo.centres and ("backcenter", "0") in out.geometry.centres
    figures = sockets.evaluate_placements(run.base, held, run.result.dk)[0]
    assert abs(out.rms - figures.consistency_rms) < 0.1 * figures.consistency_rms < 0.05e-3  # distances imposed


@pytest.fixture(scope="module")
def ur10_points():
    rig = load_rig(UR10, robots_dir() / "ur10_points" / "ur10_points.toml")
    rng = np.random.default_rng(4)
    lo, hi = rig.sampling_ranges.T
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(1))
    data = points.simulate(rig, rng.uniform(lo, hi, (12, len(lo))), dk, TRACKER, OFFSET, rng, sigma=1e-4)
    return rig, dk, data


def test_points_scene_with_the_true_calibration(ur10_points):
    """Given the true errors and tracker pose: measured markers mapped into the root frame sit on the predicted
    ones to the noise (0.1 mm), each with its error line from prediction towards measurement."""
    rig, dk, data = ur10_points
    truth = KindGeometry("points", offsets={"m1": OFFSET[0]}, root_M_tracker=TRACKER)
    scene = build_scene(rig, data, dk, calibrated_urdf=calibrated_urdf(rig, dk), geometry_given=truth)
    placed = _transforms(viz.record(scene))
    measured = data.points[:, 0] @ TRACKER[:3, :3].T + TRACKER[:3, 3]
    oMl = rig.model.tool_placements(data.q, dk)[:, 0]
    predicted = oMl[:, :3, :3] @ OFFSET[0] + oMl[:, :3, 3]
    for i in range(len(data)):
        np.testing.assert_allclose(placed[f"/meshcat/calib/points/measured/m1/{i}"][:3, 3], measured[i], atol=1e-12)
        np.testing.assert_allclose(placed[f"/meshcat/calib/points/calibrated/m1/{i}"][:3, 3], predicted[i],
                                   atol=1e-12)
        line = placed[f"/meshcat/calib/points/errors/m1/{i}"]
        tip = predicted[i] + scene.error_scale * (measured[i] - predicted[i])
        np.testing.assert_allclose(line[:3, 3], (predicted[i] + tip) / 2, atol=1e-12)
    assert 0.5e-4 < scene.rms < 3e-4  # the 0.1 mm noise per coordinate: about 0.17 mm
    assert scene.error_scale >= 20  # sub-millimetre errors are magnified


def test_points_scene_nominal_fits_the_tracker(ur10_points):
    """Without results: the nominal kinematics, the tracker pose fitted to them; the errors are the robot's (cm)."""
    rig, _, data = ur10_points
    scene = build_scene(rig, data)
    placed = _transforms(viz.record(scene))
    obs = points.PointObservation(rig, data)
    M = obs.root_M_tracker(obs.fit_nuisance(np.zeros(len(rig.parameters))))
    np.testing.assert_allclose(scene.geometry.root_M_tracker, M, atol=1e-12)
    np.testing.assert_allclose(placed["/meshcat/calib/points/measured/m1/3"][:3, 3],
                               M[:3, :3] @ data.points[3, 0] + M[:3, 3], atol=1e-12)
    assert "/meshcat/calib/points/nominal/m1/3" in _objects(viz.record(scene))
    assert scene.rms > 1e-3


def test_poses_and_plane_scenes():
    """Poses: measured and predicted triads per pose (x axis along the frame's x); plane: one patch per plane, in it."""
    data_dir = __import__("pathlib").Path(__file__).parent / "data"
    rng = np.random.default_rng(2)
    rig = load_rig(UR10, data_dir / "ur10_poses.toml")
    lo, hi = rig.sampling_ranges.T
    q = rng.uniform(lo, hi, (6, len(lo)))
    base, tool = xyz_rpy_matrix([1.5, -0.4, 0.2], [0.1, 0.5, -1.0]), xyz_rpy_matrix([0.01, 0.02, 0.05], [0.3, 0, 0])
    data = poses.simulate(rig, q, np.zeros(len(rig.parameters)), base, tool, rng)
    scene = build_scene(rig, data)
    recorder = viz.record(scene)
    (anim,) = [umsgpack.unpackb(d) for k, _, d in recorder.messages if k == "set_animation"]
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    measured = scene.mark("poses/measured").placements
    np.testing.assert_allclose(measured, scene.mark("poses/nominal").placements, atol=1e-9)  # nominal = truth
    keys = {t["name"]: t for t in clips["/meshcat/calib/poses/measured/x"]["tracks"]}[".position"]["keys"]
    np.testing.assert_allclose([k["value"] for k in keys],
                               measured[:, :3, 3] + 0.5 * scene.options.frame_length * measured[:, :3, 0], atol=1e-9)
    rig = load_rig(UR10, data_dir / "ur10_plane.toml")
    rng = np.random.default_rng(1)  # the plane case of tests/test_poses_plane.py, whose poses all touch
    dk = rng.uniform(-1, 1, len(rig.parameters)) * rig.parameters.scale(0.01, np.deg2rad(1))
    planes = {"table": (np.array([0.0, 0.0, 1.0]), 0.1), "wall": (np.array([1.0, 0.0, 0.0]), 0.6),
              "slope": (np.array([0.0, 0.6, 0.8]), 0.5)}
    labels = np.array(list(planes))[np.arange(300) % 3]
    lo, hi = rig.sampling_ranges.T
    offset = np.array([0.01, -0.02, 0.11])
    data = plane.simulate(rig, rng.uniform(lo, hi, (300, len(lo))), dk, offset, planes, labels, rng)
    oMl = rig.model.tool_placements(data.q, dk)[:, 0]
    gap = [planes[l][0] @ (M[:3, :3] @ offset + M[:3, 3]) - planes[l][1] for l, M in zip(data.plane, oMl)]
    data = data.subset(np.flatnonzero(np.abs(gap) < 1e-12)[:60])  # the poses whose one-joint search touched
    assert all(np.sum(data.plane == label) >= 5 for label in planes)
    scene = build_scene(rig, data, dk, calibrated_urdf=calibrated_urdf(rig, dk))
    placed = _transforms(viz.record(scene))
    for label, (normal, d) in planes.items():
        patch = placed[f"/meshcat/calib/plane/{label}/patch"]
        assert abs(abs(patch[:3, 2] @ normal) - 1) < 1e-9 and abs(patch[:3, 3] @ normal - d) < 1e-9
        pts = scene.mark(f"plane/{label}/points").points
        np.testing.assert_allclose(pts @ normal, d, atol=1e-9)  # the touch points lie in their plane
    assert scene.rms < 1e-9


def test_geometry_round_trips_through_json(mukca):
    """KindGeometry.as_dict -> JSON -> from_dict gives the same frames and points; a malformed one is refused."""
    g = KindGeometry("points", offsets={"m1": OFFSET[0]}, root_M_tracker=TRACKER)
    back = KindGeometry.from_dict(json.loads(json.dumps(g.as_dict())))
    np.testing.assert_array_equal(back.root_M_tracker, TRACKER)
    np.testing.assert_array_equal(back.offsets["m1"], OFFSET[0])
    with pytest.raises(ValueError):
        KindGeometry.from_dict({"kind": "points", "root_M_tracker": [[1, 0], [0, 1]]})
    rig, train, _ = mukca
    with pytest.raises(InputError, match="kind 'points'"):
        build_scene(rig, train, geometry_given=g)


def test_show_html_on_a_sockets_setup(tmp_path):
    """`calib import mukca` then `calib show --measurements --html` exits 0 and writes the page; without
    --measurements it simulates poses valid for sockets (12 for the 6 planned sockets), and 8 of them, too few
    for two poses per socket, exit 2 naming the key and write nothing."""
    runner = CliRunner()
    csv = tmp_path / "mukca.csv"
    assert runner.invoke(app, ["import", "mukca", str(FOLDER / "panda_3"), "--out", str(csv)]).exit_code == 0
    setup = ["--urdf", str(FOLDER / "mukca_panda.urdf"), "--setup", str(FOLDER / "mukca_panda.toml")]
    out = tmp_path / "scene.html"
    result = runner.invoke(app, ["show", *setup, "--measurements", str(csv), "--html", str(out)])
    assert result.exit_code == 0, result.output
    assert "RMS distance of the FK points to their socket centre" in result.output
    text = out.read_text()
    assert text.startswith("<!DOCTYPE html>") and text.count("calibCommand(") > 400
    simulated = runner.invoke(app, ["show", *setup, "--poses", "12", "--html", str(tmp_path / "sim.html")])
    assert simulated.exit_code == 0, simulated.output
    assert "12 simulated poses" in simulated.output and "seed 0" in simulated.output
    assert (tmp_path / "sim.html").read_text().count("calibCommand(") > 12 + 6  # a node per pose and centre
    few = runner.invoke(app, ["show", *setup, "--html", str(tmp_path / "none.html")])
    assert few.exit_code == 2 and "measurement.sockets" in few.output
    assert not (tmp_path / "none.html").exists()


@pytest.mark.browser
def test_sockets_page_renders_in_headless_chromium(mukca, tmp_path):
    """The standalone page of a held-out placement, opened from disk in Chromium, shows both socket colours;
    hiding one socket's node removes its colour (the pixels are its points and centre)."""
    import io

    from PIL import Image

    from browser import Browser, find_chromium
    from calib.measurements.kinds.marks import PAIRED

    assert find_chromium() is not None  # conftest.py skips (or, with CALIB_REQUIRE_BROWSER=1, fails) without it
    rig, _, held = mukca
    page = tmp_path / "sockets.html"
    page.write_text(viz.scene_html(build_scene(rig, held)))

    def count(png: bytes, color: int) -> int:
        pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
        rgb = np.array([(color >> 16) & 0xFF, (color >> 8) & 0xFF, color & 0xFF])
        return int(np.sum(np.all(np.abs(pixels - rgb) <= 8, axis=-1)))

    with Browser(900, 600) as browser:
        browser.open(page.as_uri())
        browser.wait_for("typeof viewer !== 'undefined'", timeout=60)
        browser.evaluate("viewer.animator.pause(); viewer.animator.seek(0); "
                         "viewer.scene_tree.find(['meshcat', 'robot']).set_property('visible', false); "
                         "viewer.set_dirty()")
        browser.next_frames(4)
        before = browser.screenshot()
        browser.evaluate("viewer.scene_tree.find(['meshcat', 'calib', 'sockets', 'backcenter', '0'])"
                         ".set_property('visible', false); viewer.set_dirty()")
        browser.next_frames(4)
        after = browser.screenshot()
    light, dark = PAIRED[0], PAIRED[1]  # first placement: its socket 0, its socket 1
    assert count(before, light) > 50 and count(before, dark) > 50, (count(before, light), count(before, dark))
    assert count(after, light) < 0.1 * count(before, light) and count(after, dark) > 0.5 * count(before, dark)


FLUSH_SETUP = """[measurement]
kind = "flush"
contact_link = "tool0"
offset = [0.0, 0.0, 0.05]
sigma = 0.0001
sigma_angle = 0.0005

[parameters]
preset = "full"
"""
EVERY_KIND = {  # kind: (URDF, setup, poses): a few poses valid for the kind
    "spots": (None, None, 4),
    "sockets": (FOLDER / "mukca_panda.urdf", FOLDER / "mukca_panda.toml", 12),
    "points": (UR10, robots_dir() / "ur10_points" / "ur10_points.toml", 6),
    "poses": (UR10, __import__("pathlib").Path(__file__).parent / "data" / "ur10_poses.toml", 6),
    "plane": (UR10, __import__("pathlib").Path(__file__).parent / "data" / "ur10_plane.toml", 12),
    "flush": (UR10, FLUSH_SETUP, 12),
}


@pytest.mark.parametrize("kind", sorted(EVERY_KIND))
def test_one_builder_draws_every_kind(kind, tmp_path):
    """For every registered kind, simulated noise-free data with the paper's errors: the one scene builder draws
    each of the kind's marks (a recorded node per mark), the robot, and with the true errors as the calibration
    the kind's residual vanishes (< 1 µm) where the nominal one is millimetres."""
    from calib.measurements.simulated import simulate_data
    from calib.measurements.stack import RigStack
    from calib.measurements.kinds import KINDS
    from calib.model.bundled import mybot_urdf
    from calib.viz.draw import mark_nodes

    assert set(EVERY_KIND) == set(KINDS)  # a new kind is added here too
    urdf, setup, n = EVERY_KIND[kind]
    if isinstance(setup, str):
        (tmp_path / "flush.toml").write_text(setup)
        setup = tmp_path / "flush.toml"
    logging.disable(logging.WARNING)
    try:
        rig = load_rig(mybot_urdf()) if urdf is None else load_rig(urdf, setup)
        sim = simulate_data(RigStack.of(rig), n, np.random.default_rng(5), errors="paper", noise=False)
        sim = sim.of_set(sim.stack.names[0])
        nominal = build_scene(rig, sim.data, simulated_seed=5)
        true = build_scene(rig, sim.data, sim.dk_true, calibrated_urdf=calibrated_urdf(rig, sim.dk_true))
        recorded = _objects(viz.record(true))
    finally:
        logging.disable(logging.NOTSET)
    assert nominal.kind == true.kind == kind and true.display.name == "calibrated"
    drawn = {path for path, *_ in mark_nodes(true.marks)}
    assert drawn and {f"/meshcat/{p}" for p in drawn} <= recorded
    assert any(p.startswith("/meshcat/robot/") for p in recorded)
    assert true.rms < 1e-6 < 1e-3 < nominal.rms, (true.rms, nominal.rms)
    assert "simulated poses" in viz.summary(nominal)[0] and "seed 5" in viz.summary(nominal)[0]
