"""Camera intrinsics and distortion from chessboard views, and rendered chessboard views to test them.

Corners come from ``cv2.findChessboardCorners`` refined by ``cv2.cornerSubPix``;
``cv2.calibrateCameraExtended`` fits the matrix and the five distortion
coefficients (k1, k2, p1, p2, k3) and gives their standard deviations, which
decide whether the views determine the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calib.errors import InputError
from calib.images.camera import CameraModel
from calib.images.render import Plane, RenderOptions, illumination, pixel_grid, plane_albedo


class CameraCalibrationError(InputError):
    """Chessboard views that cannot determine the camera model."""


@dataclass(frozen=True)
class Board:
    """A chessboard.

    Attributes:
        cols: Inner corners per row.
        rows: Inner corners per column.
        square: Side of a square [m].
    """

    cols: int
    rows: int
    square: float

    def object_points(self) -> np.ndarray:
        """(cols * rows, 3) inner corners in the board frame [m], row by row (OpenCV's order)."""
        j, i = np.divmod(np.arange(self.cols * self.rows), self.cols)
        return np.stack([i * self.square, j * self.square, np.zeros(len(i))], axis=1).astype(np.float32)

    def albedo(self, white: float = 0.85, black: float = 0.05, surround: float = 0.3):
        """Texture in board coordinates (a, b) [m], origin at the first inner corner; a white margin of one square."""
        sq = self.square

        def texture(ab: np.ndarray) -> np.ndarray:
            a, b = ab[:, 0] / sq, ab[:, 1] / sq
            with np.errstate(invalid="ignore"):
                on_squares = (a >= -1) & (a < self.cols) & (b >= -1) & (b < self.rows)
                on_board = (a >= -2) & (a < self.cols + 1) & (b >= -2) & (b < self.rows + 1)
                dark = (np.floor(np.nan_to_num(a)) + np.floor(np.nan_to_num(b))) % 2 == 0
            out = np.where(on_board, white, surround)
            return np.where(on_squares & dark, black, out)

        return texture


def parse_board(text: str) -> tuple[int, int]:
    """``"9x6"`` -> (9, 6) inner corners; ValueError otherwise."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"the board must be COLSxROWS inner corners, e.g. 9x6, not '{text}'")
    cols, rows = (int(p) for p in parts)
    if cols < 3 or rows < 3:
        raise ValueError(f"a board needs at least 3x3 inner corners, not {text}")
    return cols, rows


def board_views(board: Board, camera: CameraModel, n: int, rng: np.random.Generator,
                max_tilt_deg: float = 35.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` random board placements ``(camera_R_board (3, 3), camera_t_board (3,) [m])`` filling about half the view."""
    k = camera.matrix
    width_m = (board.cols + 3) * board.square
    views = []
    for _ in range(n):
        tilt = np.deg2rad(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
        spin = rng.uniform(-np.pi / 8, np.pi / 8)
        rx, ry, rz = (_rot(axis, a) for axis, a in ((0, tilt[0]), (1, tilt[1]), (2, spin)))
        r = rx @ ry @ rz
        distance = k[0, 0] * width_m / (camera.width * rng.uniform(0.45, 0.7))
        centre_px = np.array([rng.uniform(0.35, 0.65) * camera.width, rng.uniform(0.35, 0.65) * camera.height])
        ray = np.array([(centre_px[0] - k[0, 2]) / k[0, 0], (centre_px[1] - k[1, 2]) / k[1, 1], 1.0])
        middle = np.array([(board.cols - 1) / 2, (board.rows - 1) / 2, 0.0]) * board.square
        views.append((r, ray * distance - r @ middle))
    return views


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def render_board(camera: CameraModel, board: Board, camera_R_board: np.ndarray, camera_t_board: np.ndarray,
                 rng: np.random.Generator, options: RenderOptions = RenderOptions(), xy: np.ndarray | None = None
                 ) -> np.ndarray:
    """(H, W) uint8 image of the board, rendered exactly like the screen (:mod:`calib.images.render`).

    Args:
        xy: (H, W, 2) normalised pixel centres, to reuse between views (computed when None).
    """
    xy = camera.normalized(pixel_grid(camera)) if xy is None else xy
    plane = Plane(np.asarray(camera_t_board, float), camera_R_board[:, 0], camera_R_board[:, 1])
    albedo, _ = plane_albedo(camera, xy, plane, board.albedo(options.white, options.black), options.supersample)
    image = albedo * illumination(camera, options) + rng.normal(0, options.noise, albedo.shape).astype(np.float32)
    return np.clip(np.rint(image * 255), 0, 255).astype(np.uint8)


def find_corners(gray: np.ndarray, board: Board) -> np.ndarray | None:
    """(cols * rows, 2) sub-pixel inner corners [px], or None when the board is not found."""
    import cv2  # heavy optional dependency

    found, corners = cv2.findChessboardCorners(gray, (board.cols, board.rows),
                                               flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    spacing = np.median(np.linalg.norm(np.diff(corners.reshape(-1, 2), axis=0), axis=1))
    win = int(np.clip(spacing * 0.4, 3, 11))
    cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-4))
    return corners.reshape(-1, 2)


@dataclass(frozen=True)
class CameraCalibration:
    """A camera calibrated from chessboard views.

    Attributes:
        camera: The fitted model.
        std: ``{"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}`` standard deviations [px or 1].
        rms_px: Overall RMS reprojection error [px].
        per_view_rms_px: ``{image name: RMS reprojection error}`` [px] of the views used.
        not_found: Images in which the board was not found.
    """

    camera: CameraModel
    std: dict[str, float]
    rms_px: float
    per_view_rms_px: dict[str, float]
    not_found: tuple[str, ...]

    def to_toml(self, board: Board) -> str:
        views = "\n".join(f'"{name}" = {rms:.4f}' for name, rms in self.per_view_rms_px.items())
        extra = (f"rms_px = {self.rms_px:.5f}   # overall RMS reprojection error\n"
                 f"views = {len(self.per_view_rms_px)}\nboard = \"{board.cols}x{board.rows}\"\n"
                 f"square = {board.square!r}   # [m]\n\n[per_view_rms_px]\n{views}\n")
        stds = ", ".join(f"{k} {v:.3g}" for k, v in self.std.items())
        return self.camera.to_toml((f"written by calib camera from {len(self.per_view_rms_px)} chessboard views",
                                    f"standard deviations: {stds}"), extra)


NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
MAX_STD = {"fx": 0.01, "fy": 0.01, "cx": 0.01, "cy": 0.01, "k1": 0.05, "k2": 0.5, "p1": 0.01, "p2": 0.01, "k3": 2.0}
"""Largest standard deviation accepted: relative for fx, fy (of f) and cx, cy (of the image size), absolute for the
distortion coefficients."""


def calibrate_camera(views: list[tuple[str, np.ndarray]], board: Board, *, min_views: int = 3) -> CameraCalibration:
    """Fit the camera to chessboard views.

    Args:
        views: ``(name, (H, W) uint8 image)`` pairs, all the same size.
        board: The chessboard.
        min_views: Fewest views with a board found.

    Raises:
        CameraCalibrationError: fewer than ``min_views`` boards found, images
            of different sizes, or a model parameter the views leave
            undetermined (its standard deviation above :data:`MAX_STD`).
    """
    import cv2  # heavy optional dependency

    sizes = {img.shape[:2] for _, img in views}
    if len(sizes) > 1:
        raise CameraCalibrationError(f"the images have different sizes: {sorted(sizes)}.")
    found, not_found = [], []
    for name, gray in views:
        corners = find_corners(gray, board)
        (found if corners is not None else not_found).append((name, corners))
    if len(found) < min_views:
        raise CameraCalibrationError(f"the {board.cols}x{board.rows} board was found in {len(found)} of "
                                     f"{len(views)} images; at least {min_views} are needed.",
                                     hint="Check --board (inner corners, COLSxROWS) and the images.")
    h, w = sizes.pop()
    obj = [board.object_points() for _ in found]
    img = [c.astype(np.float32).reshape(-1, 1, 2) for _, c in found]
    rms, k, d, _, _, std_int, _, per_view = cv2.calibrateCameraExtended(obj, img, (w, h), None, None)
    std = dict(zip(NAMES, std_int.ravel()[:9].tolist()))
    scale = {"fx": k[0, 0], "fy": k[1, 1], "cx": w, "cy": h}
    for name, limit in MAX_STD.items():
        value = std[name] / scale.get(name, 1.0)
        if not np.isfinite(value) or value > limit:
            raise CameraCalibrationError(f"the views do not determine {name}: its standard deviation is "
                                         f"{std[name]:.3g} (limit {limit * scale.get(name, 1.0):.3g}).",
                                         hint="Add views with the board tilted and in the image corners.")
    camera = CameraModel((w, h), k, d.ravel()[:5])
    return CameraCalibration(camera, std, float(rms), {n: float(e) for (n, _), e in zip(found, per_view.ravel())},
                             tuple(n for n, _ in not_found))
