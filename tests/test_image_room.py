"""Spots in a real room, on images from an independent generator (tests/image_helpers.py, no calib rendering code):
a finite board on a darker or lighter wall, a lamp off the board, the arm, uneven light, colour, JPEG."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.errors import SetupError
from calib.images.extract import ExtractionOptions, extract_image
from calib.model.setup_file import parse_setup_text
from tests.image_helpers import (FOREIGN_BOARD, SMALL_SETUP, foreign_area, foreign_camera, foreign_homography,
                                 foreign_image, foreign_layout)

SPOTS = np.array([[-0.5, 0.3], [0.4, -0.2], [0.9, 0.4]])
ARM = [(0, 900), (300, 600), (380, 640), (80, 900)]  # over the bottom-left marker, not over a spot


def run(image, n_beams=3, predicted=SPOTS + 0.01, options=ExtractionOptions(), area=True):
    return extract_image(image, foreign_camera(), foreign_layout(), n_beams, predicted if n_beams > 1 else None,
                         options, area=foreign_area() if area else None)


@pytest.mark.parametrize("wall", [0.3, 0.95])
def test_foreign_board_on_a_wall_with_the_arm(wall):
    """A board on a wall darker and lighter than it, the arm hiding a marker, a lamp, vignetting, JPEG 92: three
    seeded images accepted, labels right, every spot within 0.5 mm (0.17 px) of the truth; the board's edge
    against the wall is no blob."""
    for seed in range(3):
        r = run(foreign_image(SPOTS, wall=wall, seed=seed, arm=ARM))
        assert r.accepted, r.reasons
        assert r.n_markers == 5  # the arm hides one
        assert np.abs(r.spots_screen - SPOTS).max() < 0.5e-3


def test_without_the_area_a_light_on_the_wall_is_an_extra_blob():
    """A small light on the wall (6 mm radius, spot-sized), searched without the [screen] area: found, the image
    rejected; with the area it is never looked at."""
    image = foreign_image(SPOTS, wall=0.3, seed=1, lamp=0.006)
    assert "extra" in run(image, area=False).reasons
    assert run(image).accepted


@pytest.mark.parametrize("factor", [4, 5])
def test_small_dim_spot_found_wherever_it_falls_on_the_block_grid(factor):
    """A spot of σ 1.5 px and contrast just above min_contrast, swept over a 6 x 6 grid of sub-pixel offsets
    across one shrink block (4 x 4: the 2 x 2-mean path; 5 x 5: the 3 x 3-blur path): found and accepted every
    time, within 1 mm (0.35 px)."""
    options = ExtractionOptions(long_side=1200 // factor)  # 1200 px wide: shrunk factor x
    h = foreign_homography()
    base = np.array([0.2, 0.1])
    for du in np.linspace(0, factor, 6, endpoint=False):
        for dv in np.linspace(0, factor, 6, endpoint=False):
            p = h @ [*base, 1.0]
            target = np.linalg.solve(h, [p[0] / p[2] + du, p[1] / p[2] + dv, 1.0])
            spot = target[:2] / target[2]
            r = run(foreign_image(spot[None], sigma_px=1.5, contrast=0.105, seed=int(10 * du + dv),
                                  jpeg=None, noise=1.0), 1, options=options)
            assert r.accepted, (du, dv, r.reasons)
            assert np.linalg.norm(r.spots_screen[0] - spot) < 1e-3


@pytest.mark.parametrize("where, reason", [((FOREIGN_BOARD[2] - 0.008, 0.0), "edge"),
                                           ((0.0 + 0.15 + 0.008, 0.9), "marker"),
                                           ((FOREIGN_BOARD[2] - 0.012, 0.0), "edge")])
def test_spot_near_the_edge_or_a_marker_is_rejected_with_its_reason(where, reason):
    """A spot 8 or 12 mm from the board's edge (the wall beside it), or 8 mm from a marker: rejected with that
    reason, never accepted with a millimetre of error."""
    r = run(foreign_image(np.array([where]), wall=0.95, seed=3), 1)
    assert not r.accepted and reason in r.reasons, r.reasons


def test_spot_partly_hidden_by_the_arm_is_not_measured():
    """The arm's edge across a spot: that spot is not taken (its background is not flat); the image is rejected
    as missing a spot, with that reason."""
    h = foreign_homography()
    p = h @ [*SPOTS[1], 1.0]
    u, v = p[:2] / p[2]
    arm = [(u + 2, v - 200), (u + 300, v - 200), (u + 300, v + 200), (u + 2, v + 200)]
    r = run(foreign_image(SPOTS, seed=4, arm=arm))
    assert r.reasons[:1] == ("missing",) and "background" in r.reasons


def test_red_spots_in_colour_found_in_the_red_channel():
    """Red spots on a grey board in a colour JPEG: found in the red channel and accepted, within 0.5 mm; in grey
    (a third of the contrast) the dimmest falls below min_contrast."""
    image = foreign_image(SPOTS, seed=5, contrast=0.25, colour=(0.02, 0.05, 1.0))
    assert image.ndim == 3
    r = run(image, options=ExtractionOptions(channel="red"))
    assert r.accepted, r.reasons
    assert np.abs(r.spots_screen - SPOTS).max() < 0.5e-3
    assert "missing" in run(image).reasons


def test_per_laser_images_in_the_room():
    """One image per laser, arm and wall in view: each accepted with its one spot."""
    for k, spot in enumerate(SPOTS):
        r = run(foreign_image(spot[None], seed=6 + k, arm=ARM), 1)
        assert r.accepted and np.linalg.norm(r.spots_screen[0] - spot) < 0.5e-3, r.reasons


def test_edge_strip_is_dropped_before_refinement():
    """Searched without the area, the bright board against a near-black wall and a 16 cm lamp: what is metres or
    decimetres wide is dropped for its size on the screen (counted, not refined), the spots still found."""
    r = run(foreign_image(SPOTS, wall=0.05, board=0.9, contrast=0.2, seed=7, lamp=0.08, vignetting=0.0), area=False)
    assert r.accepted, r.reasons
    assert r.dropped >= 1  # the lamp (16 cm wide) at least, above the board


def spots_setup(extra: str) -> str:
    return SMALL_SETUP.read_text().split("[spots]")[0] + "[spots]\n" + extra


def test_spots_section_is_read_and_checked():
    """[spots] keys reach the options; a margin below the window, an unknown key, a bad channel or a contrast
    of 2 are refused naming the key."""
    spec = parse_setup_text(spots_setup("min_contrast = 0.05\nchannel = \"red\"\n")).spots
    options = ExtractionOptions.from_spec(spec)
    assert options.min_contrast == 0.05 and options.channel == "red" and options.window_mm == 15.0
    for text, key in (("window_mm = 30\n", "spots.edge_margin_mm"), ("size = 3\n", "spots.size"),
                      ("channel = \"violet\"\n", "spots.channel"), ("min_contrast = 2\n", "spots.min_contrast")):
        with pytest.raises(SetupError) as e:
            parse_setup_text(spots_setup(text))
        assert e.value.key == key
