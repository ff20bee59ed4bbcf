"""A :class:`~.model.Table` as CSV: every value at full precision (``repr``), the pairs each is over,
its interval when the table shows them, and the flags as ``true`` / ``false`` / empty (not reported)."""

from __future__ import annotations

import csv
import io

from .columns import ARROWS
from .model import Table
from .rows import Row
from .text import csv_text

__all__ = ["render_csv", "FIXED_COLUMNS"]

#: The columns of every CSV table, before the metrics'.
FIXED_COLUMNS = (
    "method",
    "method_name",
    "method_version",
    "track",
    "split",
    "split_sha256",
    "pairs_ok",
    "pairs_total",
    "pairs_skipped",
    "endpoint_flag",
    "intermediate_flag",
    "ground_truth_flag",
    "inputs",
)


def _flag(v: bool | None) -> str:
    return "" if v is None else ("true" if v else "false")


def _fixed(r: Row) -> list:
    texts = [csv_text(v) for v in (r.method_id, r.name, r.method_version, r.track, r.split, r.split_sha256)]
    return texts + [
        r.pairs_ok,
        r.pairs_total,
        r.pairs_skipped,
        _flag(r.flagged),
        _flag(r.intermediate_flagged),
        _flag(r.copies_ground_truth),
        csv_text(" ".join(r.inputs)),
    ]


def render_csv(table: Table) -> str:
    """The table as CSV (no highlight, no bold: a spreadsheet sorts and picks for itself)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    with_ci = table.with_ci
    cols = table.columns
    w.writerow(
        [
            csv_text(h)
            for h in list(FIXED_COLUMNS)
            + (["seeds"] if with_ci else [])
            + [f"{c.id} {ARROWS[c.higher_is_better]}".rstrip() for c in cols]
            + [f"{c.id} pairs" for c in cols]
            + ([f"{c.id} {end}" for c in cols for end in ("ci_low", "ci_high")] if with_ci else [])
        ]
    )
    for _, r, cells in table.lines():
        w.writerow(
            _fixed(r)
            + ([r.seeds] if with_ci else [])
            + ["" if c.value is None else repr(c.value) for c in cells]
            + [c.pairs for c in cells]
            + ([("" if c.ci is None else repr(c.ci[j])) for c in cells for j in (0, 1)] if with_ci else [])
        )
    return buf.getvalue()
