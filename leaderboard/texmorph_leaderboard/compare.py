"""``texmorph leaderboard RUNS... --compare A B``: is A better than B, and how sure is that.

For each metric, the paired difference A - B over the pairs (and seeds) both rows scored, its 95 %
bootstrap interval and a paired permutation p-value (:func:`texmorph.stats.compare`), as a table and
as one sentence per metric ("A beats B on EI by 2.1 (95 % CI 1.0 to 3.2; paired permutation
p = 0.031; 2 pairs × 3 seeds)"). Rows are named as in the tables: a method id when the results hold
one config of it on the split, else ``ID@HASH`` (the start of the row's config hash, which an
ambiguous name's error lists), or the row's name as the table shows it.
"""

from __future__ import annotations

import csv
import io
import warnings
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from texmorph.errors import TexmorphError

from .results import LeaderboardWarning
from .tables.columns import (
    DEFAULT_METRICS,
    Column,
    aggregation_of,
    chosen_metric_ids,
    format_value,
    is_reference,
    metric_columns,
)
from .tables.rows import Row, label_configs, result_row
from .tables.text import md_escape

__all__ = ["comparison", "COMPARE_FORMATS", "SIGNIFICANCE"]

COMPARE_FORMATS = ("markdown", "csv")
#: The p-value below which a sentence says that one row beats the other.
SIGNIFICANCE = 0.05


@dataclass(frozen=True)
class _Pick:
    row: Row
    doc: Mapping[str, Any]

    @property
    def handle(self) -> str:
        return f"{self.row.method_id}@{self.row.config_key[:8]}"


def _rows(results: Sequence[Mapping[str, Any]], ids: Sequence[str]) -> list[_Pick]:
    """One row per (method, config, split) as the tables have them (the newest of reruns), labelled, each
    with its own document (results given in Python need not have a ``_path`` to tell them apart)."""
    kept: dict[tuple[str, str, str], _Pick] = {}
    for res in results:
        r = result_row(res, ids)
        key = (r.method_id, r.config_key, r.split)
        if key not in kept or r.date > kept[key].row.date:
            kept[key] = _Pick(r, res)
    picks = list(kept.values())
    labelled = label_configs([p.row for p in picks])
    return [_Pick(r, p.doc) for r, p in zip(labelled, picks)]


def _select(picks: Sequence[_Pick], name: str, split: str) -> _Pick | None:
    """The row ``name`` names on ``split`` (None: not on this split); ambiguous names are an error."""
    on = [p for p in picks if p.row.split == split]
    if "@" in name:
        mid, _, prefix = name.partition("@")
        found = [p for p in on if p.row.method_id == mid and p.row.config_key.startswith(prefix)]
    else:
        found = [p for p in on if p.row.name == name] or [p for p in on if p.row.method_id == name]
    if len(found) > 1:
        raise TexmorphError(
            f"{name!r} names {len(found)} rows on split {split!r}; name one as METHOD@CONFIG: "
            + "; ".join(f"{p.handle} ({p.row.name})" for p in found)
        )
    return found[0] if found else None


def _both(picks: Sequence[_Pick], a: str, b: str) -> list[tuple[str, _Pick, _Pick]]:
    """(split, row A, row B) on every split that has both; an error naming every row when none has."""
    splits = sorted({p.row.split for p in picks})
    found = [(sp, _select(picks, a, sp), _select(picks, b, sp)) for sp in splits]
    both = [(sp, pa, pb) for sp, pa, pb in found if pa is not None and pb is not None]
    if not both:
        have = sorted({f"{p.handle} ({p.row.name}, {p.row.split})" for p in picks})
        raise TexmorphError(f"no split has both {a!r} and {b!r}; rows: " + "; ".join(have))
    return both


def _compared(pa: _Pick, pb: _Pick, columns: Sequence[Column]) -> list[tuple[Column, Any]]:
    """Each column's paired comparison of two rows (:func:`texmorph.stats.compare`): columns of a mean with a
    direction only (reference figures and minima are not compared), where the rows share a pair."""
    from texmorph.stats import cells, compare

    out = []
    for c in columns:
        if c.higher_is_better is None or is_reference(c.id) or aggregation_of(pa.doc, c.id) != "mean":
            continue
        got = compare(cells(pa.doc, c.id), cells(pb.doc, c.id), c.id)
        if got is not None:
            out.append((c, got))
    return out


_CSV_HEADER = (
    "split",
    "a",
    "b",
    "metric",
    "higher_is_better",
    "a_mean",
    "b_mean",
    "diff",
    "ci_low",
    "ci_high",
    "p",
    "pairs",
    "seeds",
    "matched_on",
)


