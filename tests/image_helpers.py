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
