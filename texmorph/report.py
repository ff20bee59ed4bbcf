"""A plain-text table of one results file (what `eval` and `score` print)."""

from __future__ import annotations

import math
from typing import Any, Mapping

from .metric import MetricSpec

__all__ = [
    "results_table",
    "ordered_metrics",
    "PAPER_METRICS",
    "DEFAULT_COLUMNS",
    "validity_notes",
    "validity_flags",
    "ground_truth_copies",
    "ground_truth_copy_note",
    "ENDPOINT_PSNR_MIN_DB",
    "ENDPOINT_MARGIN_MIN_DB",
    "COVERAGE_MIN",
    "GROUND_TRUTH_COPY_DB",
]

#: The paper's three headline metrics (its Table 2), in the paper's order.
PAPER_METRICS = ("mse_ssim", "delta_e", "ei")
#: What the terminal table shows (every metric is in results.json); the leaderboard's default columns are
#: these too (texmorph_leaderboard.tables.DEFAULT_METRICS says how they differ).
DEFAULT_COLUMNS = (
    "mse_ssim",
    "mse_ssim_paper",
    "ssim_ab",
    "delta_e",
    "ei",
    "delta_e_max",
    "ei_silhouette",
    "ghosting",
    "tsed",
    "coverage",
    "endpoint_psnr",
    "chamfer_t0",
    "chamfer_t1",
    "arap_energy",
    "tear_rate",
    "seconds",
    "peak_memory_mb",
)

# Validity bars (docs/metrics.md, "Validity"); tables flag rows that miss one.
#: Endpoint PSNR (mean of t = 0 and t = 1, mean over cameras and pairs) below this.
ENDPOINT_PSNR_MIN_DB = 20.0
#: Endpoint margin (the worse end, the worst camera and pair) below this: an end frame
#: nearer to the other object than to its own (a frozen, swapped or static sequence).
ENDPOINT_MARGIN_MIN_DB = 0.5
#: coverage_min (the worst intermediate frame, camera and pair) below this: an empty frame,
#: or one covering less than half or more than twice the area the endpoints interpolate to.
COVERAGE_MIN = 0.5
#: A multiview (3D) result whose endpoint PSNR at some pair reaches this has end frames that
#: agree with the held-out evaluation images more closely than 8-bit rounding alone allows
#: (58.9 dB): copies of the ground truth (100 dB, the cap, when bit-exact), which no method can
#: render from the input views it is given.
GROUND_TRUTH_COPY_DB = 60.0


def _num(v: Any) -> float | None:
    """A reported number (±inf kept: an infinite PSNR is a value), None for NaN or non-numbers."""
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isnan(v) else None


def validity_flags(aggregate: Mapping[str, Any]) -> dict[str, bool | None]:
    """``{"endpoint": ..., "intermediate": ...}``: whether the aggregate misses the endpoint
    bars (PSNR, margin) or the coverage bar; None where it reports neither figure."""
    psnr, margin, cov = (_num(aggregate.get(k)) for k in ("endpoint_psnr", "endpoint_margin", "coverage_min"))
    endpoint = (
        None
        if psnr is None and margin is None
        else bool(
            (psnr is not None and psnr < ENDPOINT_PSNR_MIN_DB)
            or (margin is not None and margin < ENDPOINT_MARGIN_MIN_DB)
        )
    )
    return {"endpoint": endpoint, "intermediate": None if cov is None else cov < COVERAGE_MIN}


def validity_notes(aggregate: Mapping[str, Any]) -> list[str]:
    """Why a set of aggregate values misses a validity bar, in words (empty: it passes).

    >>> validity_notes({"coverage_min": 0.0, "endpoint_psnr": 30.0})
    ['intermediate frames: the worst covers 0.00 of the expected area (bar 0.5)']
    """
    out = []
    psnr, margin, cov = (_num(aggregate.get(k)) for k in ("endpoint_psnr", "endpoint_margin", "coverage_min"))
    if psnr is not None and psnr < ENDPOINT_PSNR_MIN_DB:
        out.append(f"endpoints: PSNR {psnr:.1f} dB (bar {ENDPOINT_PSNR_MIN_DB:g} dB)")
    if margin is not None and margin < ENDPOINT_MARGIN_MIN_DB:
        out.append(
            f"endpoints: an end frame is only {margin:+.1f} dB nearer to its own object than to the other "
            f"(bar {ENDPOINT_MARGIN_MIN_DB:g} dB)"
        )
    if cov is not None and cov < COVERAGE_MIN:
        out.append(f"intermediate frames: the worst covers {cov:.2f} of the expected area (bar {COVERAGE_MIN:g})")
    return out


def ground_truth_copies(doc: Mapping[str, Any]) -> list[str]:
    """The pairs of a multiview results document whose endpoint PSNR reaches
    :data:`GROUND_TRUTH_COPY_DB` (its end frames are the held-out evaluation images).

    >>> ground_truth_copies({"track": "multiview", "per_pair": {"a-b": {"endpoint_psnr": 100.0}}})
    ['a-b']
    """
    if doc.get("track") != "multiview" or not isinstance(doc.get("per_pair"), Mapping):
        return []
    return [
        str(pid)
        for pid, v in doc["per_pair"].items()
        if isinstance(v, Mapping) and (p := _num(v.get("endpoint_psnr"))) is not None and p >= GROUND_TRUTH_COPY_DB
    ]


