"""Tables as data: one header and rows of cells, rendered to Markdown or rich.

Cells are strings already; :func:`cell` formats numbers, and figures
aggregated over trials (:class:`~calib.study.figures.Spread`) as ``mean ± std``.
Terminal tables are rendered compact (no outer border, one space of padding)
so that they fit 100 columns; :data:`TERMINAL_WIDTH`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rich import box
from rich.table import Table as RichTable
from rich.text import Text

from calib.study.figures import Share, Spread

TERMINAL_WIDTH = 100
"""Columns every terminal table fits in, without folding a cell."""


@dataclass(frozen=True)
class Table:
    """A titled table.

    Attributes:
        title: One line.
        header: Column names.
        rows: Rows of cells, each as long as ``header``.
        note: Optional sentence printed under the table.
    """

    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str = ""

    def markdown(self) -> str:
        """The table in Markdown; with no rows, its note alone (or a sentence saying it is empty)."""
        if not self.rows:
            return "\n".join([f"### {self.title}", "", self.note or "None."]) + "\n"
        lines = [f"### {self.title}", "", markdown_row(self.header), "|" + "|".join("---" for _ in self.header) + "|"]
        lines += [markdown_row(r) for r in self.rows]
        if self.note:
            lines += ["", self.note]
        return "\n".join(lines) + "\n"

    def rich(self) -> RichTable | Text:
        """The table for a terminal: compact, left-aligned title, the note as its caption (with no rows: the
        title and the note)."""
        if not self.rows:
            return Text(f"{self.title}\n{self.note or 'None.'}")
        t = RichTable(title=Text(self.title), caption=Text(self.note) if self.note else None, title_justify="left",
                      caption_justify="left", box=box.SIMPLE_HEAD, pad_edge=False, padding=(0, 1))
        for h in self.header:
            t.add_column(Text(h), overflow="fold")  # Text: units in brackets are not console markup
        for r in self.rows:
            t.add_row(*(Text(c) for c in r))
        return t


def markdown_row(cells) -> str:
    """One Markdown table row; pipes and line breaks in a cell are escaped so that they do not split it."""
    return "| " + " | ".join(str(c).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")
                             for c in cells) + " |"


def cell(value, digits: int = 2, sci: bool = False) -> str:
    """Format a number, a :class:`Spread` (``mean ± std``), a :class:`Share` (percent), or None (an em dash)."""
    if value is None:
        return "—"
    if isinstance(value, Spread):
        return f"{_num(value.mean, digits, sci)} ± {_num(value.std, digits, sci)}"
    if isinstance(value, Share):
        return f"{100 * value.fraction_true:.0f}%"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        return _num(value, digits, sci)
    return str(value)


def _num(v: float, digits: int, sci: bool) -> str:
    if isinstance(v, int) and not isinstance(v, bool):
        return f"{v:,}"
    if not math.isfinite(v):
        return str(v)
    return f"{v:.{digits}e}" if sci else f"{v:.{digits}f}"


def selection_table(selection) -> tuple[Table, ...]:
    """The table of the parameters ``preset = "auto"`` left out, for a
    :class:`~calib.analysis.auto_selection.BaseSelection` (none for other presets, ``selection`` None)."""
    if selection is None:
        return ()
    rows = tuple((name, " and ".join(like) or "not seen by the measurements") for name, like in selection.dropped)
    return (Table(f"Parameters left out by preset auto ({len(selection.base)} of {selection.n_full} estimated)",
                  ("Parameter", "Moves the spots like"), rows, note=f"Rank rule: {selection.rule}."),)
