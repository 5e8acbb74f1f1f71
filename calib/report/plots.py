"""Figures of the study and of a calibration (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

import io
from typing import Sequence

import numpy as np

from calib.report.study_tables import METHOD_LABELS, PAPER_LABELS
from calib.study.figures import Spread, StudyFigures
from calib.study.paper_figures import TABLE_IV


def _figure(*args, **kwargs):
    import matplotlib  # heavy (about 0.3 s): only runs that draw a figure pay for it

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt, plt.subplots(*args, **kwargs)


def _png(plt, fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _mean_std(v) -> tuple[float, float]:
    if isinstance(v, Spread):
        return float(v.mean), float(v.std)
    return float(v), 0.0


def accuracy_png(figures: StudyFigures, lasers: Sequence[str], paper: bool, title: str) -> bytes:
    """Fig. 4: mean testing-set distance error [mm] against calibration poses, per beam.

    Args:
        figures: The study's figures (one trial or aggregated).
        lasers: Beam names.
        paper: Also mark the paper's Table IV testing-set means.
        title: Figure title.
    """
    cases = [c for c in figures.cases if not c.noisy["lm"].after.testing[lasers[0]].empty]
    x = [c.n_calibration for c in cases]
    plt, (fig, axes) = _figure(1, len(lasers), figsize=(4.2 * len(lasers), 3.8), sharey=True, squeeze=False)
    if not cases:  # every pose calibrates (e.g. --poses 10): there is no testing set to draw
        for ax, laser in zip(axes[0], lasers):
            ax.set_title(f"beam {laser}")
            ax.text(0.5, 0.5, "no testing poses:\nevery pose is used\nfor calibration", ha="center", va="center",
                    transform=ax.transAxes)
            ax.set_xticks([])
            ax.set_yticks([])
        fig.suptitle(title)
        return _png(plt, fig)
    for ax, laser in zip(axes[0], lasers):
        for key, style, size in (("lm", "o-", 10), ("ekf", "s--", 5)):
            m, s = zip(*[_mean_std(c.noisy[key].after.testing[laser].mean) for c in cases])
            ax.errorbar(x, m, yerr=s, fmt=style, ms=size, mfc="none" if key == "lm" else None, capsize=3,
                        label=METHOD_LABELS[key])
        pred = [_mean_std(c.predicted.testing[laser])[0] for c in cases]
        ax.plot(x, pred, "k:", lw=2, label="Cramér–Rao prediction")
        if paper and laser in ("l1", "l2", "l3"):
            for key, marker in (("lse", "x"), ("ekf", "+")):
                table = TABLE_IV["testing"][key]
                pts = [(n, table[n][laser]["mean"]) for n in x if n in table]
                if pts:
                    ax.plot(*zip(*pts), marker, ms=9, mew=2, alpha=0.7, label=PAPER_LABELS[key])
        ax.set_yscale("log")
        ax.set_xlabel("calibration poses")
        ax.set_title(f"beam {laser}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("mean distance error, testing set [mm]")
    axes[0][-1].legend(fontsize=8)
    fig.suptitle(title)
    return _png(plt, fig)


MAX_BARS = 40
"""Most parameters :func:`parameters_png` draws: a larger estimate shows its largest errors (a chart of hundreds of
bars is unreadable, and its tick labels cost seconds to draw)."""


def largest(estimate: np.ndarray, is_length: np.ndarray, limit: int = MAX_BARS) -> np.ndarray:
    """Sorted indices of the ``limit`` largest errors, in scaled units (1 mm, 1 deg), or every index.

    Args:
        estimate: (p,) errors [m, rad].
        is_length: (p,) True for lengths.
        limit: Most indices kept.
    """
    if len(estimate) <= limit:
        return np.arange(len(estimate))
    scaled = np.abs(estimate) / np.where(np.asarray(is_length, dtype=bool), 1e-3, np.pi / 180)
    return np.sort(np.argsort(-scaled, kind="stable")[:limit])


def parameters_png(names: Sequence[str], is_length: np.ndarray, estimate: np.ndarray, std: np.ndarray,
                   true: np.ndarray | None, title: str) -> bytes:
    """Bar chart of estimated (± 2σ) against true errors; lengths in mm, angles in degrees.

    With more than :data:`MAX_BARS` parameters it shows the largest estimates (:func:`largest`) and says so in
    its title.
    """
    keep = largest(np.asarray(estimate, dtype=float), is_length)
    if len(keep) < len(names):
        title = f"{title}: the {len(keep)} largest of {len(names)}"
    names, is_length = [names[i] for i in keep], np.asarray(is_length, dtype=bool)[keep]
    estimate, std = np.asarray(estimate, dtype=float)[keep], np.asarray(std, dtype=float)[keep]
    true = None if true is None else np.asarray(true, dtype=float)[keep]
    plt, (fig, axes) = _figure(2, 1, figsize=(max(8.0, 0.32 * len(names)), 6.5), squeeze=False)
    for ax, mask, unit, factor in ((axes[0][0], is_length, "mm", 1e3), (axes[1][0], ~is_length, "deg", 180 / np.pi)):
        idx = np.flatnonzero(mask)
        x = np.arange(len(idx))
        if true is not None:
            ax.bar(x - 0.2, true[idx] * factor, 0.4, label="true", color="0.7")
        ax.bar(x + 0.2, estimate[idx] * factor, 0.4, yerr=2 * std[idx] * factor, capsize=2, label="estimate ± 2σ",
               color="tab:blue")
        ax.set_xticks(x, [names[i] for i in idx], rotation=90, fontsize=7)
        ax.set_ylabel(f"error [{unit}]")
        ax.axhline(0, color="k", lw=0.5)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    axes[0][0].set_title(title)
    fig.subplots_adjust(hspace=0.9)  # room for the rotated names; savefig's tight box trims the margins
    return _png(plt, fig)