def ground_truth_copy_note(doc: Mapping[str, Any]) -> str | None:
    """The flag of :func:`ground_truth_copies` in words, or None."""
    pairs = ground_truth_copies(doc)
    if not pairs:
        return None
    return (
        f"ground truth: on the multiview track, the end frames of {len(pairs)} pair(s) ({', '.join(pairs[:5])}"
        f"{' ...' if len(pairs) > 5 else ''}) reproduce the held-out evaluation images (endpoint PSNR >= "
        f"{GROUND_TRUTH_COPY_DB:g} dB), which no method can render from its input views"
    )


def ordered_metrics(specs: list[MetricSpec]) -> list[MetricSpec]:
    """The paper's three first (in the paper's order), then the rest in registry order."""
    return sorted(
        specs, key=lambda s: (0 if s.paper else 1, PAPER_METRICS.index(s.id) if s.id in PAPER_METRICS else 99)
    )


def _fmt(v: Any, fmt: str) -> str:
    if not isinstance(v, (int, float)) or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, fmt)


def results_table(
    doc: Mapping[str, Any], specs: list[MetricSpec], columns: tuple[str, ...] | None = DEFAULT_COLUMNS
) -> str:
    """Rows: each pair, then the macro mean; columns: metrics with direction arrows.

    ``columns`` picks metrics (default :data:`DEFAULT_COLUMNS`, those that some pair reports; None for all of
    ``specs``). A multi-seed document (``texmorph eval --seeds``) shows each pair's mean over its seeds, and
    its 95 % intervals in a last row.
    """
    specs = [s for s in ordered_metrics(specs) if s.id in doc.get("metrics", {})]
    if columns is not None:
        reported = {m for v in doc.get("per_pair", {}).values() if isinstance(v, Mapping) for m in v}
        shown = [s for s in specs if s.id in columns and s.id in reported]  # a column no pair reports says nothing
        specs = sorted(shown, key=lambda s: columns.index(s.id)) or specs  # in the order of ``columns``
    arrows = {True: " ↑", False: " ↓", None: ""}
    head = ["pair"] + [f"{s.title}{f' ({s.unit})' if s.unit else ''}{arrows[s.higher_is_better]}" for s in specs]
    rows: list[tuple[bool, list[str]]] = []  # (a note row: failed / skipped, cells)
    for pid, vals in doc.get("per_pair", {}).items():
        if "error" in vals:
            rows.append((True, [pid, "FAILED: " + str(vals["error"])[:80]]))
        elif "skipped" in vals:
            rows.append((True, [pid, "SKIPPED: " + str(vals["skipped"])[:80]]))
        else:
            rows.append((False, [pid] + [_fmt(vals.get(s.id), s.fmt) for s in specs]))
    agg = doc.get("aggregate", {})
    scored = sum(1 for v in doc.get("per_pair", {}).values() if "error" not in v and "skipped" not in v)
    seeds = doc.get("seeds") if isinstance(doc.get("seeds"), list) and doc.get("per_seed") else None
    over = f"{scored} pairs" + (f" x {len(seeds)} seeds" if seeds else "")
    rows.append((False, [f"mean ({over})"] + [_fmt(agg.get(s.id), s.fmt) for s in specs]))
    intervals = (doc.get("ci") or {}).get("intervals") if isinstance(doc.get("ci"), Mapping) else None
    if isinstance(intervals, Mapping) and intervals:
        level = (doc.get("ci") or {}).get("level", 0.95)
        rows.append(
            (
                False,
                [f"{100 * float(level):g} % CI"]
                + [
                    f"[{_fmt(intervals[s.id][0], s.fmt)}, {_fmt(intervals[s.id][1], s.fmt)}]"
                    if isinstance(intervals.get(s.id), list) and len(intervals[s.id]) == 2
                    else "-"
                    for s in specs
                ],
            )
        )
    widths = [
        max([len(head[i])] + [len(cells[i]) for note, cells in rows if i == 0 or not note]) for i in range(len(head))
    ]
    method = doc.get("method", {})
    title = (
        f"{method.get('name') or method.get('id')} [{doc.get('track')}] on "
        f"{doc.get('split', {}).get('id')} (sha256 {doc.get('split', {}).get('sha256', '')[:12]})"
        + (f", seeds {', '.join(map(str, seeds))}: each pair's mean over its seeds" if seeds else "")
    )
    lines = [title, "  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(head, widths)))]
    lines.append("  ".join("-" * w for w in widths))
    for n, (note, cells) in enumerate(rows):
        if note:
            lines.append(cells[0].ljust(widths[0]) + "  " + cells[1])
        else:
            if n == len(rows) - 1 - (1 if isinstance(intervals, Mapping) and intervals else 0):
                lines.append("  ".join("-" * w for w in widths))
            lines.append("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(cells, widths))))
    for flagged in validity_notes(agg) + [n for n in [ground_truth_copy_note(doc)] if n]:
        lines.append(f"flagged: {flagged}; the other scores are not comparable")
    return "\n".join(lines)
