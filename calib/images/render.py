"""The exact renderer: what a camera sees of a textured plane, pixel by pixel.

Every pixel centre is mapped through the real camera model (distortion removed
by OpenCV's converged iteration, not its default 5 steps) to a ray, and the
ray is intersected with the plane; the plane's texture and the laser spots
are evaluated there. Nothing is drawn as an ellipse in the image, so the
pipeline's errors can be measured against the true spots. Pixels crossed by a
texture edge (marker cells, chessboard squares) are supersampled on an
``s x s`` grid of points, each mapped exactly in the same way, which makes
edges area-weighted as on a real sensor.

A laser spot is the footprint of a collimated Gaussian beam: the irradiance at
a screen point P is ``peak cos(theta) exp(-d^2 / (2 sigma_b^2))``, with d the
distance from P to the beam's axis and theta its incidence. A grazing beam
thus gives an elongated, dimmer spot whose centroid is still the axis' hit
point. ``sigma_b`` is set so that a beam at normal incidence looks
``spot_sigma_px`` wide in the image.

The room around the screen: a finite board (``board``) on a wall of another
albedo, a bright disc off the board (``lamp``: a window, a lamp), light that
falls off towards the image corners (``vignetting``) on top of the left-right
gradient, the arm and the laser module in front of the screen (``arm``: thick
segments from a base to the module and a disc at the module, projected through
the camera and drawn over the screen and its spots, so they hide markers and
sometimes a spot), and colour images (``spot_bgr``: a neutral grey scene with
coloured spots, e.g. red).

Not modelled: defocus, the sensor's colour mosaic, shadows, the arm's shading.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from calib.images.camera import CameraModel
from calib.images.markers import MarkerLayout


@dataclass(frozen=True)
class CameraPose:
    """Where a camera is, in the screen frame.

    Attributes:
        screen_R_camera: (3, 3) rotation; its columns are the camera's x (right),
            y (down) and z (optical axis) in the screen frame.
        position: (3,) the camera centre in the screen frame [m].
    """

    screen_R_camera: np.ndarray
    position: np.ndarray

    def to_camera(self, points_screen: np.ndarray) -> np.ndarray:
        """(..., 3) points in the camera frame of (..., 3) points in the screen frame [m]."""
        return (np.asarray(points_screen) - self.position) @ self.screen_R_camera


def look_at(position: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> CameraPose:
    """The pose of a camera at ``position`` whose optical axis goes through ``target``, ``up`` up in the image.

    Raises:
        ValueError: ``up`` is parallel to the optical axis, or ``target == position``.
    """
    position, target, up = (np.asarray(v, float) for v in (position, target, up))
    z = target - position
    if np.linalg.norm(z) == 0:
        raise ValueError("the camera looks at its own position")
    z /= np.linalg.norm(z)
    y = -up + (up @ z) * z  # image down: -up, made orthogonal to the optical axis
    if np.linalg.norm(y) < 1e-9 * max(np.linalg.norm(up), 1e-300):
        raise ValueError("'up' is parallel to the optical axis")
    y /= np.linalg.norm(y)
    return CameraPose(np.stack([np.cross(y, z), y, z], axis=1), position)


@dataclass(frozen=True)
class Plane:
    """A plane in the camera frame: the point ``origin + a u + b v`` has plane coordinates (a, b).

    Attributes:
        origin: (3,) [m]. u, v: (3,) orthonormal in-plane axes.
    """

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray

    def intersect(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) plane coordinates [m] where the rays through normalised points (..., 2) meet the plane.

        NaN where the ray is parallel to the plane or meets it behind the camera.
        """
        n = np.cross(self.u, self.v)
        d = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (self.origin @ n) / (d @ n)
        s = np.where(s > 0, s, np.nan)
        rel = s[..., None] * d - self.origin
        return np.stack([rel @ self.u, rel @ self.v], axis=-1)


def screen_plane(pose: CameraPose) -> Plane:
    """The screen plane x = 0 in the camera frame, with plane coordinates (y, z) of the screen frame."""
    rt = pose.screen_R_camera.T
    return Plane(rt @ -pose.position, rt @ np.array([0.0, 1.0, 0.0]), rt @ np.array([0.0, 0.0, 1.0]))


