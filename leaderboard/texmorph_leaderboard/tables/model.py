"""The table model every format renders: rows in their order, columns, and each cell once, with
whether it is the best of its column, how many pairs it is over and its interval.

Markdown, LaTeX, CSV and the site read a :class:`Table` (:func:`build_table`, or :func:`compile_table`
from results files): none of them sorts, ranks or picks the best cells itself, so they cannot disagree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Iterable, Mapping, Sequence

from texmorph.errors import TexmorphError

from .columns import (
    PAPER_METRICS,
    Column,
    aggregation_of,
    check_metric_ids,
    chosen_metric_ids,
    format_value,
    metric_columns,
)
from .rows import Row, check_comparable, config_key, fewer_pairs, table_rows, with_study

__all__ = [
    "Cell",
    "Table",
    "DEFAULT_SORT",
    "CI_MODES",
    "build_table",
    "compile_table",
    "check_highlight",
    "sort_columns",
    "sort_rows",
    "best_cells",
]

#: The default order of the rows within a split (docs/leaderboard.md, "Order"): the rows with a validity
#: mark (‡ § ¶) after the others, then the weakest link of these two columns, i.e. the worse of a row's two
#: ranks, then the mean of the two. No single column is safe: every one is won by a submission of the
#: degenerate corpus that carries no mark (MSE-SSIM and ΔE max by the cross-fade, ghosting, ΔE and EI by
#: the cut, MSE-SSIM (paper) by a per-view warp), but each of those is worst or nearly worst on ghosting (the
#: blends) or on ΔE max (the cut, a repeated or shuffled frame).
DEFAULT_SORT = ("ghosting", "delta_e_max")
#: When tables show confidence intervals (:func:`compile_table`'s ``ci``).
CI_MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class Cell:
    """One value of a row in one column, as every format shows it."""

    column: Column
    value: float | None  # None: not reported ("—")
    best: bool  # the best of its column within the split (bold; ties all bold, compared as displayed)
    pairs: int  # the pairs the value is over
    fewer: int | None  # ``pairs`` when fewer than the row's scored pairs (shown "[k]")
    ci: tuple[float, float] | None  # the 95 % interval over pairs x seeds, when the table shows one

    @property
    def half_width(self) -> float | None:
        """The larger distance from the value to either end of its interval (the ± a cell shows)."""
        if self.ci is None or self.value is None:
            return None
        return max(self.value - self.ci[0], self.ci[1] - self.value, 0.0)

    def text(self, infinity: str, missing: str) -> str:
        """The value in its column's format (``infinity`` for ±inf, ``missing`` when not reported)."""
        return missing if self.value is None else format_value(self.value, self.column.fmt, infinity)

    def interval_text(self, pm: str, infinity: str) -> str:
        """`` ± h`` (``pm`` is the format's ±) when the cell has an interval, else nothing."""
        h = self.half_width
        if h is None:
            return ""
        return f" {pm} {format_value(h, self.column.fmt.lstrip('+- '), infinity)}"


@dataclass(frozen=True)
class Table:
    """Rows (grouped by split, in the default order), columns, and the cells of each row."""

    rows: tuple[Row, ...]
    columns: tuple[Column, ...]
    cells: tuple[tuple[Cell, ...], ...]  # [row][column]
    ours: frozenset[int] = frozenset()  # indices of the rows marked as ours (--highlight)

    @property
    def with_ci(self) -> bool:
        """Whether the table shows intervals (and the Pairs x seeds column): some row has one."""
        return any(r.ci for r in self.rows)

    def lines(self) -> Iterable[tuple[int, Row, tuple[Cell, ...]]]:
        """(index, row, its cells) in the table's order: the one loop every format's body is."""
        for i, r in enumerate(self.rows):
            yield i, r, self.cells[i]


