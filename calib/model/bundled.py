"""Where the embedded robots and example-robot-data's URDFs are."""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path


def robots_dir() -> Path:
    """The embedded ``robots/`` folder (installed as the package ``calib.robots``)."""
    try:
        path = Path(str(resources.files("calib.robots")))
        if (path / "mybot").is_dir():
            return path
    except ModuleNotFoundError:
        pass
    return Path(__file__).resolve().parent.parent / "robots"


def mybot_urdf() -> Path:
    """The default robot: MyBot with its laser module (setup ``mybot.toml`` beside it)."""
    return robots_dir() / "mybot" / "mybot.urdf"


@functools.cache
def example_robot_data_dir() -> Path:
    """The ``robots/`` folder of the example-robot-data package (panda_description, ur_description, ...).

    Looked up once per process (a metadata scan of about 1 ms, asked once per mesh of a URDF).
    """
    from importlib import metadata  # 25 ms of imports (email, zipfile): only when example-robot-data is asked for

    dist = metadata.distribution("example-robot-data")
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    if not path.is_dir():
        raise FileNotFoundError(f"example-robot-data's robots folder is not at {path}")
    return path


def mukca_panda_dir() -> Path:
    """MUKCa's real Panda data (two sockets, six placements; MIT licence): URDF, setup and ``panda_3/``."""
    return robots_dir() / "mukca_panda"
