"""The camera model: undistortion against OpenCV's projection, the camera file and the setup's [camera] keys."""

from __future__ import annotations

import numpy as np
import pytest

from calib.errors import SetupError
from calib.images.camera import CameraModel, load_camera_file
from calib.images.homography import distort
from calib.model.setup_file import parse_setup_text
from tests.image_helpers import SMALL_SETUP

CAMERA = CameraModel((4096, 3000), np.array([[3500.0, 0, 2047.5], [0, 3510.0, 1499.5], [0, 0, 1]]),
                     np.array([-0.1, 0.02, 1e-4, -2e-4, 0.0]))


def test_undistort_inverts_projection_to_the_image_corners():
    """undistort then distort gives back the observed pixels, to 1e-6 px, up to the image corners."""
    rng = np.random.default_rng(0)
    px = np.vstack([rng.uniform([0, 0], [4095, 2999], (500, 2)), [[0, 0], [4095, 2999]]])
    assert np.abs(distort(CAMERA, CAMERA.undistort(px)) - px).max() < 1e-6


def test_camera_file_round_trip(tmp_path):
    """to_toml -> load_camera_file gives the same model; the setup can name the file."""
    path = tmp_path / "camera.toml"
    path.write_text(CAMERA.to_toml(("a comment",), "rms_px = 0.1\n"))
    got = load_camera_file(path)
    assert got.size == CAMERA.size and np.allclose(got.matrix, CAMERA.matrix) and np.allclose(got.distortion,
                                                                                              CAMERA.distortion)
    text = SMALL_SETUP.read_text().split("[camera]")[0] + '[camera]\ncalibration = "camera.toml"\n'
    setup = parse_setup_text(text, tmp_path / "rig.toml")
    assert setup.camera.calibration == tmp_path / "camera.toml"


def test_camera_file_with_unknown_key_names_it(tmp_path):
    """An unknown key in a camera file is refused, naming the file and the key."""
    path = tmp_path / "camera.toml"
    path.write_text(CAMERA.to_toml() + "focal = 3\n")
    with pytest.raises(SetupError) as e:
        load_camera_file(path)
    assert e.value.key == "focal" and e.value.path == path


@pytest.mark.parametrize("extra, key", [
    ('calibration = "c.toml"', "camera.size"),      # both forms at once
    ("position = [1.0, 0.0, 0.0]", "camera.look_at"),  # position without look_at
])
def test_camera_forms_do_not_mix(extra, key):
    """calibration excludes size/matrix/distortion; position needs look_at."""
    text = SMALL_SETUP.read_text()
    text = text.replace("position = [-3.8, 0.3, -0.2]", "").replace("look_at = [0.0, 0.3, -0.2]", "")
    text = text.replace("[camera]\n", f"[camera]\n{extra}\n")
    with pytest.raises(SetupError) as e:
        parse_setup_text(text)
    assert e.value.key == key
