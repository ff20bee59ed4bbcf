"""A :class:`~.model.Table` as a LaTeX booktabs ``tabular``, its notes in its last lines."""

from __future__ import annotations

from .model import Cell, Table
from .notes import table_notes
from .rows import COPY_MARK, FLAG_MARK, INTERMEDIATE_MARK, MESH_MARK, TRACK_MARKS, Row, pairs_note
from .text import latex_escape

__all__ = ["render_latex", "ARROWS"]

#: How a column title shows its direction.
ARROWS = {True: r"$\uparrow$", False: r"$\downarrow$", None: ""}
#: The marks as LaTeX typesets them.
_MARKS = {
    MESH_MARK: r"\textsuperscript{\dag}",
    FLAG_MARK: r"\textsuperscript{\ddag}",
    INTERMEDIATE_MARK: r"\textsuperscript{\S}",
    COPY_MARK: r"\textsuperscript{\P}",
}


def _cell(cell: Cell) -> str:
    if cell.value is None:
        return "--"
    s = cell.text(r"$\infty$", "--")
    return (
        (rf"\textbf{{{s}}}" if cell.best else s)
        + cell.interval_text(r"$\pm$", r"$\infty$")
        + (f" [{cell.fewer}]" if cell.fewer else "")
    )


def _method(r: Row) -> str:
    return latex_escape(r.name) + "".join(_MARKS[m] for m in r.marks) + pairs_note(r)


def _note(text: str) -> str:
    """A note as LaTeX: escaped, then its symbols and marks typeset."""
    note = latex_escape(text).replace("±", r"$\pm$").replace("×", r"$\times$")
    for mark in (FLAG_MARK, INTERMEDIATE_MARK, MESH_MARK, COPY_MARK):
        note = note.replace(mark, _MARKS[mark])
    return note


def render_latex(table: Table) -> str:
    """The table as LaTeX (booktabs; the rows of ``table.ours`` shaded, which needs
    ``\\usepackage[table]{xcolor}``), a rule between splits."""
    with_ci = table.with_ci
    ncol = 3 + len(table.columns) + (1 if with_ci else 0)
    header = (
        ["Method", "Track", "Split"]
        + ([r"$n \times s$"] if with_ci else [])
        + [f"{c.latex} {ARROWS[c.higher_is_better]}".rstrip() for c in table.columns]
    )
    lines = [
        r"\begin{tabular}{lcl" + ("c" if with_ci else "") + "r" * len(table.columns) + "}",
        r"\toprule",
        " & ".join(header) + r" \\",
        r"\midrule",
    ]
    for i, r, cells in table.lines():
        if i > 0 and r.split != table.rows[i - 1].split:
            lines.append(r"\midrule")
        fixed = [_method(r), TRACK_MARKS.get(r.track, latex_escape(r.track)), latex_escape(r.split)]
        n = [f"{r.pairs_ok} $\\times$ {r.seeds}"] if with_ci else []
        row = " & ".join(fixed + n + [_cell(c) for c in cells]) + r" \\"
        lines.append((r"\rowcolor{black!7} " if i in table.ours else "") + row)
    lines.append(r"\bottomrule")
    for text in table_notes(table, "--"):
        lines.append(rf"\multicolumn{{{ncol}}}{{l}}{{\footnotesize {_note(text)}}} \\")
    lines.append(r"\end{tabular}")
    return "\n".join(lines) + "\n"
