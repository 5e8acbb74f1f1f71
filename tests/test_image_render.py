"""The renderer is exact about geometry: pixels map to the screen through the real camera model."""

from __future__ import annotations

import numpy as np
import pytest

from calib.images.render import look_at, render_spots
from calib.images.spots import refine
from tests.image_helpers import beams, small_scene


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
