"""The corner convention: OpenCV's corner order maps to the screen corners the docs give, for both facings."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.errors import SetupError
from calib.images.homography import detect_markers
from calib.images.markers import marker_layout
from calib.images.render import RenderOptions, look_at, render_spots, screen_scene
from calib.model.setup_file import MarkerSpec
from tests.image_helpers import small_rig

SPEC = MarkerSpec("DICT_4X4_50", 0.3, (3, 7, 11), np.array([[-1.0, 0.5], [0.8, 0.6], [0.0, -0.9]]))


def test_corners_formula():
    """facing +x: TL = (yc - s/2, zc + s/2) ... ; facing -x mirrors y."""
    plus = marker_layout(SPEC).corners()[0]
    assert np.allclose(plus, [[-1.15, 0.65], [-0.85, 0.65], [-0.85, 0.35], [-1.15, 0.35]])
    minus = marker_layout(dataclasses.replace(SPEC, facing="-x")).corners()[0]
    assert np.allclose(minus, [[-0.85, 0.65], [-1.15, 0.65], [-1.15, 0.35], [-0.85, 0.35]])


@pytest.mark.parametrize("facing, camera_x", [("+x", 3.0), ("-x", -3.0)])
def test_detected_corners_follow_the_convention(facing, camera_x):
    """Rendered from the facing side, ArUco finds every marker and its corners in the layout's order (< 0.5 px)."""
    camera = small_rig().setup.camera
    from calib.images.camera import camera_model

    cam = camera_model(camera)
    layout = marker_layout(dataclasses.replace(SPEC, facing=facing))
    pose = look_at(np.array([camera_x, 0.0, 0.0]), np.zeros(3))
    scene = screen_scene(cam, pose, layout, RenderOptions(supersample=4))
    image = render_spots(scene, np.zeros((0, 2)), np.zeros((0, 3)), np.random.default_rng(0))
    found = detect_markers(image, layout)
    assert sorted(found.ids.tolist()) == [3, 7, 11]
    for marker, corners_px in zip(found.ids, found.corners_px):
        screen = layout.corners()[layout.index_of(marker)]
        expect = cam.project(pose.to_camera(np.concatenate([np.zeros((4, 1)), screen], axis=1)))
        assert np.abs(corners_px - expect).max() < 0.5


def test_markers_seen_from_the_wrong_side_are_not_found():
    """Markers facing +x seen from -x are mirrored: ArUco finds none of them."""
    from calib.images.camera import camera_model

    cam = camera_model(small_rig().setup.camera)
    layout = marker_layout(SPEC)
    pose = look_at(np.array([-3.0, 0.0, 0.0]), np.zeros(3))
    image = render_spots(screen_scene(cam, pose, layout, RenderOptions(supersample=2)), np.zeros((0, 2)),
                         np.zeros((0, 3)), np.random.default_rng(0))
    assert len(detect_markers(image, layout)) == 0


def test_unknown_dictionary_names_the_key():
    """An unknown dictionary raises SetupError naming screen.markers.dictionary, with a suggestion."""
    with pytest.raises(SetupError) as e:
        marker_layout(dataclasses.replace(SPEC, dictionary="DICT_4x4_50"))
    assert e.value.key == "screen.markers.dictionary" and "DICT_4X4_50" in str(e.value)


def test_id_beyond_the_dictionary_and_overlap_are_refused():
    """Id 60 is not in DICT_4X4_50; two centres closer than a side overlap."""
    with pytest.raises(SetupError, match="not in DICT_4X4_50"):
        marker_layout(dataclasses.replace(SPEC, ids=(3, 7, 60)))
    with pytest.raises(SetupError, match="overlap"):
        marker_layout(dataclasses.replace(SPEC, centers=np.array([[0.0, 0.0], [0.1, 0.0], [1.0, 1.0]])))
