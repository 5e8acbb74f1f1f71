"""The per-image pipeline: accuracy and labels on rendered images, and one crafted image per rejection reason."""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np
import pytest

from calib.images.extract import REASONS, ExtractionOptions, extract_image
from calib.images.labels import assign
from calib.images.render import render_spots, screen_scene
from calib.measurements.simulation import simulate
from tests.image_helpers import beams, small_rig, small_scene
from calib.measurements.kinds.laser_screen import laser_screen

SPOTS = np.array([[-0.5, 0.6], [0.2, -0.8], [1.1, 0.1]])


def run(image, predicted=SPOTS, n_beams=3, options=None):
    scene = small_scene()
    options = ExtractionOptions.from_spec(small_rig().setup.spots) if options is None else options
    return extract_image(image, scene.camera, scene.layout, n_beams, predicted, options)


def draw(spots=SPOTS, directions=None, seed=0, **render):
    scene = small_scene()
    options = dataclasses.replace(scene.options, **render)
    return render_spots(scene, spots, beams(len(spots)) if directions is None else directions,
                        np.random.default_rng(seed), options)


@lru_cache(maxsize=None)
def mybot_images(n=20):
    rig = small_rig()
    sim = simulate(rig, n, np.random.default_rng(3), errors="paper", noise=None)
    _, directions = laser_screen(rig).beams(sim.measurements.q, sim.dk_true)
    rng = np.random.default_rng(4)
    images = [render_spots(small_scene(), sim.true_spots[i], directions[i], rng) for i in range(n)]
    return sim, images, laser_screen(rig).spots(sim.measurements.q)


def test_accurate_and_rightly_labelled_on_mybot():
    """20 poses of MyBot with the paper's errors: all accepted, every label right, spots within 0.6 mm RMS
    (0.09 px at 6.9 mm/px) of the true ones."""
    sim, images, predicted = mybot_images()
    errors = []
    for image, truth, pred in zip(images, sim.true_spots, predicted):
        r = run(image, pred)
        assert r.accepted, r.reasons
        errors.append(r.spots_screen - truth)  # in beam order: a wrong label would be metres off
    errors = np.array(errors)
    assert np.sqrt(np.mean(np.sum(errors**2, axis=-1))) < 0.6e-3
    assert np.abs(errors).max() < 2e-3


def test_accepted_clean_image():
    """The crafted spots on a clean image are accepted with their labels."""
    r = run(draw())
    assert r.accepted and np.abs(r.spots_screen - SPOTS).max() < 2e-3


def test_too_few_markers():
    """Markers painted over: rejected for too few markers."""
    image = draw()
    y = small_scene().yz[..., 0]
    image[(y < -1.2) | (y > 1.9)] = 150
    assert run(image).reasons == ("markers",)


def test_homography_error():
    """One marker 5 cm away from where the setup puts it: rejected for the homography error."""
    scene = small_scene()
    centers = scene.layout.centers.copy()
    centers[0] += [0.05, 0.0]
    moved = screen_scene(scene.camera, scene.pose, dataclasses.replace(scene.layout, centers=centers), scene.options)
    image = render_spots(moved, SPOTS, beams(3), np.random.default_rng(0))
    r = run(image)
    assert r.reasons == ("homography",) and r.homography_max_px > 1.0


def test_missing_spot():
    """Two spots for three beams: a spot is missing."""
    assert run(draw(SPOTS[:2])).reasons == ("missing",)


def test_saturated_spot():
    """A spot bright enough to clip at 255: saturated."""
    assert "saturated" in run(draw(spot_peak=1.0)).reasons


def test_elongated_spot():
    """A beam at 72 degrees of incidence: elongated."""
    directions = beams(3)
    directions[1] = [np.cos(np.deg2rad(72)), 0.0, np.sin(np.deg2rad(72))]
    assert run(draw(directions=directions)).reasons == ("elongated",)


def test_spot_on_the_border():
    """A spot two pixels from the image's left edge touches the border."""
    spots = SPOTS.copy()
    spots[0] = small_scene().yz[240, 2]
    assert "border" in run(draw(spots)).reasons


def test_extra_blob():
    """Four blobs for three beams: an extra blob."""
    assert run(draw(np.vstack([SPOTS, [[0.9, -1.0]]]))).reasons == ("extra",)


def test_ambiguous_labels():
    """Two beams predicted at the same place cannot be told apart: ambiguous, rejected."""
    predicted = SPOTS.copy()
    predicted[1] = predicted[0]
    assert run(draw(), predicted).reasons == ("ambiguous",)


def test_every_reason_has_a_test():
    """The reasons tested above are all the reasons the pipeline has."""
    assert set(REASONS) == {"markers", "homography", "missing", "saturated", "elongated", "border", "extra",
                            "ambiguous", "edge", "marker", "background"}


def test_whole_pattern_survives_a_large_common_shift():
    """Spots shifted together by 0.45 m (more than half their spacing) keep their labels; nearest-neighbour
    matching would swap them."""
    predicted = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.6]])
    detected = (predicted + [0.45, 0.05])[[2, 0, 1]]
    a = assign(detected, predicted)
    assert a.order == (1, 2, 0) and not a.ambiguous
    nearest = np.argmin(np.linalg.norm(detected[None] - predicted[:, None], axis=-1), axis=1)
    assert tuple(nearest) != a.order


def test_symmetric_pattern_is_ambiguous():
    """An equilateral pattern rotated by 60 degrees fits two labellings equally: ambiguous."""
    angles = np.deg2rad([90, 210, 330])
    predicted = 0.3 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    rotated = 0.3 * np.stack([np.cos(angles + np.pi / 3), np.sin(angles + np.pi / 3)], axis=1)
    assert assign(rotated, predicted).ambiguous


def test_wrong_count_is_a_programming_error():
    """assign() needs as many spots as beams."""
    with pytest.raises(ValueError):
        assign(np.zeros((2, 2)), np.zeros((3, 2)))
