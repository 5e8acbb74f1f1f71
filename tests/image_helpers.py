"""Shared small rendered scenes for the image tests (640 x 480, built once per session)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from calib.images.render import RenderOptions, screen_scene
from calib.images.simulation import setup_camera
from calib.model.bundled import mybot_urdf
from calib.model.rig import load_rig

SMALL_SETUP = Path(__file__).resolve().parent / "data" / "camera_small.toml"


@functools.lru_cache(maxsize=None)
def small_rig():
    return load_rig(mybot_urdf(), SMALL_SETUP)


@functools.lru_cache(maxsize=None)
def small_scene(supersample: int = 8):
    camera, layout, pose = setup_camera(small_rig(), for_rendering=True)
    return screen_scene(camera, pose, layout, RenderOptions(supersample=supersample))


NORMAL = np.array([1.0, 0.0, 0.0])
"""A beam meeting the screen at normal incidence (from the robot's side, -x)."""


def beams(n: int) -> np.ndarray:
    return np.tile(NORMAL, (n, 1))


# ------------------------------------------------------------------ an independent scene generator
# It shares no code with calib.images.render: the board is a texture drawn with cv2.aruco markers and warped into
# the image by its own homography (cv2.warpPerspective), the spots are Gaussians drawn in the image at the
# homography's image of their screen position, the arm is a cv2.fillPoly polygon, the light a numpy vignetting.
FOREIGN_SIZE = (1200, 900)
FOREIGN_MARKERS = dict(dictionary="DICT_4X4_50", size=0.3, ids=(3, 7, 11, 19, 23, 31),
                       centers=((-1.3, 0.85), (0.0, 0.9), (1.3, 0.85), (-1.3, -0.85), (0.0, -0.9), (1.3, -0.85)))
FOREIGN_BOARD = (-1.6, -1.15, 1.6, 1.15)
"""(y_min, z_min, y_max, z_max) of the board [m]; the [screen] area given to the pipeline is the same."""


def foreign_layout():
    from calib.images.markers import marker_layout
    from calib.model.setup_file import MarkerSpec

    m = FOREIGN_MARKERS
    return marker_layout(MarkerSpec(m["dictionary"], m["size"], m["ids"], np.array(m["centers"]), "+x"))


def foreign_homography(tilt: float = 0.04) -> np.ndarray:
    """(3, 3) screen (y, z) [m] -> image pixels: about 2.9 mm per pixel, a slight perspective."""
    s = 1 / 0.0029
    a = np.array([[s, 0.0, 599.5], [0.0, -s, 449.5], [0.0, 0.0, 1.0]])
    return a @ np.array([[1.0, 0.02, 0.0], [-0.01, 1.0, 0.0], [tilt, -0.5 * tilt, 1.0]])


def foreign_camera():
    from calib.images.camera import CameraModel

    return CameraModel(FOREIGN_SIZE, np.array([[1200.0, 0, 599.5], [0, 1200.0, 449.5], [0, 0, 1]]), np.zeros(5))


def foreign_image(spots_yz, *, seed=0, wall=0.3, board=0.7, sigma_px=3.0, contrast=0.35, arm=None, lamp=0.08,
                  vignetting=0.3, noise=2.0, jpeg=92, colour=None, h=None):
    """An image of the board with spots at ``spots_yz`` (n, 2) [m]: (H, W) uint8, or BGR with ``colour``.

    Args:
        lamp: Radius of a bright disc on the wall, off the board [m] (0: none).
        arm: (k, 2) polygon of the arm in image pixels, drawn over everything (albedo 0.2), or None.
        colour: (b, g, r) weights of the spots' colour for a colour image, or None for grey.
        h: The homography (default :func:`foreign_homography`).
    """
    import cv2

    image = _board_image(wall, board, lamp) if h is None else _board_image.__wrapped__(wall, board, lamp, h)
    h = foreign_homography() if h is None else h
    w, hh = FOREIGN_SIZE
    u, v = np.meshgrid(np.arange(w), np.arange(hh))
    light = 0.7 * (1 - vignetting * (((u - w / 2) / w) ** 2 + ((v - hh / 2) / hh) ** 2) * 2)
    spots = np.zeros((hh, w), np.float32)
    r = int(np.ceil(6 * sigma_px))
    for y, z in np.asarray(spots_yz, float).reshape(-1, 2):
        p = h @ [y, z, 1.0]
        su, sv = p[:2] / p[2]
        c0, r0 = max(int(su) - r, 0), max(int(sv) - r, 0)
        du, dv = u[r0:int(sv) + r, c0:int(su) + r] - su, v[r0:int(sv) + r, c0:int(su) + r] - sv
        spots[r0:int(sv) + r, c0:int(su) + r] += contrast * np.exp(-(du**2 + dv**2) / (2 * sigma_px**2))
    rng = np.random.default_rng(seed)
    if colour is None:
        out = image * light + spots
    else:
        out = (image * light)[..., None] + spots[..., None] * np.asarray(colour, np.float32)
    if arm is not None:
        mask = np.zeros((hh, w), np.uint8)
        cv2.fillPoly(mask, [np.asarray(arm, np.int32)], 1)
        out[mask > 0] = 0.2 * 0.7
    out = np.clip(np.rint(out * 255 + rng.normal(0, noise, out.shape)), 0, 255).astype(np.uint8)
    if jpeg is None:
        return out
    ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, jpeg])
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)


@functools.lru_cache(maxsize=8)
def _board_image(wall: float, board: float, lamp: float, h: np.ndarray | None = None) -> np.ndarray:
    """The board, its markers, the wall and the lamp warped into the image (float32, albedo)."""
    import cv2

    h = foreign_homography() if h is None else h
    texel = 0.002  # [m] per texture pixel
    y0, z0, y1, z1 = -2.5, -2.0, 2.5, 2.0  # the texture covers the wall around the board
    tex = np.full((int((z1 - z0) / texel), int((y1 - y0) / texel)), wall, np.float32)
    to_tex = lambda y, z: (int(round((y - y0) / texel)), int(round((z1 - z) / texel)))  # noqa: E731
    by0, bz0, by1, bz1 = FOREIGN_BOARD
    cv2.rectangle(tex, to_tex(by0, bz1), to_tex(by1, bz0), board, -1)
    m = FOREIGN_MARKERS
    side = int(round(m["size"] / texel))
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    for marker, (yc, zc) in zip(m["ids"], m["centers"]):
        img = cv2.aruco.generateImageMarker(dictionary, marker, side, borderBits=1).astype(np.float32) / 255
        c, r = to_tex(yc - m["size"] / 2, zc + m["size"] / 2)
        tex[r:r + side, c:c + side] = np.where(img > 0.5, board, 0.05)
    if lamp:  # a bright lamp on the wall, off the board
        cv2.circle(tex, to_tex(0.5, 1.24), int(round(lamp / texel)), 3.0, -1)
    tex_to_screen = np.array([[texel, 0, y0 + texel / 2], [0, -texel, z1 - texel / 2], [0, 0, 1]])  # texel centres
    w, hh = FOREIGN_SIZE
    return cv2.warpPerspective(tex, h @ tex_to_screen, (w, hh), flags=cv2.INTER_LINEAR, borderValue=wall)


def foreign_area():
    from calib.images.search import ScreenArea

    y0, z0, y1, z1 = FOREIGN_BOARD
    return ScreenArea(np.array([y0, z0]), np.array([y1, z1]))
