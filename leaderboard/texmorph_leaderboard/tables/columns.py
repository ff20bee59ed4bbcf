"""The columns of a table: which metrics (:data:`DEFAULT_METRICS`), and how each is shown.

Presentation comes from the installed metric registry, never from a results file: column titles,
LaTeX titles, units and number formats are the registered spec's, and a metric that is not
registered is titled by its (escaped) id with the default format, so that a results file cannot
put markup into a table or blow it up. Directions come from the registry too, and from
``metrics[id]["higher_is_better"]`` of the files only for metrics not registered here (a table
must render results whose metric plugin is not installed).
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from texmorph.errors import TexmorphError
from texmorph.report import DEFAULT_COLUMNS, PAPER_METRICS

from ..results import LeaderboardWarning
from .text import latex_escape

__all__ = [
    "Column",
    "PAPER_METRICS",
    "DEFAULT_METRICS",
    "USER_PREFIX",
    "USER_CRITERIA",
    "registered_metrics",
    "is_reference",
    "metric_columns",
    "chosen_metric_ids",
    "check_metric_ids",
    "aggregation_of",
    "format_value",
    "ARROWS",
]

#: What the terminal table shows that the leaderboard does not: peak memory is an upper bound of the
#: process a run had (the interpreter and whatever it loaded before included: docs/metrics.md, "Cost"),
#: comparable only between runs made the same way, and a submission does not report it.
_TERMINAL_ONLY = ("peak_memory_mb",)
#: Default columns: the terminal table's (texmorph.report.DEFAULT_COLUMNS: the paper's three, the paper's
#: scale with s_AB, the pair's SSIM(GA, GB) that sets its floor, the metrics that keep them honest, the
#: geometry a 3D method exports, CD at each end, its distortion and tears over t, then cost), one list, but
#: for two differences on purpose: the paper's three come first here, as in the paper's tables (the terminal
#: keeps MSE-SSIM beside its paper-scale reading), and :data:`_TERMINAL_ONLY` is left out.
DEFAULT_METRICS = PAPER_METRICS + tuple(m for m in DEFAULT_COLUMNS if m not in PAPER_METRICS + _TERMINAL_ONLY)
#: Columns a user study adds (texmorph_leaderboard.study.join_user_scores): "user_<criterion>", the
#: Bradley-Terry score of the row's method; not metrics, so their presentation is fixed here.
USER_PREFIX = "user_"
USER_CRITERIA = {"structure": "structure", "texture": "texture", "edges": "edges", "overall": "overall"}
#: How a column title shows its direction in plain text (Markdown, CSV, the site).
ARROWS = {True: "↑", False: "↓", None: ""}
#: Number formats a column may have: an optional sign, a precision of at most two digits, fixed,
#: general, exponent or percent (a format is code of a metric plugin, but the site must stay small).
_SAFE_FMT = re.compile(r"[+\- ]?\.\d{1,2}[fgeE%]")


@dataclass(frozen=True)
class Column:
    """One metric column: its id, titles, number format and direction."""

    id: str
    label: str  # Markdown title
    latex: str  # LaTeX title (already LaTeX)
    fmt: str
    higher_is_better: bool | None  # None: unknown or contradictory; no arrow, no bold
    unit: str = ""  # the registered unit, also in label and latex (the site sets it on a line of its own)

    @property
    def is_user(self) -> bool:
        """A user study's column (a score of the method, not of its pairs)."""
        return self.id.startswith(USER_PREFIX) and self.id[len(USER_PREFIX) :] in USER_CRITERIA


def registered_metrics() -> Mapping[str, Any]:
    """The installed metric specs by id; none (with a warning) when the registry cannot load."""
    try:
        from texmorph.registry import registry

        return registry.metrics.all()
    except Exception as e:  # a broken plugin (any error of its import) must not break a table of finished results
        warnings.warn(
            f"metric registry unavailable ({type(e).__name__}: {e}); using metric ids as titles",
            LeaderboardWarning,
            stacklevel=4,
        )
        return {}


def is_reference(mid: str) -> bool:
    """Whether a registered metric is a figure of the pair (s_AB), not a score of the method."""
    return bool(getattr(registered_metrics().get(mid), "reference", False))


def chosen_metric_ids(metrics: Sequence[str] | None) -> list[str]:
    """The metric ids asked for (default :data:`DEFAULT_METRICS`), each once, in order."""
    if metrics is None:
        return list(DEFAULT_METRICS)
    if isinstance(metrics, str):
        raise TexmorphError(f"metrics must be a list of metric ids, got the string {metrics!r}")
    ids: list[str] = []
    for m in metrics:
        if not isinstance(m, str) or not m:
            raise TexmorphError(f"metrics must be metric ids (strings), got {m!r}")
        if m not in ids:
            ids.append(m)
    return ids