def build_table(rows: Sequence[Row], columns: Sequence[Column], highlight: Iterable[str] = ()) -> Table:
    """The table of ``rows`` (sorted here: :func:`sort_rows`), its best cells marked; the rows of the method
    ids in ``highlight`` are ours (:func:`check_highlight` says whether those ids name rows)."""
    ordered = sort_rows(list(rows), columns)
    bold = best_cells(ordered, columns)
    marked = set(highlight)
    cells = tuple(
        tuple(
            Cell(
                column=c,
                value=r.values.get(c.id),
                best=(i, c.id) in bold,
                pairs=r.counts.get(c.id, 0),
                fewer=fewer_pairs(r, c.id),
                ci=r.ci.get(c.id),
            )
            for c in columns
        )
        for i, r in enumerate(ordered)
    )
    ours = frozenset(i for i, r in enumerate(ordered) if r.method_id in marked)
    return Table(tuple(ordered), tuple(columns), cells, ours)


def check_highlight(highlight: Sequence[str] | str, method_ids: Iterable[str]) -> list[str]:
    """``highlight`` as a list of method ids, each naming a row (of ``method_ids``); an id that names none is
    refused: the one check of ``--highlight`` (tables, paper, site)."""
    ours = [highlight] if isinstance(highlight, str) else list(highlight)
    have = set(method_ids)
    missing = [h for h in ours if h not in have]
    if missing:
        raise TexmorphError(
            f"--highlight {', '.join(missing)}: no row of that method id; methods in the table: "
            f"{', '.join(sorted(have))}"
        )
    return ours


def compile_table(
    results: Sequence[Mapping[str, Any]],
    metrics: Sequence[str] | None = None,
    ci: str = "auto",
    highlight: Sequence[str] = (),
    study: Mapping[str, Any] | None = None,
) -> Table:
    """The table of results files (as :func:`~texmorph_leaderboard.table` describes it): the metrics asked
    for (checked: an id no file reports and no installed metric has is refused), a study's User columns
    after them, the rows (warning where rows of a split are not comparable) and their intervals."""
    if not results:
        raise TexmorphError("no results to tabulate")
    results, ids = with_study(results, study, chosen_metric_ids(metrics))
    if metrics is not None or study is not None:
        check_metric_ids(results, ids)
    if ci not in CI_MODES:
        raise TexmorphError(f"unknown ci mode {ci!r}; available: {', '.join(CI_MODES)}")
    rows = table_rows(results, ids)
    columns = metric_columns(results, ids)
    check_comparable(results, ids)
    if ci == "on" or (ci == "auto" and any(r.seeds > 1 for r in rows)):
        rows = _with_intervals(rows, results, columns)
    ours = check_highlight(highlight, (r.method_id for r in rows))
    return build_table(rows, columns, ours)


# ---------------------------------------------------------------------------- intervals (texmorph.stats)


def _with_intervals(rows: list[Row], results: Sequence[Mapping[str, Any]], columns: Sequence[Column]) -> list[Row]:
    """Each row with the 95 % interval of each column's value (:func:`texmorph.stats.bootstrap_ci` over its
    pairs x seeds): columns of a mean only (a minimum's bootstrap says nothing useful), not reference
    figures, and only where the interval's mean is the row's value (a file whose ``aggregate`` is its own)."""
    from texmorph.stats import bootstrap_ci, cells, macro_mean

    docs = {_identity(r): r for r in results}
    out = []
    for row in rows:
        doc = docs.get((row.method_id, row.config_key, row.split, row.source, row.date))
        intervals: dict[str, tuple[float, float]] = {}
        for c in columns:
            v = row.values.get(c.id)
            if doc is None or v is None or c.higher_is_better is None or aggregation_of(doc, c.id) != "mean":
                continue
            cl = cells(doc, c.id)
            mean = macro_mean(cl)
            if mean is None or not math.isclose(mean, v, rel_tol=1e-9, abs_tol=1e-12):
                continue
            got = bootstrap_ci(cl)
            if got is not None:
                intervals[c.id] = got
        out.append(replace(row, ci=intervals))
    return out


def _identity(res: Mapping[str, Any]) -> tuple[str, str, str, str, str]:
    """What ties a row to its results document (as :func:`~.rows.result_row` computes it)."""
    return (
        str(res["method"]["id"]),
        config_key(res),
        str(res["split"]["id"]),
        str(res.get("_path", "")),
        str(res.get("date", "")),
    )


