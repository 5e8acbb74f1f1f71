"""The legend drawn beside the screen: what each colour is, the RMS errors and
the error-line scale, as a PNG image (matplotlib, no screen needed)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from calib.viz.scene import Scene

WIDTH_IN, DPI = 7.6, 100
"""Image width [in] and resolution; the height follows the legend's aspect ratio."""
LEGEND_ASPECT = 1.9
"""Width / height of the legend image (and of its rectangle in the scene)."""


def _hex(color: int) -> str:
    return f"#{color:06x}"


def legend_rows(scene: Scene) -> list[tuple[str, int, str]]:
    """``(kind, colour, text)`` per row; kind is ``"patch"``, ``"line"``, ``"ring"`` or ``"dot"``."""
    pal = scene.options.palette
    w, h = scene.screen.size
    measured = "measured spots" + (" (simulated: paper errors + camera noise)" if scene.simulated else "")
    rows = [("patch", pal.screen, f"screen, {w:g} m x {h:g} m (plane x = 0 of frame {{0}})"),
            ("line", pal.beam, f"beams of the {scene.display.name} model"),
            ("ring", pal.measured, measured)]
    for p in scene.predictions:
        rows.append(("dot", getattr(pal, p.name), f"{p.name} prediction, RMS error {1e3 * scene.rms_error(p):.2f} mm"))
    scales = ", ".join(f"{name} x {s:g}" for name, s in scene.error_scales.items())
    rows.append(("line", pal.error, f"error lines, predicted to measured: {scales}"))
    return rows


def legend_png(scene: Scene) -> bytes:
    """The legend as PNG bytes, with an opaque white background."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # 0.3-0.5 s: only when a legend is drawn
    from matplotlib.figure import Figure

    rows = legend_rows(scene)
    fig = Figure(figsize=(WIDTH_IN, WIDTH_IN / LEGEND_ASPECT), dpi=DPI, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.axis("off")
    title = f"{scene.display.rig.robot.name}: {scene.n_poses} poses ({_source(scene)})"
    ax.text(0.03, 0.92, title, fontsize=15, weight="bold", va="center")
    ax.text(0.03, 0.80, "Open Controls > Animations > time: the time [s] is the pose index", fontsize=12,
            va="center", color="#444444")
    for i, (kind, color, text) in enumerate(rows):
        y = 0.66 - i * 0.6 / max(len(rows) - 1, 1)
        _swatch(ax, kind, color, y, scene.options.palette.screen_opacity)
        ax.text(0.13, y, text, fontsize=13, va="center")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", facecolor="white")
    return buf.getvalue()


def _swatch(ax, kind: str, color: int, y: float, screen_opacity: float) -> None:
    x0, x1 = 0.03, 0.10
    if kind == "patch":
        ax.fill_between([x0, x1], y - 0.04, y + 0.04, color=_hex(color), alpha=screen_opacity, lw=0)
    elif kind == "line":
        ax.plot([x0, x1], [y, y], color=_hex(color), lw=3, solid_capstyle="butt")
    elif kind == "ring":
        ax.plot([np.mean([x0, x1])], [y], "o", mfc="none", mec=_hex(color), mew=3, ms=13)
    else:
        ax.plot([np.mean([x0, x1])], [y], "o", color=_hex(color), ms=7)


def _source(scene: Scene) -> str:
    if scene.simulated:
        return f"simulated, seed {scene.seed}"
    return Path(scene.source).name
