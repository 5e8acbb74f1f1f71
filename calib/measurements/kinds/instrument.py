"""The instrument a simulation places: setup keys for a tracker's pose, planned sockets and planes, and their
documented defaults.

The keys sit in ``[measurement]`` beside the kind's own (docs/measurements.md); ``calib simulate``, ``calib analyze``
and ``calib poses`` use them, and a calibration estimates these as nuisance, except ``planes``: a plane and flush
calibration takes the planes it names as known (:func:`calib.measurements.kinds.plane.known_planes`). The
defaults depend only on the robot (fixed-seed draws of its nominal reach), so that sampled poses and the
simulated data agree on them.
"""

from __future__ import annotations

import math

import numpy as np

from calib.errors import SetupError, suggest
from calib.model.rig import Rig
from calib.model.transforms import rot

KEYS = ("tracker", "tool", "sockets", "planes")
"""The simulation keys a kind may accept in ``[measurement]``."""
WORKSPACE_DRAWS = 400
"""Fixed-seed poses whose nominal points describe the arm's reach for the defaults."""


def _numbers(value, n: int) -> bool:
    return isinstance(value, list) and len(value) == n and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)


def placement(rig: Rig, key: str, default: np.ndarray) -> np.ndarray:
    """(4, 4) ``Trans(xyz) · Rz(yaw) · Ry(pitch) · Rx(roll)`` of ``[measurement] <key> = { xyz = [..], rpy = [..] }``
    [m, rad] (URDF convention), else ``default``.

    Raises:
        SetupError: not a table of ``xyz`` and ``rpy`` of 3 numbers each.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    table = rig.setup.measurement.options.get(key)
    if table is None:
        return np.array(default, dtype=float)
    full = f"{where}.{key}"
    if not isinstance(table, dict) or set(table) - {"xyz", "rpy"} or not all(
            _numbers(table.get(k, [0.0, 0.0, 0.0]), 3) for k in ("xyz", "rpy")):
        raise SetupError(f"'{full}' must be {{ xyz = [x, y, z], rpy = [roll, pitch, yaw] }} [m, rad], not {table!r}.",
                         path=rig.setup.path, key=full)
    xyz, (r, p, y) = table.get("xyz", [0.0, 0.0, 0.0]), table.get("rpy", [0.0, 0.0, 0.0])
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = rot("z", y) @ rot("y", p) @ rot("x", r), xyz
    return M


def workspace(rig: Rig, offset: np.ndarray) -> np.ndarray:
    """(WORKSPACE_DRAWS, 3) nominal positions of ``offset`` in the measured link at fixed-seed draws in the
    sampling ranges, in the chain's base frame [m]."""
    lo, hi = rig.sampling_ranges.T
    q = np.random.default_rng(0).uniform(lo, hi, (WORKSPACE_DRAWS, len(lo)))
    oMl = rig.model.tool_placements(q, np.zeros(len(rig.parameters)))[:, 0]
    return oMl[:, :3, :3] @ np.asarray(offset, dtype=float) + oMl[:, :3, 3]