# ---------------------------------------------------------------------------- order and best cells


def _sort_key_column(columns: Sequence[Column]) -> Column | None:
    """The single sort column when the DEFAULT_SORT pair is not shown: the first paper metric shown, else
    the first column."""
    for mid in PAPER_METRICS:
        for c in columns:
            if c.id == mid:
                return c
    return columns[0] if columns else None


def sort_columns(columns: Sequence[Column]) -> list[Column]:
    """The columns the default order reads: DEFAULT_SORT when all of it is shown, else one column."""
    by_id = {c.id: c for c in columns}
    if all(m in by_id and by_id[m].higher_is_better is not None for m in DEFAULT_SORT):
        return [by_id[m] for m in DEFAULT_SORT]
    c = _sort_key_column(columns)
    return [c] if c is not None else []


def _shown(v: float, fmt: str) -> float:
    """The value as the table displays it, so that displayed ties are all bold."""
    try:
        return float(format(v, fmt))
    except (ValueError, TypeError):
        return v


def _ranks(rows: Sequence[Row], c: Column) -> dict[int, int]:
    """Competition ranks (1 = best, ties share the rank, compared as displayed) of the rows' values of
    ``c`` within each split; a row without a value gets the split's row count plus one."""
    out: dict[int, int] = {}
    for split in {r.split for r in rows}:
        members = [i for i, r in enumerate(rows) if r.split == split]
        vals = {i: _shown(rows[i].values[c.id], c.fmt) for i in members if rows[i].values.get(c.id) is not None}
        for i in members:
            if i not in vals:
                out[i] = len(members) + 1
                continue
            better = sum(1 for j, v in vals.items() if (v > vals[i] if c.higher_is_better else v < vals[i]))
            out[i] = better + 1
    return out


def sort_rows(rows: list[Row], columns: Sequence[Column]) -> list[Row]:
    """Within a split: rows with a value of the sort column(s) first, and among them the unflagged
    ones (no ‡ § ¶: their scores are comparable) before the flagged, then by the DEFAULT_SORT weakest
    link (the worse rank, then the mean rank), else by the one sort column, best first."""
    cols = sort_columns(columns)
    single = [_sort_key_column(columns)] if len(cols) > 1 else cols
    ranks = [_ranks(rows, c) for c in cols] if len(cols) > 1 else []
    # a split where no row has both DEFAULT_SORT values is ordered by the one sort column
    paired = {r.split for r in rows if len(cols) > 1 and all(r.values.get(c.id) is not None for c in cols)}
    rows_i = list(enumerate(rows))

    def key(item: tuple[int, Row]) -> tuple:
        i, r = item
        flagged = r.not_comparable
        if not cols:
            return (r.split, (0, flagged, 0.0), r.name.lower(), r.method_id)
        if r.split in paired:
            missing = any(r.values.get(c.id) is None for c in cols)
            rk = [rank[i] for rank in ranks]
            return (r.split, (int(missing), flagged, max(rk), sum(rk) / len(rk)), r.name.lower(), r.method_id)
        c = single[0]
        v = r.values.get(c.id)
        score = (1, flagged, 0.0) if v is None else (0, flagged, -v if c.higher_is_better else v)
        return (r.split, score, r.name.lower(), r.method_id)

    return [r for _, r in sorted(rows_i, key=key)]


def best_cells(rows: Sequence[Row], columns: Sequence[Column]) -> set[tuple[int, str]]:
    """(row index, metric id) of the best cells: per column, within the same split."""
    out: set[tuple[int, str]] = set()
    for c in columns:
        if c.higher_is_better is None:
            continue
        best: dict[str, float] = {}
        for r in rows:
            v = r.values.get(c.id)
            if v is None:
                continue
            s = _shown(v, c.fmt)
            if r.split not in best or (s > best[r.split] if c.higher_is_better else s < best[r.split]):
                best[r.split] = s
        for i, r in enumerate(rows):
            v = r.values.get(c.id)
            if v is not None and _shown(v, c.fmt) == best[r.split]:
                out.add((i, c.id))
    return out
