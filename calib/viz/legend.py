"""A view's legend as a PNG image (matplotlib, no screen needed): its title, a line below it, and one row per
colour (:class:`~calib.measurements.kinds.marks.Legend`)."""

from __future__ import annotations

import io

import numpy as np

from calib.measurements.kinds.marks import Legend

WIDTH_IN, DPI = 7.6, 100
"""Image width [in] and resolution; the height follows the legend's aspect ratio."""


def _hex(color: int) -> str:
    return f"#{color:06x}"


def legend_png(legend: Legend) -> bytes:
    """The legend as PNG bytes, with an opaque white background, of the legend rectangle's aspect ratio."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # 0.3-0.5 s: only when a legend is drawn
    from matplotlib.figure import Figure

    rows = legend.rows
    fig = Figure(figsize=(WIDTH_IN, WIDTH_IN * legend.height / legend.width), dpi=DPI, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.axis("off")
    ax.text(0.03, 0.92, legend.title, fontsize=15, weight="bold", va="center")
    ax.text(0.03, 0.80, legend.subtitle, fontsize=12, va="center", color="#444444")
    for i, (swatch, color, text) in enumerate(rows):
        y = 0.66 - i * 0.6 / max(len(rows) - 1, 1)
        _swatch(ax, swatch, color, y, legend.patch_opacity)
        ax.text(0.13, y, text, fontsize=13, va="center")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", facecolor="white")
    return buf.getvalue()


def _swatch(ax, swatch: str, color: int, y: float, patch_opacity: float) -> None:
    x0, x1 = 0.03, 0.10
    if swatch == "patch":
        ax.fill_between([x0, x1], y - 0.04, y + 0.04, color=_hex(color), alpha=patch_opacity, lw=0)
    elif swatch == "line":
        ax.plot([x0, x1], [y, y], color=_hex(color), lw=3, solid_capstyle="butt")
    elif swatch == "ring":
        ax.plot([np.mean([x0, x1])], [y], "o", mfc="none", mec=_hex(color), mew=3, ms=13)
    else:
        ax.plot([np.mean([x0, x1])], [y], "o", color=_hex(color), ms=7)
