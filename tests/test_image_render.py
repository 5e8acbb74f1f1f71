"""The renderer is exact about geometry: pixels map to the screen through the real camera model."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from calib.images.render import look_at, render_spots
from calib.images.spots import refine
from tests.image_helpers import beams, small_rig, small_scene
from calib.measurements.kinds.laser_screen import laser_screen


def test_pixel_centres_project_back_onto_themselves():
    """The screen point of a pixel centre, projected with distortion, is that pixel (to 1e-6 px)."""
    scene = small_scene()
    rng = np.random.default_rng(0)
    rows, cols = rng.integers(0, 480, 200), rng.integers(0, 640, 200)
    yz = scene.yz[rows, cols]
    points = np.concatenate([np.zeros((200, 1)), yz], axis=1)
    px = scene.camera.project(scene.pose.to_camera(points))
    assert np.abs(px - np.stack([cols, rows], axis=1)).max() < 1e-6


def test_distortion_is_rendered():
    """With k1 = -0.1 a screen point near the image corner lands where OpenCV's projection puts it, not where
    the pinhole model would (several pixels away)."""
    scene = small_scene()
    yz = scene.yz[20, 20]
    cam_pt = scene.pose.to_camera(np.array([0.0, *yz]))
    k = scene.camera.matrix
    pinhole = k[:2, :2] @ (cam_pt[:2] / cam_pt[2]) + k[:2, 2]
    assert np.linalg.norm(pinhole - [20, 20]) > 5.0


def test_spot_centroid_is_the_projected_hit_point():
    """A noise-free spot's intensity centroid is the distorted projection of its centre (within 0.02 px)."""
    from dataclasses import replace

    scene = small_scene()
    centre = np.array([0.3, -0.2])
    image = render_spots(scene, centre[None], beams(1), np.random.default_rng(0),
                         replace(scene.options, noise=0.0))
    expect = scene.camera.project(scene.pose.to_camera(np.array([0.0, *centre])))
    blob = refine(image, expect + 1.0, 18)
    assert np.linalg.norm(blob.centre_px - expect) < 0.02


def test_grazing_beam_gives_elongated_spot():
    """A beam at 70 degrees of incidence gives a spot about 1/cos(70) = 2.9 times longer than wide."""
    scene = small_scene()
    beam = np.array([np.cos(np.deg2rad(70)), np.sin(np.deg2rad(70)), 0.0])
    centre = np.array([0.3, -0.2])
    image = render_spots(scene, centre[None], beam[None], np.random.default_rng(0))
    expect = scene.camera.project(scene.pose.to_camera(np.array([0.0, *centre])))
    blob = refine(image, expect, 40)
    assert 2.3 < blob.elongation < 3.3


def test_look_at_keeps_up_up():
    """A camera at -x looking at +x with up = +z sees +z at the top of the image and -y to its right."""
    from calib.images.camera import CameraModel

    camera = CameraModel((640, 480), np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]), np.zeros(5))
    pose = look_at(np.array([-3.0, 0, 0]), np.zeros(3), np.array([0.0, 0.0, 1.0]))
    centre, above, minus_y = (camera.project(pose.to_camera(p)) for p in
                              (np.zeros(3), np.array([0, 0, 0.5]), np.array([0, -0.5, 0])))
    assert above[1] < centre[1] - 50 and abs(above[0] - centre[0]) < 1e-9
    assert minus_y[0] > centre[0] + 50 and abs(minus_y[1] - centre[1]) < 1e-9
    assert np.isclose(np.linalg.det(pose.screen_R_camera), 1.0)


def test_look_at_rejects_up_along_the_axis():
    """A camera whose 'up' is its optical axis has no defined roll."""
    with pytest.raises(ValueError):
        look_at(np.array([-3.0, 0, 0]), np.zeros(3), np.array([1.0, 0, 0]))


ROOM = dict(white=0.7, wall=0.95, board=(-1.85, -1.7, 2.45, 1.3), lamp=(2.2, 1.37, 0.06), vignetting=0.3, arm=0.25,
            noise=0.0)