def setup_planes(rig: Rig) -> dict[str, tuple[np.ndarray, float]] | None:
    """``[measurement] planes = { <label> = { normal = [..], d = .. } }``: ``{label: (unit normal (3,), d [m])}``
    (``n · p = d`` in the chain's base frame), or None without the key.

    Raises:
        SetupError: a plane that is not ``{ normal = [x, y, z], d = number }`` or a zero normal.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    table = rig.setup.measurement.options.get("planes")
    if table is None:
        return None
    if not isinstance(table, dict) or not table:
        raise SetupError(f"'{where}.planes' must be a table of <label> = {{ normal = [x, y, z], d = metres }}.",
                         path=rig.setup.path, key=f"{where}.planes")
    out = {}
    for label, plane in table.items():
        key = f"{where}.planes.{label}"
        problem = _plane_problem(plane)
        if problem is not None:
            at, what = problem
            raise SetupError(f"'{key}{at}' {what}.", path=rig.setup.path, key=f"{key}{at}",
                             hint="A plane is { normal = [x, y, z], d = metres } (n · p = d in the chain's base frame), "
                                  "optionally with sigma_d [m] and sigma_normal [rad].")
        n = np.array(plane["normal"], dtype=float)
        out[str(label)] = (n / np.linalg.norm(n), float(plane["d"]))
    return out


PLANE_KEYS = ("normal", "d", "sigma_d", "sigma_normal")
"""The keys of one ``planes`` entry."""


def _toml_type(value) -> str:
    """What a TOML value is, in the words of the file (a table, a list, a string, a number, a boolean)."""
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    return "a number" if isinstance(value, (int, float)) else "a date or time"


def _plane_problem(plane) -> tuple[str, str] | None:
    """``(".subkey" or "", what is wrong)`` of one ``planes`` entry, or None when it is a plane."""
    if not isinstance(plane, dict):
        return "", f"must be a table {{ normal = [x, y, z], d = metres }}, not {_toml_type(plane)}"
    unknown = [k for k in plane if k not in PLANE_KEYS]
    if unknown:
        return f".{unknown[0]}", f"is not a key of a plane ({', '.join(PLANE_KEYS)}){suggest(unknown[0], PLANE_KEYS)}"
    missing = [k for k in ("normal", "d") if k not in plane]
    if missing:
        words = {"normal": "its normal, normal = [x, y, z]", "d": "its distance from the origin, d [m]"}
        return "", "has no " + " and no ".join(f"'{k}' ({words[k]})" for k in missing)
    normal = plane["normal"]
    if not _numbers(normal, 3):
        shape = "" if isinstance(normal, list) and len(normal) == 3 else f", not {_toml_type(normal)}"
        return ".normal", f"must be 3 finite numbers [x, y, z]{shape}"
    if np.linalg.norm(plane["normal"]) == 0:
        return ".normal", "is zero: give the plane's normal direction, e.g. [0, 0, 1]"
    if not _numbers([plane["d"]], 1):
        return ".d", f"must be a number [m], not {_toml_type(plane['d'])}"
    return None


def default_planes(rig: Rig, offset: np.ndarray) -> dict[str, tuple[np.ndarray, float]]:
    """Three planes through the arm's reach (:func:`workspace`): ``table`` (normal +z, at the 30 % height
    quantile), ``wall`` (normal +x, at the 60 % quantile of x) and ``slope`` (normal (0, 0.6, 0.8), at the median)."""
    pts = workspace(rig, offset)
    normals = {"table": np.array([0.0, 0.0, 1.0]), "wall": np.array([1.0, 0.0, 0.0]),
               "slope": np.array([0.0, 0.6, 0.8])}
    quantile = {"table": 0.3, "wall": 0.6, "slope": 0.5}
    return {k: (n, float(np.quantile(pts @ n, quantile[k]))) for k, n in normals.items()}


def planes(rig: Rig, offset: np.ndarray) -> dict[str, tuple[np.ndarray, float]]:
    """The setup's planes, else :func:`default_planes`."""
    given = setup_planes(rig)
    return default_planes(rig, offset) if given is None else given


def setup_sockets(rig: Rig) -> dict[tuple[str, str], np.ndarray] | None:
    """``[measurement] sockets = { <placement> = { <socket> = [x, y, z] } }``: ``{(placement, socket): centre
    (3,) [m]}`` in the chain's base frame, or None without the key.

    Raises:
        SetupError: an entry that is not 3 numbers.
    """
    where = rig.setup.measurement.table  # the set's table in the setup, for its errors
    table = rig.setup.measurement.options.get("sockets")
    if table is None:
        return None
    if not isinstance(table, dict) or not table or not all(isinstance(v, dict) and v for v in table.values()):
        raise SetupError(f"'{where}.sockets' must be a table of <placement> = {{ <socket> = [x, y, z] }} [m].",
                         path=rig.setup.path, key=f"{where}.sockets")
    out = {}
    for place, sockets in table.items():
        for name, centre in sockets.items():
            if not _numbers(centre, 3):
                raise SetupError(f"'{where}.sockets.{place}.{name}' must be [x, y, z] in metres, not {centre!r}.",
                                 path=rig.setup.path, key=f"{where}.sockets.{place}.{name}")
            out[(str(place), str(name))] = np.array(centre, dtype=float)
    return out


def default_sockets(rig: Rig, pair: tuple[str, str, float] | None) -> dict[tuple[str, str], np.ndarray]:
    """Three placements ``p1, p2, p3`` of a two-socket fixture: socket ``a`` at the nominal ball position of the
    first three fixed-seed draws (:func:`workspace`) whose distance from the reach's median point lies between its
    40th and 60th percentiles (mid-reach: the points nearest the median point are at the base of an arm whose reach
    is symmetric about it, a UR10's, where no pose within the joint limits puts the ball), socket ``b`` ``d`` from it
    towards that point. ``pair`` is the setup's first ``distances`` entry ``(a, b, d)``; without one, sockets ``0``
    and ``1`` 0.1 m apart."""
    a, b, d = pair if pair is not None else ("0", "1", 0.1)
    pts = workspace(rig, np.zeros(3))
    centre = np.median(pts, axis=0)
    r = np.linalg.norm(pts - centre, axis=1)
    low, high = np.quantile(r, [0.4, 0.6])
    inner = pts[(r >= low) & (r <= high)][:3]
    out = {}
    for k, p in enumerate(inner):
        u = (centre - p) / max(np.linalg.norm(centre - p), 1e-12)
        out[(f"p{k + 1}", a)], out[(f"p{k + 1}", b)] = p, p + d * u
    return out