def check_metric_ids(results: Sequence[Mapping[str, Any]], ids: Sequence[str]) -> None:
    """Refuse metric ids that no results file reports and no installed metric has (a typo, most likely)."""
    known = {m for r in results for m in (r.get("metrics") or {})} | {
        m for r in results for m in (r.get("aggregate") or {})
    }
    unknown = [m for m in ids if m not in known and m not in registered_metrics()]
    if unknown:
        raise TexmorphError(
            f"unknown metric(s) {unknown}: no results file reports them and no installed metric "
            f"has that id; reported: {', '.join(sorted(known)) or '(none)'}"
        )


def record(res: Mapping[str, Any], mid: str) -> Mapping[str, Any]:
    """A results document's record of metric ``mid`` (``metrics[mid]``), or an empty one."""
    rec = (res.get("metrics") or {}).get(mid)
    return rec if isinstance(rec, Mapping) else {}


def aggregation_of(res: Mapping[str, Any], mid: str) -> str:
    """A metric's aggregation: the registered spec's, else what the file records, else "mean"."""
    spec = registered_metrics().get(mid)
    if spec is not None:
        return str(spec.aggregation)
    return str(record(res, mid).get("aggregation", "mean"))


def _direction(results: Sequence[Mapping[str, Any]], mid: str, spec: Any) -> bool | None:
    """A column's direction: the registered spec's (warning where files state the opposite), else what the
    files state when they agree, else None (no arrow, no bold); None for a figure of the pair (s_AB)."""
    recs = [(r, rec) for r in results if (rec := record(r, mid))]
    stated = {rec["higher_is_better"] for _, rec in recs if isinstance(rec.get("higher_is_better"), bool)}
    if spec is not None and getattr(spec, "reference", False):
        return None  # a figure of the pair (s_AB), not a score: no arrow, no bold
    if spec is not None:
        hib = bool(spec.higher_is_better)
        against = [
            str(r.get("_path") or r["method"].get("id"))
            for r, rec in recs
            if isinstance(rec.get("higher_is_better"), bool) and rec["higher_is_better"] != hib
        ]
        if against:
            warnings.warn(
                f"{len(against)} results file(s) state the opposite direction for metric {mid!r} "
                f"({', '.join(against[:3])}); the registered metric's ({'higher' if hib else 'lower'} "
                "is better) is used",
                LeaderboardWarning,
                stacklevel=4,
            )
        return hib
    if len(stated) == 1:
        return next(iter(stated))
    if len(stated) > 1:
        warnings.warn(
            f"results disagree on the direction of metric {mid!r}; its column gets no arrow and no bold",
            LeaderboardWarning,
            stacklevel=4,
        )
    return None


def metric_columns(results: Sequence[Mapping[str, Any]], ids: Sequence[str]) -> list[Column]:
    """Each column's title, LaTeX title, format, unit and direction. Presentation comes from the
    registered metric spec, else the escaped id and ``.3f``: never from a results file (a file's
    ``metrics[id]`` records carry labels, but they are input, and input is not markup). The
    direction is the spec's; for a metric not registered here, what the files state (none, or
    contradictory: no arrow, no bold)."""
    specs: Mapping[str, Any] | None = None
    columns = []
    for mid in ids:
        if specs is None:
            specs = registered_metrics()
        spec = specs.get(mid)
        hib = _direction(results, mid, spec)
        if spec is not None:
            label, latex = spec.label or mid, spec.latex or latex_escape(spec.label or mid)
            fmt, unit = spec.fmt or ".3f", spec.unit or ""
        elif mid.startswith(USER_PREFIX) and mid[len(USER_PREFIX) :] in USER_CRITERIA:
            crit = USER_CRITERIA[mid[len(USER_PREFIX) :]]
            label, latex, fmt, unit, hib = f"User {crit}", f"User {crit}", ".2f", "", True
        else:
            label, latex, fmt, unit = mid, latex_escape(mid), ".3f", ""
        if not _SAFE_FMT.fullmatch(fmt):
            fmt = ".3f"
        if unit:
            label, latex = f"{label} ({unit})", f"{latex} ({latex_escape(unit)})"
        columns.append(Column(mid, label, latex, fmt, hib, unit))
    return columns


def format_value(v: float, fmt: str, infinity: str) -> str:
    """A value in a column's format; ±infinity as ``infinity`` (a perfect PSNR is infinite)."""
    if math.isinf(v):
        return infinity if v > 0 else "-" + infinity
    try:
        return format(v, fmt)
    except (ValueError, TypeError):
        return repr(v)
