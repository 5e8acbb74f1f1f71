"""A folder of images to a measurement set: every pose, in parallel, with its per-image report.

The measurement CSV it writes is the one ``calib run --measurements`` reads;
a ``# image <name>`` comment line above each row keeps every pose traceable to
its image(s). The report lists every image, accepted or not, with its reasons.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from calib.images.camera import CameraModel
from calib.images.extract import REASONS, ExtractionOptions, ImageResult, extract_image, read_image
from calib.images.markers import MarkerLayout
from calib.images.poses import PoseImages
from calib.images.search import ScreenArea
from calib.measurements.dataset import MeasurementSet
from calib.workers import map_in_processes


@dataclass(frozen=True)
class PoseResult:
    """One pose: its image results and, when every image is accepted, its spots.

    Attributes:
        line: Line of the pose in ``poses.csv``.
        images: One result per image (one image, or one per laser).
        spots_screen: (L, 2) spots (y, z) in laser order [m], or None when rejected.
    """

    line: int
    images: tuple[ImageResult, ...]
    spots_screen: np.ndarray | None

    @property
    def accepted(self) -> bool:
        return self.spots_screen is not None


@dataclass(frozen=True)
class FolderResult:
    """Every pose of an image folder.

    Attributes:
        poses: The folder's ``poses.csv``.
        results: One per pose, in file order.
    """

    poses: PoseImages
    results: tuple[PoseResult, ...]

    @property
    def accepted(self) -> np.ndarray:
        """(n,) True for the poses whose images were all accepted."""
        return np.array([r.accepted for r in self.results], dtype=bool)

    def measurements(self, source: Path | None = None) -> MeasurementSet:
        """The accepted poses as a measurement set (``lines`` are those of ``poses.csv``)."""
        keep = self.accepted
        spots = np.array([r.spots_screen for r in self.results if r.accepted]).reshape(-1, len(self.poses.laser_names), 2)
        return MeasurementSet(self.poses.joint_names, self.poses.laser_names, self.poses.q[keep], spots,
                              source if source is not None else self.poses.path, self.poses.lines[keep])

    def reason_counts(self) -> dict[str, int]:
        """``{reason code: images rejected for it}`` (an image may have several)."""
        counts = {code: 0 for code in REASONS}
        for r in self.results:
            for image in r.images:
                for code in image.reasons:
                    counts[code] += 1
        return counts

    def measurements_csv(self, comments: tuple[str, ...] = ()) -> str:
        """The measurement CSV, a ``# image`` comment line above each row."""
        data = self.measurements()
        out = [f"# {c}" for c in comments] + [",".join(data.columns)]
        accepted = [r for r in self.results if r.accepted]
        for r, q, s in zip(accepted, data.q, data.spots.reshape(len(data), -1)):
            out.append(f"# image {' '.join(i.image for i in r.images)} (poses.csv line {r.line})")
            out.append(",".join(repr(float(v)) for v in np.concatenate([q, s])))
        return "\n".join(out) + "\n"

    def report_csv(self) -> str:
        """One row per image: status, reasons, the homography's residual and the spots in px and mm.

        Comment lines at the top count the images per reason, one line each.
        """
        out = io.StringIO()
        counts = self.reason_counts()
        n_images = sum(len(r.images) for r in self.results)
        out.write(f"# {self.summary()}\n# {n_images} images\n")
        for code, n in counts.items():
            if n:
                out.write(f"# {code}: {n} images: {REASONS[code]}\n")
        w = csv.writer(out, lineterminator="\n")
        w.writerow(["image", "poses_line", "status", "reasons", "markers", "homography_rms_px", "homography_max_px",
                    "blobs", "dropped", "spots_px", "spots_mm", "label_residual_mm", "label_second_mm"])
        for r in self.results:
            for i in r.images:
                w.writerow([i.image, r.line, "accepted" if i.accepted else "rejected", ";".join(i.reasons),
                            i.n_markers, _fmt(i.homography_rms_px), _fmt(i.homography_max_px), len(i.blobs),
                            i.dropped, _points(i.spots_px, 1.0, 2), _points(i.spots_screen, 1e3, 3),
                            _fmt(i.label_residual_m * 1e3), _fmt(i.label_second_m * 1e3)])
        return out.getvalue()

    def summary(self) -> str:
        """One line: accepted poses and rejections by reason."""
        n, k = len(self.results), int(self.accepted.sum())
        counts = ", ".join(f"{REASONS[c]}: {v}" for c, v in self.reason_counts().items() if v)
        return f"{k} of {n} poses accepted" + (f"; rejected images by reason: {counts}" if counts else "")


def _fmt(value: float) -> str:
    return "" if not np.isfinite(value) else f"{value:.4f}"


def _points(points: np.ndarray, scale: float, digits: int) -> str:
    """``"a b; c d"``: (k, 2) points times ``scale``."""
    return "; ".join(f"{a * scale:.{digits}f} {b * scale:.{digits}f}" for a, b in np.asarray(points).reshape(-1, 2))


@dataclass(frozen=True)
class _Task:
    folder: Path
    names: tuple[str, ...]
    line: int
    predicted: np.ndarray
    per_laser: bool
    camera: CameraModel
    layout: MarkerLayout
    options: ExtractionOptions
    area: ScreenArea | None


def _extract_pose(task: _Task) -> PoseResult:
    per_laser = task.per_laser or len(task.predicted) == 1
    results = []
    for name in task.names:
        image = read_image(task.folder / name, task.camera)
        n_beams = 1 if per_laser else len(task.predicted)
        results.append(extract_image(image, task.camera, task.layout, n_beams, None if per_laser else task.predicted,
                                     task.options, name, task.area))
    spots = None
    if all(r.accepted for r in results):
        spots = np.concatenate([r.spots_screen for r in results]) if per_laser else results[0].spots_screen
    return PoseResult(task.line, tuple(results), spots)


def _single_core() -> None:
    import cv2  # heavy optional dependency

    cv2.setNumThreads(1)


def extract_folder(poses: PoseImages, camera: CameraModel, layout: MarkerLayout, predicted: np.ndarray,
                   options: ExtractionOptions = ExtractionOptions(), jobs: int = 1,
                   progress: Callable[[int], None] | None = None, area: ScreenArea | None = None) -> FolderResult:
    """Extract the spots of every pose of an image folder.

    Args:
        poses: The folder's ``poses.csv`` (:func:`calib.images.poses.read_pose_images`).
        camera: The camera model.
        layout: The screen's markers.
        predicted: (n, L, 2) nominal spots of each pose [m] (the labels' reference).
        options: Thresholds.
        jobs: Worker processes (1: in this process).
        progress: Called with 1 after each pose.
        area: The screen area the spots are searched in (None: the whole image).

    Raises:
        ImageFileError: an image is missing, unreadable or not the camera's size.
    """
    tasks = [_Task(poses.folder, names, int(line), np.asarray(p), poses.per_laser, camera, layout, options, area)
             for names, line, p in zip(poses.images, poses.lines, predicted)]
    results = []
    if jobs <= 1:
        _single_core()
        iterator = map(_extract_pose, tasks)
        for r in iterator:
            results.append(r)
            if progress:
                progress(1)
    else:
        results = map_in_processes(_extract_pose, tasks, jobs, start="spawn", initializer=_single_core,
                                   on_result=lambda _: progress(1) if progress else None)
    return FolderResult(poses, tuple(results))
