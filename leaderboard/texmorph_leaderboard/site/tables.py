"""The site's tables: the table model (:mod:`texmorph_leaderboard.tables.model`) as what the templates
read (``_table.html``): columns with their titles split from their units, rows with their marks and
notes, and each cell's value (for sorting), text and whether it is the best."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..tables.columns import ARROWS, Column
from ..tables.model import Cell, build_table, sort_columns
from ..tables.rows import TRACK_MARKS, Row, flags, pairs_note

__all__ = ["Run", "site_table", "header", "cell", "plain_cell", "page_id", "ARROWS"]


@dataclass
class Run:
    """One row of the site with what its pages show: its results, its page, its frames and split."""

    row: Row
    res: Mapping[str, Any]
    page: str
    pred: Path | None = None  # the predictions folder, when it is there
    sheets: Path | None = None  # a folder with <pair>.png / .webp / .mp4
    split: Any = None  # the loaded split (ground truth), when available


def page_id(r: Row) -> str:
    """The file name of a row's method page."""
    return f"method-{r.key}.html"


def cell(c: Cell) -> dict[str, Any]:
    """A cell as the templates show it: its value for sorting, its text, whether it is the best."""
    if c.value is None:
        return {"value": "", "text": "—", "best": False}
    return {
        "value": repr(float(c.value)),
        "text": c.text("∞", "—") + (f" [{c.fewer}]" if c.fewer else ""),
        "best": c.best,
    }


def plain_cell(c: Column, v: Any) -> dict[str, Any]:
    """A value of one pair (a method page's rows: no best, no pair count)."""
    return cell(Cell(c, float(v) if isinstance(v, (int, float)) else None, False, 0, None, None))


def header(c: Column) -> dict[str, Any]:
    """A column title for the site: the label split from its unit, so that neither wraps."""
    label, unit = c.label, c.unit
    if unit and label.endswith(f" ({unit})"):
        label = label[: -len(unit) - 3]
    # a long title may wrap at its spaces (a short one never), never inside a word ("MSE-SSIM" keeps its
    # hyphen: U+2011)
    label = label.replace("-", "\u2011")
    if len(label) <= 10:
        label = label.replace(" ", "\u00a0")
    return {
        "id": c.id,
        "label": label,
        "unit": unit,
        "arrow": ARROWS[c.higher_is_better],
        "higher": bool(c.higher_is_better),
    }


def _sort_note(columns: Sequence[Column]) -> str:
    cols = sort_columns(columns)
    if len(cols) > 1:
        return (
            f"Default order: rows marked ‡ § ¶ after the others, then the worse of each row's ranks on "
            f"{' and '.join(c.label for c in cols)} (no single column is safe from a degenerate submission; "
            'docs/leaderboard.md, "Order"). Click a column title to sort by it.'
        )
    if not cols:
        return ""
    c = cols[0]
    return (
        f"Rows are ordered by {c.label} ({'higher' if c.higher_is_better else 'lower'} is better), rows marked "
        "‡ § ¶ after the others; click a column title to sort by it."
    )


def site_table(
    rows: Sequence[Row], columns: Sequence[Column], runs: Mapping[str, Run], ours: Sequence[str] = ()
) -> dict[str, Any]:
    """The table of ``rows`` (in the tables' order, their best cells marked) as the templates read it."""
    t = build_table(rows, columns, ours)
    out = []
    for i, r, cells in t.lines():
        run = runs[r.source]
        out.append(
            {
                "key": r.key,
                "name": r.name,
                "method_page": run.page,
                "track": TRACK_MARKS.get(r.track, r.track),
                "marks": r.marks,
                "flag_notes": "; ".join(flags(run.res)),
                "pairs_note": pairs_note(r),
                "cells": [cell(c) for c in cells],
                "ours": i in t.ours,
            }
        )
    return {"columns": [header(c) for c in columns], "rows": out, "sort": _sort_note(columns)}