@dataclass(frozen=True)
class RenderOptions:
    """How the rendered image looks (intensities are fractions of full scale).

    Attributes:
        spot_sigma_px: Beam radius σ as seen in the image at normal incidence [px].
        spot_peak: Spot brightness at normal incidence, added to the background [full scale].
        white: Albedo of the screen and of white marker cells.
        black: Albedo of black cells.
        ambient: Illumination at the image centre [full scale].
        gradient: Relative change of the illumination from the left to the right edge of the image.
        noise: Standard deviation of the Gaussian sensor noise [full scale], before 8-bit quantisation.
        jpeg_quality: JPEG quality 1-100, or None for PNG.
        supersample: Points per side on pixels crossed by a texture edge.
        board: (y_min, z_min, y_max, z_max) of the board on the screen plane [m], or None for a board without end.
        wall: Albedo of the wall around the board.
        lamp: (y, z, radius) [m] of a bright disc on the screen plane (off the board), or None.
        lamp_albedo: Its albedo (above 1/ambient it saturates).
        vignetting: Relative fall-off of the light at the image corners (quadratic in the distance to the centre).
        arm: Albedo of the arm and the laser module, or None for no arm.
        arm_base: (3,) where the arm's drawn base is, screen frame [m].
        arm_radius: Radius of the arm's segments [m]; the module is a disc 1.5 times as large.
        spot_bgr: Colour of the spots (blue, green, red weights of ``spot_peak``) for a colour image, or None
            for a grey image.
    """

    spot_sigma_px: float = 4.0
    spot_peak: float = 0.4
    white: float = 0.85
    black: float = 0.05
    ambient: float = 0.6
    gradient: float = 0.2
    noise: float = 2.0 / 255.0
    jpeg_quality: int | None = None
    supersample: int = 8
    board: tuple[float, float, float, float] | None = None
    wall: float = 0.3
    lamp: tuple[float, float, float] | None = None
    lamp_albedo: float = 2.0
    vignetting: float = 0.0
    arm: float | None = None
    arm_base: tuple[float, float, float] = (-1.3, 0.1, -1.9)
    arm_radius: float = 0.06
    spot_bgr: tuple[float, float, float] | None = None


def pixel_grid(camera: CameraModel) -> np.ndarray:
    """(height, width, 2) pixel centres (u, v) [px]."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=float), np.arange(camera.height, dtype=float))
    return np.stack([u, v], axis=-1)


def plane_albedo(camera: CameraModel, xy: np.ndarray, plane: Plane, albedo: Callable[[np.ndarray], np.ndarray],
                 supersample: int) -> tuple[np.ndarray, np.ndarray]:
    """The albedo seen by each pixel, edges area-weighted, and the plane point of each pixel centre.

    Args:
        camera: The camera.
        xy: (H, W, 2) normalised coordinates of the pixel centres (:meth:`CameraModel.normalized`).
        plane: The plane, in the camera frame.
        albedo: Texture: (N, 2) plane coordinates [m] -> (N,) albedo (NaN coordinates allowed).
        supersample: Points per side on pixels whose 3 x 3 neighbourhood is not uniform.

    Returns:
        (H, W) float32 albedo, (H, W, 2) float64 plane coordinates of the pixel centres [m].
    """
    import cv2  # heavy optional dependency

    ab = plane.intersect(xy)
    centre = albedo(ab.reshape(-1, 2)).reshape(ab.shape[:2]).astype(np.float32)
    mixed = cv2.dilate(centre, np.ones((3, 3), np.uint8)) != cv2.erode(centre, np.ones((3, 3), np.uint8))
    rows, cols = np.nonzero(mixed)
    if len(rows) and supersample > 1:
        offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
        du, dv = (g.ravel() for g in np.meshgrid(offsets, offsets))
        sub = np.stack([cols[:, None] + du[None], rows[:, None] + dv[None]], axis=-1)
        values = np.empty(len(rows), np.float32)
        for start in range(0, len(rows), 20000):  # bounded memory
            block = sub[start:start + 20000]
            sub_ab = plane.intersect(camera.normalized(block))
            values[start:start + 20000] = np.nanmean(albedo(sub_ab.reshape(-1, 2)).reshape(block.shape[:2]), axis=1)
        centre[rows, cols] = values
    return centre, ab


def marker_albedo(layout: MarkerLayout, white: float, black: float) -> Callable[[np.ndarray], np.ndarray]:
    """Texture of the screen: ``white`` everywhere but on the markers' black cells (``black``)."""
    cells = [layout.cells(i) > 127 for i in range(len(layout.ids))]
    n = layout.bits + 2

    def albedo(yz: np.ndarray) -> np.ndarray:
        out = np.full(len(yz), white, dtype=np.float64)
        for centre, cell in zip(layout.centers, cells):
            u = (yz[:, 0] - centre[0]) * layout.right + layout.size / 2  # from the marker's left edge [m]
            v = centre[1] + layout.size / 2 - yz[:, 1]  # down from its top edge [m]
            inside = (u >= 0) & (u < layout.size) & (v >= 0) & (v < layout.size)
            col = np.clip((u[inside] / layout.size * n).astype(int), 0, n - 1)
            row = np.clip((v[inside] / layout.size * n).astype(int), 0, n - 1)
            out[inside] = np.where(cell[row, col], white, black)
        return out

    return albedo


