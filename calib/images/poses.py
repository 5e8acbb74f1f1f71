"""The image folder's ``poses.csv``: which image was taken at which joint values.

Format: ``#`` starts a comment line; the header is ``image`` (one image with
every beam) or ``image_<laser>`` for every laser (one image per beam, lasers
switched on one at a time), then one column per actuated joint named as in the
URDF [rad or m]; every further line is one pose. Image names are relative to
the folder; PNG or JPEG, colour or grey.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.errors import InputError, suggest
from calib.files import decode_text, read_input

POSES_FILE = "poses.csv"


class ImageFileError(InputError):
    """An image folder, its ``poses.csv`` or one of its images that cannot be used."""


@dataclass(frozen=True)
class PoseImages:
    """The poses of an image folder.

    Attributes:
        folder: The folder.
        joint_names: Joint order of ``q``.
        laser_names: Laser order of the rig.
        q: (n, n_joints) joint values [rad or m].
        images: Per pose, one image name (every beam) or one per laser (laser order).
        per_laser: True for one image per laser.
        lines: (n,) line of each pose in ``poses.csv``.
    """

    folder: Path
    joint_names: tuple[str, ...]
    laser_names: tuple[str, ...]
    q: np.ndarray
    images: tuple[tuple[str, ...], ...]
    per_laser: bool
    lines: np.ndarray

    def __len__(self) -> int:
        return len(self.q)

    @property
    def path(self) -> Path:
        return self.folder / POSES_FILE


def read_pose_images(folder: str | Path, joint_names: tuple[str, ...], laser_names: tuple[str, ...]) -> PoseImages:
    """Read and check ``folder/poses.csv``; every image it names must exist.

    Raises:
        ImageFileError: naming the file, line and column: no folder or no
            ``poses.csv``, a missing or unknown column, a non-numeric value,
            an image that is not in the folder, a repeated row, or an image
            that two rows name (with other joint values).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ImageFileError("the image folder does not exist.", path=folder)
    path = folder / POSES_FILE
    text = decode_text(read_input(path, ImageFileError, "poses file", hint="List the images and joint values, "
                                  "see docs/camera.md."), path, ImageFileError, "poses file")
    rows = [(i, row) for i, row in enumerate(csv.reader(io.StringIO(text)), start=1)
            if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#")]
    if not rows:
        raise ImageFileError("the poses file has no header.", path=path)
    header_line, header = rows[0]
    header = [c.strip() for c in header]
    per_laser = "image" not in header
    image_cols = [f"image_{l}" for l in laser_names] if per_laser else ["image"]
    known = (*image_cols, *joint_names)
    for name in header:
        if name not in known:
            raise ImageFileError(f"unknown column '{name}'.{suggest(name, known)}", path=path, line=header_line,
                                 column=name, hint=f"The header must be: {','.join(('image', *joint_names))} "
                                 f"(or image_<laser> for every laser).")
    for name in known:
        if name not in header:
            raise ImageFileError(f"column '{name}' is missing.", path=path, line=header_line, column=name)
    col = {name: header.index(name) for name in header}
    q, images, lines = [], [], []
    seen: dict[str, int] = {}  # image name -> index of the first row that names it
    for line, row in rows[1:]:
        if len(row) != len(header):
            raise ImageFileError(f"the row has {len(row)} cells, the header {len(header)}.", path=path, line=line)
        names = tuple(row[col[c]].strip() for c in image_cols)
        for c, name in zip(image_cols, names):
            if not (folder / name).is_file():
                raise ImageFileError(f"image '{name}' is not in {folder}.", path=path, line=line, column=c)
        q.append([_number(row[col[j]], path, line, j) for j in joint_names])
        _check_repeat(names, image_cols, q, images, lines, seen, path, line)
        for name in names:
            seen.setdefault(name, len(images))
        images.append(names)
        lines.append(line)
    if not q:
        raise ImageFileError("the poses file lists no images.", path=path)
    return PoseImages(folder, tuple(joint_names), tuple(laser_names), np.array(q), tuple(images), per_laser,
                      np.array(lines))


def _check_repeat(names: tuple[str, ...], columns: list[str], q: list, images: list, lines: list,
                  seen: dict[str, int], path: Path, line: int) -> None:
    """Refuse a row that repeats an earlier one, or names an image an earlier row (or this one) names."""
    for c, name in zip(columns, names):
        if names.count(name) > 1:
            raise ImageFileError(f"image '{name}' is named twice in the row.", path=path, line=line, column=c,
                                 hint="Each beam has its own image.")
        if name in seen:
            first = seen[name]
            if images[first] == names and q[first] == q[-1]:
                raise ImageFileError(f"the row repeats line {lines[first]}.", path=path, line=line,
                                     hint="Delete the repeated row: a pose counts once.")
            raise ImageFileError(f"image '{name}' is also named on line {lines[first]}, with other "
                                 f"{'joint values' if images[first] == names else 'images'}.", path=path, line=line,
                                 column=c, hint="One image shows one pose: fix the joint values or the image name.")


def _number(cell: str, path: Path, line: int, column: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise ImageFileError(f"'{cell.strip()}' is not a number.", path=path, line=line, column=column) from None
    if not math.isfinite(value):
        raise ImageFileError(f"'{cell.strip()}' is not a finite number.", path=path, line=line, column=column)
    return value


def poses_csv(names: list[tuple[str, ...]], q: np.ndarray, joint_names: tuple[str, ...],
              laser_names: tuple[str, ...] | None = None, comments: tuple[str, ...] = ()) -> str:
    """The text of a ``poses.csv``: ``image`` (or ``image_<laser>`` when ``laser_names`` is given) and joints."""
    cols = [f"image_{l}" for l in laser_names] if laser_names else ["image"]
    out = [f"# {c}" for c in comments] + [",".join([*cols, *joint_names])]
    out += [",".join([*n, *(repr(float(v)) for v in row)]) for n, row in zip(names, np.asarray(q, float))]
    return "\n".join(out) + "\n"