@functools.lru_cache(maxsize=None)
def room_scene():
    from calib.images.render import RenderOptions, screen_scene
    from calib.images.simulation import setup_camera

    camera, layout, pose = setup_camera(small_rig(), for_rendering=True)
    return screen_scene(camera, pose, layout, RenderOptions(**ROOM, supersample=2))


def test_room_board_wall_lamp_and_vignetting():
    """The board ends on the wall (lighter than the board here), the lamp is brighter than both, and the light
    falls off towards the corners."""
    from calib.images.render import illumination

    scene = room_scene()
    y, z = scene.yz[..., 0], scene.yz[..., 1]
    on_wall = (z > 1.35) & (y > -1.5) & (y < 2.0)
    on_board = (np.abs(z) < 0.5) & (np.abs(y) < 0.5)
    light = np.broadcast_to(illumination(scene.camera, scene.options), y.shape)
    assert np.allclose(scene.background[on_wall], 0.95 * light[on_wall], atol=1e-3)
    assert np.allclose(scene.background[on_board], 0.7 * light[on_board], atol=1e-3)
    lamp = (y - 2.2) ** 2 + (z - 1.37) ** 2 < 0.04**2
    assert lamp.any() and scene.background[lamp].min() > scene.background[on_wall].max()
    assert light[0, 0] < 0.8 * light[240, 320]


def test_arm_hides_what_is_behind_it_and_colour_spots_are_red():
    """A spot right behind the drawn laser module is hidden (the pixel shows the arm's albedo); in a colour
    image a red spot lifts the red channel only."""
    import dataclasses

    from calib.images.render import arm_mask

    scene = room_scene()
    module = np.array([-1.0, 0.3, -0.2])  # on the optical axis, between the camera and the screen
    spot = np.array([[0.3, -0.2]])
    hidden = arm_mask(scene, module)
    assert hidden[240, 320]
    image = render_spots(scene, spot, beams(1), np.random.default_rng(0), module_screen=module)
    assert abs(int(image[240, 320]) - round(0.25 * 0.6 * 255)) <= 2
    red = dataclasses.replace(scene.options, arm=None, spot_bgr=(0.0, 0.0, 1.0))
    colour = render_spots(scene, spot, beams(1), np.random.default_rng(0), red)
    assert colour.shape == (480, 640, 3)
    b, g, r = (colour[240, 320, k] for k in range(3))
    assert b == g and r > b + 0.3 * 255


def test_pipeline_on_our_room_scene_per_laser_and_combined():
    """calib's own room scene (wall, lamp, vignetting, arm) at 640 x 480, MyBot poses: every image accepted is
    within 2 mm (0.3 px) with the right labels, combined and one image per laser alike; a spot is taken in a
    per-laser image at least as often as in a combined one."""
    from calib.images.extract import ExtractionOptions, extract_image
    from calib.images.search import ScreenArea
    from calib.measurements.simulation import simulate

    scene, rig = room_scene(), small_rig()
    area = ScreenArea.from_center(rig.setup.screen.center, rig.setup.screen.size)
    options = ExtractionOptions.from_spec(rig.setup.spots)
    sim = simulate(rig, 8, np.random.default_rng(11), errors="paper", noise=None)
    origins, directions = laser_screen(rig).beams(sim.measurements.q, sim.dk_true)
    predicted = laser_screen(rig).spots(sim.measurements.q)
    rng = np.random.default_rng(12)
    accepted = {True: 0, False: 0}
    for i in range(8):
        for per_laser in (False, True):
            groups = [[j] for j in range(3)] if per_laser else [[0, 1, 2]]
            for g in groups:
                image = render_spots(scene, sim.true_spots[i, g], directions[i, g], rng, module_screen=origins[i, 0])
                r = extract_image(image, scene.camera, scene.layout, len(g), predicted[i, g], options, area=area)
                if r.accepted:
                    assert np.linalg.norm(r.spots_screen - sim.true_spots[i, g], axis=1).max() < 2e-3
                    accepted[per_laser] += 1
    # at 7 mm per pixel the arm (12 cm wide) is in the 10 cm window of many spots: those images are rejected
    assert accepted[False] >= 3 and accepted[True] >= 3 * accepted[False], accepted