def room_albedo(layout: MarkerLayout, options: RenderOptions) -> Callable[[np.ndarray], np.ndarray]:
    """Texture of the screen plane: the markers' board, ended by ``options.board`` on the wall, and the lamp."""
    screen = marker_albedo(layout, options.white, options.black)

    def albedo(yz: np.ndarray) -> np.ndarray:
        out = screen(yz)
        with np.errstate(invalid="ignore"):
            if options.board is not None:
                y0, z0, y1, z1 = options.board
                out[~((yz[:, 0] >= y0) & (yz[:, 0] < y1) & (yz[:, 1] >= z0) & (yz[:, 1] < z1))] = options.wall
            if options.lamp is not None:
                y, z, r = options.lamp
                out[(yz[:, 0] - y) ** 2 + (yz[:, 1] - z) ** 2 < r * r] = options.lamp_albedo
        return out

    return albedo


def illumination(camera: CameraModel, options: RenderOptions) -> np.ndarray:
    """(H, W) or (1, W) ambient illumination: a linear gradient along u, times the vignetting."""
    u = np.arange(camera.width) / max(camera.width - 1, 1) - 0.5
    light = (options.ambient * (1.0 + options.gradient * u))[None, :].astype(np.float32)
    if not options.vignetting:
        return light
    v = np.arange(camera.height) / max(camera.height - 1, 1) - 0.5
    r2 = (u[None, :] ** 2 + v[:, None] ** 2) / 0.5
    return (light * (1.0 - options.vignetting * r2)).astype(np.float32)


@dataclass(frozen=True)
class ScreenScene:
    """The static part of a screen image (screen, markers, light) for one camera and pose.

    Build it once with :func:`screen_scene`; every pose then only adds spots
    and noise (:func:`render_spots`).

    Attributes:
        camera, pose, layout, options: What it was built from.
        yz: (H, W, 2) screen point of each pixel centre [m] (NaN off the plane).
        background: (H, W) float32 intensity without spots or noise [full scale].
    """

    camera: CameraModel
    pose: CameraPose
    layout: MarkerLayout
    options: RenderOptions
    yz: np.ndarray
    background: np.ndarray


def screen_scene(camera: CameraModel, pose: CameraPose, layout: MarkerLayout,
                 options: RenderOptions = RenderOptions()) -> ScreenScene:
    """Map every pixel to the screen and render the screen with its markers (a few seconds at 12 MP)."""
    xy = camera.normalized(pixel_grid(camera))
    albedo, yz = plane_albedo(camera, xy, screen_plane(pose), room_albedo(layout, options), options.supersample)
    return ScreenScene(camera, pose, layout, options, yz, albedo * illumination(camera, options))


