"""The ArUco markers on the screen: their dictionary, their corners in screen coordinates.

Corner convention. A marker with centre (yc, zc), side s and ``facing = "+x"``
reads correctly from the +x side of the plane x = 0: its right points along +y
and its up along +z. OpenCV's corner order (top-left, top-right, bottom-right,
bottom-left) is then (yc - s/2, zc + s/2), (yc + s/2, zc + s/2),
(yc + s/2, zc - s/2), (yc - s/2, zc - s/2). With ``facing = "-x"`` (a camera
on the other side, e.g. behind a translucent screen) right is -y.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calib.errors import SetupError, suggest
from calib.model.setup_file import MarkerSpec


@dataclass(frozen=True)
class MarkerLayout:
    """The markers of the screen, checked against their dictionary.

    Attributes:
        dictionary: ``cv2.aruco`` predefined dictionary name.
        size: Side of the outer black square [m].
        ids: (n,) marker ids.
        centers: (n, 2) centres (y, z) in the screen frame [m].
        facing: ``"+x"`` or ``"-x"``.
        bits: Cells per side of the marker's data area (4 for DICT_4X4_*).
    """

    dictionary: str
    size: float
    ids: np.ndarray
    centers: np.ndarray
    facing: str
    bits: int

    @property
    def right(self) -> float:
        """+1 when the marker's right is +y (facing +x), -1 otherwise."""
        return 1.0 if self.facing == "+x" else -1.0

    def corners(self) -> np.ndarray:
        """(n, 4, 2) corners (y, z) [m] in OpenCV's order: top-left, top-right, bottom-right, bottom-left."""
        h = self.size / 2.0
        local = np.array([[-h, h], [h, h], [h, -h], [-h, -h]]) * np.array([self.right, 1.0])
        return self.centers[:, None, :] + local[None]

    def cells(self, marker: int) -> np.ndarray:
        """(bits + 2, bits + 2) uint8 image of marker ``marker`` (index), 0 black, 255 white; row 0 at the top."""
        import cv2  # heavy optional dependency

        return cv2.aruco.generateImageMarker(aruco_dictionary(self.dictionary), int(self.ids[marker]),
                                             self.bits + 2, borderBits=1)

    def index_of(self, marker_id: int) -> int | None:
        """Position of ``marker_id`` in :attr:`ids`, or None for an id the layout does not have."""
        hits = np.flatnonzero(self.ids == marker_id)
        return int(hits[0]) if len(hits) else None


def dictionary_names() -> tuple[str, ...]:
    """Every predefined dictionary name of ``cv2.aruco`` (``DICT_4X4_50``...)."""
    import cv2  # heavy optional dependency

    return tuple(n for n in dir(cv2.aruco) if n.startswith("DICT_"))


def aruco_dictionary(name: str):
    """The ``cv2.aruco.Dictionary`` called ``name``."""
    import cv2  # heavy optional dependency

    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def marker_layout(spec: MarkerSpec, setup_path: Path | None = None) -> MarkerLayout:
    """Check ``[screen.markers]`` against OpenCV and build the layout.

    Raises:
        SetupError: an unknown dictionary, an id beyond the dictionary's size,
            or markers that overlap; the message names the key.
    """
    names = dictionary_names()
    if spec.dictionary not in names:
        raise SetupError(f"unknown ArUco dictionary '{spec.dictionary}'.{suggest(spec.dictionary, names)}",
                         path=setup_path, key="screen.markers.dictionary",
                         hint=f"Known: {', '.join(names)}.")
    dictionary = aruco_dictionary(spec.dictionary)
    n_codes = dictionary.bytesList.shape[0]
    bad = [i for i in spec.ids if i >= n_codes]
    if bad:
        raise SetupError(f"marker id {bad[0]} is not in {spec.dictionary}, which has ids 0 to {n_codes - 1}.",
                         path=setup_path, key="screen.markers.ids")
    centers = np.asarray(spec.centers, float)
    gaps = np.abs(centers[:, None, :] - centers[None, :, :]).max(axis=-1)
    if np.any(gaps[~np.eye(len(centers), dtype=bool)] < spec.size):
        raise SetupError("two markers overlap: centres must be at least one side apart.", path=setup_path,
                         key="screen.markers.centers")
    return MarkerLayout(spec.dictionary, float(spec.size), np.asarray(spec.ids, int), centers, spec.facing,
                        int(dictionary.markerSize))
