"""Tables as data: one header and rows of cells, rendered to Markdown or rich.

Cells are strings already; :func:`cell` formats numbers, and aggregated
``{"mean", "std"}`` figures as ``mean ± std``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rich.table import Table as RichTable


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
        lines = [f"### {self.title}", "", "| " + " | ".join(self.header) + " |",
                 "|" + "|".join("---" for _ in self.header) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in self.rows]
        if self.note:
            lines += ["", self.note]
        return "\n".join(lines) + "\n"

    def rich(self) -> RichTable:
        t = RichTable(title=self.title, caption=self.note or None, title_justify="left", caption_justify="left")
        for h in self.header:
            t.add_column(h, overflow="fold")
        for r in self.rows:
            t.add_row(*r)
        return t


def cell(value, digits: int = 2, sci: bool = False) -> str:
    """Format a number, an aggregated ``{"mean", "std"}`` figure, or None (as an em dash)."""
    if value is None:
        return "—"
    if isinstance(value, dict) and "mean" in value:
        m, s = value["mean"], value["std"]
        return f"{_num(m, digits, sci)} ± {_num(s, digits, sci)}"
    if isinstance(value, dict) and "fraction_true" in value:
        return f"{100 * value['fraction_true']:.0f}%"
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