def render_spots(scene: ScreenScene, spots_screen: np.ndarray, beams_screen: np.ndarray,
                 rng: np.random.Generator, options: RenderOptions | None = None,
                 module_screen: np.ndarray | None = None) -> np.ndarray:
    """One 8-bit image of the screen with laser spots (and, with ``options.arm``, the arm in front).

    Args:
        scene: The static screen (:func:`screen_scene`).
        spots_screen: (n, 2) spot centres (y, z) on the screen [m].
        beams_screen: (n, 3) unit beam directions in the screen frame.
        rng: Draws the sensor noise.
        options: Spot and noise settings; default: the scene's.
        module_screen: (3,) the laser module's position in the screen frame [m], where the arm is drawn
            (needed with ``options.arm``).

    Returns:
        (H, W) uint8 image, or (H, W, 3) BGR with ``options.spot_bgr``.
    """
    options = scene.options if options is None else options
    f = float(np.sqrt(scene.camera.matrix[0, 0] * scene.camera.matrix[1, 1]))
    spots = np.zeros(scene.background.shape, np.float32)
    for yz, beam in zip(np.asarray(spots_screen, float), np.asarray(beams_screen, float)):
        _add_spot(spots, scene, yz, beam / np.linalg.norm(beam), f, options)
    if options.spot_bgr is None:
        image = scene.background + spots
    else:
        image = scene.background[..., None] + spots[..., None] * np.asarray(options.spot_bgr, np.float32)
    if options.arm is not None and module_screen is not None:
        hidden = arm_mask(scene, np.asarray(module_screen, float), options)
        light = np.broadcast_to(illumination(scene.camera, scene.options), hidden.shape)[hidden] * options.arm
        image[hidden] = light if image.ndim == 2 else light[:, None]
    image += rng.normal(0.0, options.noise, image.shape).astype(np.float32)
    return np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)


def arm_mask(scene: ScreenScene, module_screen: np.ndarray, options: RenderOptions | None = None) -> np.ndarray:
    """(H, W) bool, True where the arm or the laser module hides the screen.

    The arm is two segments of radius ``arm_radius``, from ``arm_base`` to an elbow (halfway, 0.3 m up) and on
    to the module, and the module a disc of 1.5 times that radius; each is projected through the camera with
    its width at its own depth.
    """
    import cv2  # heavy optional dependency

    options = scene.options if options is None else options
    base = np.asarray(options.arm_base, float)
    elbow = (base + module_screen) / 2 + [0.0, 0.0, 0.3]
    mask = np.zeros(scene.background.shape[:2], np.uint8)
    f = float(np.sqrt(scene.camera.matrix[0, 0] * scene.camera.matrix[1, 1]))
    points = np.linspace(0, 1, 12)[:, None]
    for a, b in ((base, elbow), (elbow, module_screen)):
        path = scene.pose.to_camera(a + points * (b - a))
        px = scene.camera.project(path[path[:, 2] > 0.05])
        depth = path[path[:, 2] > 0.05, 2]
        for k in range(len(px) - 1):
            width = max(int(round(2 * options.arm_radius * f / depth[k])), 1)
            cv2.line(mask, tuple(int(v) for v in np.round(px[k])), tuple(int(v) for v in np.round(px[k + 1])), 1,
                     width)
    module = scene.pose.to_camera(module_screen)
    if module[2] > 0.05:
        centre = scene.camera.project(module[None])[0]
        cv2.circle(mask, tuple(int(v) for v in np.round(centre)),
                   max(int(round(1.5 * options.arm_radius * f / module[2])), 1), 1, -1)
    return mask.astype(bool)


def _add_spot(image: np.ndarray, scene: ScreenScene, yz: np.ndarray, beam: np.ndarray, f: float,
              options: RenderOptions) -> None:
    centre = np.array([0.0, yz[0], yz[1]])
    depth = scene.pose.to_camera(centre)[2]
    if depth <= 0:
        return
    sigma_m = options.spot_sigma_px * depth / f
    cos_inc = abs(beam[0])
    u, v = scene.camera.project(scene.pose.to_camera(centre))
    half = int(np.ceil(6 * options.spot_sigma_px / max(cos_inc, 0.1))) + 2
    r0, r1 = max(int(v) - half, 0), min(int(v) + half + 1, scene.camera.height)
    c0, c1 = max(int(u) - half, 0), min(int(u) + half + 1, scene.camera.width)
    if r0 >= r1 or c0 >= c1:
        return
    window = scene.yz[r0:r1, c0:c1]
    d = np.concatenate([np.zeros(window.shape[:2] + (1,)), window - yz], axis=-1)
    perp = d - (d @ beam)[..., None] * beam
    g = np.exp(-np.einsum("...i,...i", perp, perp) / (2 * sigma_m**2))
    image[r0:r1, c0:c1] += np.nan_to_num(options.spot_peak * cos_inc * g).astype(np.float32)


def encode(image: np.ndarray, jpeg_quality: int | None = None) -> bytes:
    """The image as PNG bytes, or JPEG bytes at ``jpeg_quality``."""
    import cv2  # heavy optional dependency

    if jpeg_quality is None:
        ok, buf = cv2.imencode(".png", image)
    else:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    if not ok:
        raise ValueError("OpenCV could not encode the image")
    return buf.tobytes()
