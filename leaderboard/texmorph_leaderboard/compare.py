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
from .tables import (
    DEFAULT_METRICS,
    aggregation_of,
    Column,
    metric_columns,
    format_value,
    label_configs,
    md_escape,
    chosen_metric_ids,
    registered_metrics,
    Row,
    result_row,
)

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
    """One row per (method, config, split) as the tables have them (the newest of reruns), labelled."""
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


def comparison(
    results: Sequence[Mapping[str, Any]], a: str, b: str, fmt: str = "markdown", metrics: Sequence[str] | None = None
) -> str:
    """The comparison of rows ``a`` and ``b`` (module docstring) on every split that has both, as
    ``fmt`` (one of :data:`COMPARE_FORMATS`); ``metrics`` as for :func:`~texmorph_leaderboard.table`
    (default :data:`~texmorph_leaderboard.DEFAULT_METRICS`; reference figures and minima are left out)."""
    from texmorph.stats import compare, cells

    if fmt not in COMPARE_FORMATS:
        raise TexmorphError(f"--compare writes {' or '.join(COMPARE_FORMATS)}, not {fmt!r}")
    if not results:
        raise TexmorphError("no results to compare")
    ids = chosen_metric_ids(metrics if metrics is not None else DEFAULT_METRICS)
    picks = _rows(results, ids)
    splits = sorted({p.row.split for p in picks})
    found = [(sp, _select(picks, a, sp), _select(picks, b, sp)) for sp in splits]
    both = [(sp, pa, pb) for sp, pa, pb in found if pa is not None and pb is not None]
    if not both:
        have = sorted({f"{p.handle} ({p.row.name}, {p.row.split})" for p in picks})
        raise TexmorphError(f"no split has both {a!r} and {b!r}; rows: " + "; ".join(have))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LeaderboardWarning)  # the table of the same results says them
        columns = metric_columns(results, ids)
    registered = registered_metrics()
    out_md: list[str] = []
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [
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
        ]
    )
    for split, pa, pb in both:
        lines, sentences, first = [], [], None
        for c in columns:
            if c.higher_is_better is None or getattr(registered.get(c.id), "reference", False):
                continue
            if aggregation_of(pa.doc, c.id) != "mean":
                continue
            got = compare(cells(pa.doc, c.id), cells(pb.doc, c.id), c.id)
            if got is None:
                continue
            first = first or got
            w.writerow(
                [
                    split,
                    pa.handle,
                    pb.handle,
                    c.id,
                    c.higher_is_better,
                    repr(got.a),
                    repr(got.b),
                    repr(got.diff),
                    repr(got.ci[0]),
                    repr(got.ci[1]),
                    repr(got.p),
                    got.pairs,
                    got.seeds,
                    got.matched_on,
                ]
            )
            better = _better(c, got.diff, got.p)
            lines.append(
                f"| {md_escape(c.label)} {'↑' if c.higher_is_better else '↓'} | {_v(got.a, c)} | "
                f"{_v(got.b, c)} | {_v(got.diff, c, signed=True)} | [{_v(got.ci[0], c, signed=True)}, "
                f"{_v(got.ci[1], c, signed=True)}] | {got.p:.3g} | {better or '—'} |"
            )
            sentences.append(_sentence(c, got, "A", "B", better))
        if first is None:
            continue
        if first.matched_on == "pairs x seeds":
            n = f"{first.pairs} pairs × {first.seeds} seeds matched"
        elif pa.row.seeds == pb.row.seeds == 1:
            n = f"{first.pairs} pairs matched (one run of each)"
        else:
            n = (
                f"{first.pairs} pairs matched (each side's seeds averaged per pair first: A has {pa.row.seeds} "
                f"seed(s), B {pb.row.seeds})"
            )
        out_md += [
            f"A = {md_escape(pa.row.name)} (`{pa.handle}`), B = {md_escape(pb.row.name)} (`{pb.handle}`), "
            f"split {md_escape(split)}: {n}",
            "",
            "| Metric | A | B | A − B | 95 % CI of A − B | p | better |",
            "|:---|---:|---:|---:|:---:|---:|:---:|",
            *lines,
            "",
            *[f"- {t}" for t in sentences],
            "",
        ]
    if not out_md:
        raise TexmorphError(f"{a!r} and {b!r} share no pair with a value of any of the metrics {list(ids)}")
    if fmt == "csv":
        return buf.getvalue()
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
