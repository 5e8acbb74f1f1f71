"""The camera model: pinhole matrix and OpenCV distortion, point undistortion, the camera TOML file.

Pixel coordinates follow OpenCV: (u, v) with u to the right and v down, the
centre of the top-left pixel at (0, 0). Normalised coordinates are
``(x, y) = (X / Z, Y / Z)`` in the camera frame (x right, y down, z forward).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.errors import SetupError
from calib.files import decode_text, read_input
from calib.model.setup_file import CameraSpec, parse_camera_table

UNDISTORT_CRITERIA = (3, 50, 1e-14)  # cv2.TERM_CRITERIA_COUNT | EPS, 50 iterations, 1e-14: converged, not 5 steps


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics and lens distortion of one camera.

    Attributes:
        size: (width, height) [px].
        matrix: (3, 3) ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px].
        distortion: (k,) OpenCV coefficients (k1, k2, p1, p2, k3, ...).
    """

    size: tuple[int, int]
    matrix: np.ndarray
    distortion: np.ndarray

    @property
    def width(self) -> int:
        return int(self.size[0])

    @property
    def height(self) -> int:
        return int(self.size[1])

    def normalized(self, pixels: np.ndarray) -> np.ndarray:
        """Undistorted normalised coordinates of distorted pixels.

        Args:
            pixels: (..., 2) observed (u, v) [px].

        Returns:
            (..., 2) (x, y) on the plane Z = 1 of the camera frame.
        """
        import cv2  # heavy optional dependency

        pts = np.ascontiguousarray(np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2))
        if len(pts) == 0:
            return np.zeros(np.shape(pixels))
        out = cv2.undistortPoints(pts, self.matrix, self.distortion, criteria=UNDISTORT_CRITERIA)
        return out.reshape(np.shape(pixels))

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """(..., 2) ideal pixels (distortion removed, same matrix) of observed pixels [px]."""
        xy = self.normalized(pixels)
        k = self.matrix
        return np.stack([k[0, 0] * xy[..., 0] + k[0, 1] * xy[..., 1] + k[0, 2], k[1, 1] * xy[..., 1] + k[1, 2]], -1)

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """(..., 2) distorted pixels [px] of (..., 3) points in the camera frame [m]."""
        import cv2  # heavy optional dependency

        pts = np.asarray(points_camera, dtype=np.float64).reshape(-1, 3)
        px, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.matrix, self.distortion)
        return px.reshape(np.shape(points_camera)[:-1] + (2,))

    def to_toml(self, comments: tuple[str, ...] = (), extra: str = "") -> str:
        """The camera file ``calib camera`` writes (see :func:`load_camera_file`)."""
        k, d = self.matrix, self.distortion
        lines = [f"# {c}" for c in comments]
        lines += [f"size = [{self.width}, {self.height}]                # [px] width, height",
                  "matrix = [" + ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in k)
                  + "]   # [px]",
                  "distortion = [" + ", ".join(repr(float(v)) for v in d) + "]   # OpenCV order: k1, k2, p1, p2, k3"]
        return "\n".join(lines) + "\n" + extra


def camera_model(spec: CameraSpec) -> CameraModel:
    """The camera of a parsed ``[camera]`` table, reading its calibration file when it names one."""
    if spec.calibration is not None:
        return load_camera_file(spec.calibration)
    return CameraModel(spec.size, np.asarray(spec.matrix, float), np.asarray(spec.distortion, float))


CAMERA_FILE_FIGURES = ("rms_px", "views", "board", "square", "per_view_rms_px")
"""Keys of a camera file that report how it was made; they do not change the model."""


def load_camera_file(path: str | Path) -> CameraModel:
    """Read a camera TOML file: ``size``, ``matrix``, ``distortion`` (plus the figures ``calib camera`` adds).

    Raises:
        SetupError: the file is missing, unreadable, not TOML, or a key is
            unknown or of a wrong shape; the message names the file and key.
    """
    path = Path(path)
    text = decode_text(read_input(path, SetupError, "camera file", hint="Write one with `calib camera`."), path,
                       SetupError, "camera file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SetupError(f"not valid TOML: {e}.", path=path) from e
    spec = parse_camera_table(data, path, prefix="", ignored=CAMERA_FILE_FIGURES)
    if spec.calibration is not None:
        raise SetupError("a camera file gives size, matrix and distortion, not another calibration file.",
                         path=path, key="calibration")
    return camera_model(spec)