def _csv(found: Sequence[tuple[str, _Pick, _Pick, list[tuple[Column, Any]]]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_CSV_HEADER)
    for split, pa, pb, got_all in found:
        for c, got in got_all:
            w.writerow(
                [split, pa.handle, pb.handle, c.id, c.higher_is_better]
                + [repr(x) for x in (got.a, got.b, got.diff, got.ci[0], got.ci[1], got.p)]
                + [got.pairs, got.seeds, got.matched_on]
            )
    return buf.getvalue()


def _matched(pa: _Pick, pb: _Pick, first: Any) -> str:
    """What the comparison of two rows is over, in words."""
    if first.matched_on == "pairs x seeds":
        return f"{first.pairs} pairs × {first.seeds} seeds matched"
    if pa.row.seeds == pb.row.seeds == 1:
        return f"{first.pairs} pairs matched (one run of each)"
    return (
        f"{first.pairs} pairs matched (each side's seeds averaged per pair first: A has {pa.row.seeds} "
        f"seed(s), B {pb.row.seeds})"
    )


def _markdown_split(split: str, pa: _Pick, pb: _Pick, got_all: list[tuple[Column, Any]]) -> list[str]:
    """One split's comparison: who A and B are, the table, one sentence per metric."""
    lines, sentences = [], []
    for c, got in got_all:
        better = _better(c, got.diff, got.p)
        lines.append(
            f"| {md_escape(c.label)} {'↑' if c.higher_is_better else '↓'} | {_v(got.a, c)} | "
            f"{_v(got.b, c)} | {_v(got.diff, c, signed=True)} | [{_v(got.ci[0], c, signed=True)}, "
            f"{_v(got.ci[1], c, signed=True)}] | {got.p:.3g} | {better or '—'} |"
        )
        sentences.append(_sentence(c, got, "A", "B", better))
    return [
        f"A = {md_escape(pa.row.name)} (`{pa.handle}`), B = {md_escape(pb.row.name)} (`{pb.handle}`), "
        f"split {md_escape(split)}: {_matched(pa, pb, got_all[0][1])}",
        "",
        "| Metric | A | B | A − B | 95 % CI of A − B | p | better |",
        "|:---|---:|---:|---:|:---:|---:|:---:|",
        *lines,
        "",
        *[f"- {t}" for t in sentences],
        "",
    ]


def comparison(
    results: Sequence[Mapping[str, Any]], a: str, b: str, fmt: str = "markdown", metrics: Sequence[str] | None = None
) -> str:
    """The comparison of rows ``a`` and ``b`` (module docstring) on every split that has both, as
    ``fmt`` (one of :data:`COMPARE_FORMATS`); ``metrics`` as for :func:`~texmorph_leaderboard.table`
    (default :data:`~texmorph_leaderboard.DEFAULT_METRICS`; reference figures and minima are left out)."""
    if fmt not in COMPARE_FORMATS:
        raise TexmorphError(f"--compare writes {' or '.join(COMPARE_FORMATS)}, not {fmt!r}")
    if not results:
        raise TexmorphError("no results to compare")
    ids = chosen_metric_ids(metrics if metrics is not None else DEFAULT_METRICS)
    both = _both(_rows(results, ids), a, b)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LeaderboardWarning)  # the table of the same results says them
        columns = metric_columns(results, ids)
    found = [(split, pa, pb, got) for split, pa, pb in both if (got := _compared(pa, pb, columns))]
    if not found:
        raise TexmorphError(f"{a!r} and {b!r} share no pair with a value of any of the metrics {list(ids)}")
    if fmt == "csv":
        return _csv(found)
    out_md = [line for split, pa, pb, got in found for line in _markdown_split(split, pa, pb, got)]
    out_md += [
        f"A − B: the mean over pairs of the paired differences (each pair's mean over its seeds, matched by "
        f"seed when both rows ran the same seeds). 95 % CI: percentile bootstrap over pairs, then seeds "
        f"(10 000 resamples). p: two-sided paired permutation test (signs of the matched differences "
        f"flipped; exact up to 16 cells). better: the side the direction favours where p < {SIGNIFICANCE:g}. "
        "Minima and figures of the pair are not compared."
    ]
    return "\n".join(out_md).rstrip("\n") + "\n"


def _better(c: Column, diff: float, p: float) -> str:
    if p >= SIGNIFICANCE or diff == 0:
        return ""
    return "A" if (diff > 0) == bool(c.higher_is_better) else "B"


def _v(x: float, c: Column, signed: bool = False) -> str:
    fmt = c.fmt.lstrip("+- ")
    return format_value(x, ("+" if signed else "") + fmt, "∞").replace("-", "−")


def _sentence(c: Column, got: Any, a: str, b: str, better: str) -> str:
    size = _v(abs(got.diff), c)
    ci = f"95 % CI of {a} − {b}: {_v(got.ci[0], c, signed=True)} to {_v(got.ci[1], c, signed=True)}"
    cells_ = f"{got.pairs} pairs × {got.seeds} seeds" if got.matched_on == "pairs x seeds" else f"{got.pairs} pairs"
    tail = f"({ci}; paired permutation p = {got.p:.3g}; {cells_})"
    if better:
        win, lose = (a, b) if better == "A" else (b, a)
        return f"{win} beats {lose} on {c.label} by {size} {tail}."
    return f"{a} and {b} do not differ measurably on {c.label}: {a} − {b} = {_v(got.diff, c, signed=True)} {tail}."
