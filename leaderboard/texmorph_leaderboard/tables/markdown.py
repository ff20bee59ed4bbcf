"""A :class:`~.model.Table` as Markdown (GitHub's pipe tables), its notes under it."""

from __future__ import annotations

from .columns import ARROWS
from .model import Cell, Table
from .notes import table_notes
from .rows import TRACK_MARKS, Row, pairs_note
from .text import md_escape

__all__ = ["render_markdown"]


def _cell(cell: Cell) -> str:
    if cell.value is None:
        return "—"
    s = cell.text("∞", "—")
    return (
        (f"**{s}**" if cell.best else s) + cell.interval_text("±", "∞") + (f" \\[{cell.fewer}\\]" if cell.fewer else "")
    )


def _method(r: Row, ours: bool) -> str:
    return md_escape(r.name) + (" " + r.marks if r.marks else "") + pairs_note(r) + (" (ours)" if ours else "")


def render_markdown(table: Table) -> str:
    """The table as Markdown; the rows of ``table.ours`` end their name with "(ours)"."""
    with_ci = table.with_ci
    header = (
        ["Method", "Track", "Split"]
        + (["Pairs × seeds"] if with_ci else [])
        + [f"{c.label} {ARROWS[c.higher_is_better]}".rstrip() for c in table.columns]
    )
    header = [md_escape(h) for h in header]
    align = [":---", ":---:", ":---"] + ([":---:"] if with_ci else []) + ["---:"] * len(table.columns)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    for i, r, cells in table.lines():
        fixed = [_method(r, i in table.ours), TRACK_MARKS.get(r.track, md_escape(r.track)), md_escape(r.split)]
        n = [f"{r.pairs_ok} × {r.seeds}"] if with_ci else []
        lines.append("| " + " | ".join(fixed + n + [_cell(c) for c in cells]) + " |")
    lines.append("")
    for text in table_notes(table, "—"):  # our own text: nothing to escape
        lines += [text, ""]
    return "\n".join(lines).rstrip("\n") + "\n"
