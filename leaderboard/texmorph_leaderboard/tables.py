"""Paper-style tables (Markdown, LaTeX, CSV) from loaded results files.

The numbers come from the results files: values from ``aggregate``, failures from
``per_pair[pair]["error"]``. How they are shown never does: column titles, LaTeX titles,
units and number formats come from the installed metric registry, and a metric that is not
registered is titled by its (escaped) id with the default format, so that a results file
cannot put markup into a table or blow it up. Directions come from the registry too, and
from ``metrics[id]["higher_is_better"]`` of the files only for metrics not registered here
(the table must render results whose metric plugin is not installed).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import re
import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Iterable, Mapping, Sequence

from texmorph.errors import TexmorphError
from texmorph.report import (
    COVERAGE_MIN,
    ENDPOINT_MARGIN_MIN_DB,
    ENDPOINT_PSNR_MIN_DB,
    GROUND_TRUTH_COPY_DB,
    ground_truth_copies,
    ground_truth_copy_note,
    validity_flags,
    validity_notes,
)
from texmorph.stats import seeds_of

from .results import LeaderboardWarning

__all__ = [
    "table",
    "FORMATS",
    "CI_MODES",
    "PAPER_METRICS",
    "DEFAULT_METRICS",
    "DEFAULT_SORT",
    "ENDPOINT_PSNR_MIN_DB",
    "ENDPOINT_MARGIN_MIN_DB",
    "COVERAGE_MIN",
    "TRACK_MARKS",
    "FLAG_MARK",
    "INTERMEDIATE_MARK",
    "COPY_MARK",
    "flags",
    "USER_PREFIX",
    "USER_CRITERIA",
    "sweep_table",
]

FORMATS = ("csv", "latex", "markdown")
#: The paper's three headline metrics (Table 2), in the paper's order.
PAPER_METRICS = ("mse_ssim", "delta_e", "ei")
#: Default columns: the paper's three (the paper's scale beside them with s_AB, the pair's SSIM(GA, GB) that
#: sets its floor), the metrics that keep them honest, the geometry a 3D method exports (CD at each end, its
#: distortion and tears over t), then cost.
DEFAULT_METRICS = PAPER_METRICS + (
    "mse_ssim_paper",
    "ssim_ab",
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
)
#: The default order of the rows within a split (docs/leaderboard.md, "Order"): the rows with a validity
#: mark (‡ § ¶) after the others, then the weakest link of these two columns, i.e. the worse of a row's two
#: ranks, then the mean of the two. No single column is safe: every one is won by a submission of the
#: degenerate corpus that carries no mark (MSE-SSIM and ΔE max by the cross-fade, ghosting, ΔE and EI by
#: the cut, MSE-SSIM (paper) by a per-view warp), but each of those is worst or nearly worst on ghosting (the
#: blends) or on ΔE max (the cut, a repeated or shuffled frame).
DEFAULT_SORT = ("ghosting", "delta_e_max")
# The validity bars (ENDPOINT_PSNR_MIN_DB, ENDPOINT_MARGIN_MIN_DB, COVERAGE_MIN) are
# texmorph.report's: one definition, shared with the table `eval` prints.
#: How the Track column shows each track.
TRACK_MARKS = {"image-pair": "2D", "multiview": "3D"}
FLAG_MARK = "‡"  # endpoints not reproduced
INTERMEDIATE_MARK = "§"  # intermediate frames empty or out of proportion
MESH_MARK = "†"  # the method was given ground truth of A's and B's shape (meshes or depth), not only images
COPY_MARK = "¶"  # a multiview row whose end frames are the held-out evaluation images
#: Columns a user study adds (texmorph_leaderboard.study.join_user_scores): "user_<criterion>", the
#: Bradley-Terry score of the row's method; not metrics, so their presentation is fixed here.
USER_PREFIX = "user_"
USER_CRITERIA = {"structure": "structure", "texture": "texture", "edges": "edges", "overall": "overall"}
#: Longest method name a table shows (a results file's name is free text).
MAX_NAME_CHARS = 120
#: inputs that make a row "not from images alone" (texmorph.method.INPUTS)
MESH_INPUTS = ("source_mesh", "target_mesh", "source_depth", "target_depth")  # texmorph.method.GROUND_TRUTH_INPUTS

_ARROWS = {True: "↑", False: "↓", None: ""}
_LATEX_ARROWS = {True: r"$\uparrow$", False: r"$\downarrow$", None: ""}
_CSV_FIXED = (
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


@dataclass(frozen=True)
class Column:
    id: str
    label: str  # Markdown title
    latex: str  # LaTeX title (already LaTeX)
    fmt: str
    higher_is_better: bool | None  # None: unknown or contradictory; no arrow, no bold
    unit: str = ""  # the registered unit, also in label and latex (the site sets it on a line of its own)


@dataclass(frozen=True)
class Row:
    method_id: str
    name: str
    method_version: str
    track: str
    split: str
    split_sha256: str
    pairs_ok: int
    pairs_total: int
    values: Mapping[str, float | None]
    endpoint_psnr: float | None
    date: str
    source: str
    endpoint_margin: float | None = None
    coverage_min: float | None = None
    pairs_skipped: int = 0
    counts: Mapping[str, int] = field(default_factory=dict)  # metric id -> pairs its value is over
    config: Mapping[str, Any] = field(default_factory=dict)
    config_key: str = ""
    inputs: tuple[str, ...] = ()  # what the method declares it used (method.inputs); () when undeclared
    copies: tuple[str, ...] = ()  # pairs whose end frames are the held-out ground truth (multiview only)
    seeds: int = 1  # seeds per pair (texmorph eval --seeds); 1 for a plain run
    ci: Mapping[str, tuple[float, float]] = field(default_factory=dict)  # metric id -> 95 % interval, when asked

    @property
    def uses_meshes(self) -> bool:
        """Whether the method was given (or declares it used) the ground-truth meshes."""
        return any(i in MESH_INPUTS for i in self.inputs)

    @property
    def flagged(self) -> bool | None:
        """Endpoint flag: PSNR below the bar, or an end frame nearer to the other object;
        None when the results report neither figure (texmorph.report.validity_flags)."""
        return self._flags["endpoint"]

    @property
    def intermediate_flagged(self) -> bool | None:
        """Intermediate-frame flag (coverage); None when the results do not report it."""
        return self._flags["intermediate"]

    @property
    def _flags(self) -> dict[str, bool | None]:
        return validity_flags(
            {
                "endpoint_psnr": self.endpoint_psnr,
                "endpoint_margin": self.endpoint_margin,
                "coverage_min": self.coverage_min,
            }
        )

    @property
    def copies_ground_truth(self) -> bool:
        """Whether a multiview row's end frames are the held-out evaluation images (texmorph.report)."""
        return bool(self.copies)

    @property
    def marks(self) -> str:
        return (
            (MESH_MARK if self.uses_meshes else "")
            + (FLAG_MARK if self.flagged else "")
            + (INTERMEDIATE_MARK if self.intermediate_flagged else "")
            + (COPY_MARK if self.copies_ground_truth else "")
        )

    @property
    def partial(self) -> bool:
        return self.pairs_ok < self.pairs_total


def table(
    results: Sequence[Mapping[str, Any]],
    fmt: str = "markdown",
    metrics: Sequence[str] | None = None,
    ci: str = "auto",
    highlight: Sequence[str] = (),
) -> str:
    """Render results (as from :func:`~texmorph_leaderboard.collect`) as a paper-style table.

    One row per (method, config, split), labelled by the config keys that differ when a
    method has several configs; rows grouped by split (alphabetical) and, within a split,
    sorted by :data:`DEFAULT_SORT` (else the first paper metric shown; best first, flagged rows
    after the others, missing last). The best value of
    each column within a split is bold (ties all bold; compared at the displayed
    precision); "—" (LaTeX "--") marks a value the results do not report. ``fmt`` is one of
    :data:`FORMATS`; ``metrics`` picks the metric columns (default :data:`DEFAULT_METRICS`);
    the rows of the method ids in ``highlight`` are marked "(ours)" (LaTeX: shaded, which needs
    ``\\usepackage[table]{xcolor}``).
    ``ci``: "on" shows each value with its 95 % interval over pairs x seeds and a Pairs x seeds column
    (:mod:`texmorph.stats`; the CSV gets ``<id> ci_low`` / ``<id> ci_high`` columns), "off" never,
    "auto" (default) when some row has several seeds (``texmorph eval --seeds``).

        >>> print(table(collect("runs/"), "markdown"))  # doctest: +SKIP
        | Method | Track | Split | MSE-SSIM ↓ | ΔE ↓ | EI ↓ | ...
    """
    if fmt not in FORMATS:
        raise TexmorphError(f"unknown table format {fmt!r}; available: {', '.join(FORMATS)}")
    if not results:
        raise TexmorphError("no results to tabulate")
    ids = chosen_metric_ids(metrics)
    if metrics is not None:
        known = {m for r in results for m in (r.get("metrics") or {})} | {
            m for r in results for m in (r.get("aggregate") or {})
        }
        unknown = [m for m in ids if m not in known and m not in registered_metrics()]
        if unknown:
            raise TexmorphError(
                f"unknown metric(s) {unknown}: no results file reports them and no installed metric "
                f"has that id; reported: {', '.join(sorted(known)) or '(none)'}"
            )
    if ci not in CI_MODES:
        raise TexmorphError(f"unknown ci mode {ci!r}; available: {', '.join(CI_MODES)}")
    rows = dedupe_rows([result_row(r, ids) for r in results])
    columns = metric_columns(results, ids)
    _check_comparable(results, rows, ids)
    if ci == "on" or (ci == "auto" and any(r.seeds > 1 for r in rows)):
        rows = _with_intervals(rows, results, columns)
    rows = sort_rows(rows, columns)
    bold = best_cells(rows, columns)
    if fmt == "csv":
        return _csv(rows, columns)
    ours = _highlighted(rows, highlight)
    if fmt == "latex":
        return _latex(rows, columns, bold, ours)
    return _markdown(rows, columns, bold, ours)


def sweep_table(results: Sequence[Mapping[str, Any]], metric_ids: Sequence[str]) -> str:
    """``texmorph eval --sweep``'s table (entry point ``texmorph.tables: sweep``): one Markdown row per
    config, on the leaderboard's metrics among those scored (all of them when none is)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the rows are one method's configs: nothing to warn about
        return table(results, "markdown", [m for m in DEFAULT_METRICS if m in set(metric_ids)] or None)


def _highlighted(rows: Sequence[Row], highlight: Sequence[str]) -> set[int]:
    """Indices of the rows of the ``highlight`` method ids; an id that names no row is refused."""
    if isinstance(highlight, str):
        highlight = [highlight]
    missing = [h for h in highlight if not any(r.method_id == h for r in rows)]
    if missing:
        raise TexmorphError(
            f"--highlight {', '.join(missing)}: no row of that method id; methods in the table: "
            f"{', '.join(sorted({r.method_id for r in rows}))}"
        )
    return {i for i, r in enumerate(rows) if r.method_id in highlight}


# ---------------------------------------------------------------------------- intervals (texmorph.stats)

#: When tables show confidence intervals (:func:`table`'s ``ci``).
CI_MODES = ("auto", "on", "off")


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
    """What ties a row to its results document (as :func:`result_row` computes it)."""
    method = res["method"]
    config = method.get("config") if isinstance(method.get("config"), Mapping) else {}
    key = hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]
    return (str(method["id"]), key, str(res["split"]["id"]), str(res.get("_path", "")), str(res.get("date", "")))


def aggregation_of(res: Mapping[str, Any], mid: str) -> str:
    """A metric's aggregation: the registered spec's, else what the file records, else "mean"."""
    spec = registered_metrics().get(mid)
    if spec is not None:
        return str(spec.aggregation)
    rec = _record(res, mid)
    return str(rec.get("aggregation", "mean"))


def _half_width(r: Row, mid: str) -> float | None:
    """The larger distance from a row's value to either end of its interval (the ± a cell shows)."""
    iv, v = r.ci.get(mid), r.values.get(mid)
    if iv is None or v is None:
        return None
    return max(v - iv[0], iv[1] - v, 0.0)


def _with_ci(text: str, r: Row, c: Column, pm: str) -> str:
    """A cell's text with ``pm`` (± or LaTeX's) and the half-width of its interval, when it has one."""
    h = _half_width(r, c.id)
    if h is None:
        return text
    infinity = "∞" if pm == "±" else r"$\infty$"
    return f"{text} {pm} {format_value(h, c.fmt.lstrip('+- '), infinity)}"


def _shows_ci(rows: Sequence[Row]) -> bool:
    """Whether the table shows intervals (and the Pairs x seeds column): some row has one."""
    return any(r.ci for r in rows)


def _n_cell(r: Row, times: str) -> str:
    """Pairs x seeds of a row: its scored pairs and its seeds per pair."""
    return f"{r.pairs_ok}{times}{r.seeds}"


# ---------------------------------------------------------------------------- rows & columns


def chosen_metric_ids(metrics: Sequence[str] | None) -> list[str]:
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


def _number(v: Any) -> float | None:
    """A reportable value: a real number that is not NaN (±inf is kept: a perfect PSNR is inf)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    v = float(v)
    return None if math.isnan(v) else v


def result_row(res: Mapping[str, Any], ids: Iterable[str]) -> Row:
    method, split = res["method"], res["split"]
    per_pair = res.get("per_pair") or {}
    entries = [p for p in per_pair.values() if isinstance(p, Mapping)]
    skipped = [p for p in entries if p.get("skipped") and not p.get("error")]
    ok = [p for p in entries if not p.get("error") and not p.get("skipped")]
    aggregate = res.get("aggregate") or {}
    values: dict[str, float | None] = {}
    counts: dict[str, int] = {}
    for mid in ids:
        v = _number(aggregate.get(mid))
        if v is None and mid == "seconds" and "seconds" not in aggregate:
            # Cost is recorded per pair by the runner; the mean over completed pairs.
            secs = [s for s in (_number(p.get("seconds")) for p in ok) if s is not None]
            v = sum(secs) / len(secs) if secs else None
        values[mid] = v
        counts[mid] = sum(1 for p in ok if _number(p.get(mid)) is not None) if v is not None else 0
    config = method.get("config") if isinstance(method.get("config"), Mapping) else {}
    key = hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]
    inputs = method.get("inputs")
    inputs = tuple(str(i) for i in inputs) if isinstance(inputs, (list, tuple)) else ()
    name = str(method.get("name") or method["id"])
    name = name if len(name) <= MAX_NAME_CHARS else name[: MAX_NAME_CHARS - 3] + "..."
    return Row(
        method_id=str(method["id"]),
        name=name,
        seeds=len(seeds_of(res)),
        method_version=str(method.get("version", "")),
        track=str(res.get("track", "")),
        split=str(split["id"]),
        split_sha256=str(split.get("sha256", "")),
        pairs_ok=len(ok),
        pairs_total=len(entries) - len(skipped),
        values=values,
        pairs_skipped=len(skipped),
        counts=counts,
        config=config,
        config_key=key,
        inputs=inputs,
        copies=tuple(ground_truth_copies(res)),
        endpoint_psnr=_number(aggregate.get("endpoint_psnr")),
        date=str(res.get("date", "")),
        source=str(res.get("_path", "")),
        endpoint_margin=_number(aggregate.get("endpoint_margin")),
        coverage_min=_number(aggregate.get("coverage_min")),
    )


def flags(res: Mapping[str, Any]) -> list[str]:
    """Why a results document's row is flagged, in words (empty: not flagged).

    >>> flags({"aggregate": {"coverage_min": 0.0}})
    ['intermediate frames: the worst covers 0.00 of the expected area (bar 0.5)']
    """
    copy = ground_truth_copy_note(res)
    return validity_notes(res.get("aggregate") or {}) + ([copy] if copy else [])


def dedupe_rows(rows: list[Row]) -> list[Row]:
    """One row per (method, config, split). Two configs of one method are two rows, labelled
    by what differs between them; of several results of the *same* config (a rerun) the
    newest (by "date") wins, with a warning naming both files."""
    kept: dict[tuple[str, str, str], Row] = {}
    for r in rows:
        key = (r.method_id, r.config_key, r.split)
        old = kept.get(key)
        if old is None:
            kept[key] = r
            continue
        new, dropped = (r, old) if r.date > old.date else (old, r)
        warnings.warn(
            f"method {r.method_id!r} has several results with the same config on split {r.split!r}; "
            f"keeping the newest ({new.source or new.date!r}), ignoring {dropped.source or dropped.date!r}",
            LeaderboardWarning,
            stacklevel=4,
        )
        kept[key] = new
    return label_configs(list(kept.values()))


def _short(v: Any) -> str:
    if isinstance(v, str) and ("/" in v or len(v) > 24):
        v = v.rstrip("/").rsplit("/", 1)[-1] or v  # a path: its last part
        return v if len(v) <= 24 else v[:21] + "..."
    return json.dumps(v) if not isinstance(v, str) or not v else v


def label_configs(rows: list[Row]) -> list[Row]:
    """Append the config keys that differ between a method's configs to its rows' names."""
    by_method: dict[str, list[Row]] = {}
    for r in rows:
        by_method.setdefault(r.method_id, []).append(r)
    out = []
    for r in rows:
        group = by_method[r.method_id]
        if len({g.config_key for g in group}) < 2:
            out.append(r)
            continue
        keys = sorted({k for g in group for k in g.config})
        diff = [k for k in keys if len({json.dumps(g.config.get(k), sort_keys=True, default=str) for g in group}) > 1]
        label = ", ".join(f"{k}={_short(r.config[k])}" for k in diff if k in r.config) or "default"
        out.append(replace(r, name=f"{r.name} [{label}]"))
    return out


def registered_metrics() -> Mapping[str, Any]:
    try:
        from texmorph.registry import registry

        return registry.metrics.all()
    except Exception as e:  # a broken plugin must not break a table of finished results
        warnings.warn(
            f"metric registry unavailable ({type(e).__name__}: {e}); using metric ids as titles",
            LeaderboardWarning,
            stacklevel=4,
        )
        return {}


def metric_columns(results: Sequence[Mapping[str, Any]], ids: Sequence[str]) -> list[Column]:
    """Each column's title, LaTeX title, format, unit and direction. Presentation comes from the
    registered metric spec, else the escaped id and ``.3f``: never from a results file (a file's
    ``metrics[id]`` records carry labels, but they are input, and input is not markup). The
    direction is the spec's; for a metric not registered here, what the files state (none, or
    contradictory: no arrow, no bold)."""
    specs: Mapping[str, Any] | None = None
    columns = []
    for mid in ids:
        recs = [(r, rec) for r in results if (rec := _record(r, mid))]
        stated = {rec["higher_is_better"] for _, rec in recs if isinstance(rec.get("higher_is_better"), bool)}
        if specs is None:
            specs = registered_metrics()
        spec = specs.get(mid)
        hib: bool | None
        if spec is not None and getattr(spec, "reference", False):
            hib = None  # a figure of the pair (s_AB), not a score: no arrow, no bold
        elif spec is not None:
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
                    stacklevel=3,
                )
        elif len(stated) == 1:
            hib = next(iter(stated))
        else:
            if len(stated) > 1:
                warnings.warn(
                    f"results disagree on the direction of metric {mid!r}; its column gets no arrow and no bold",
                    LeaderboardWarning,
                    stacklevel=3,
                )
            hib = None
        if spec is not None:
            label, latex = spec.label or mid, spec.latex or _latex_escape(spec.label or mid)
            fmt, unit = spec.fmt or ".3f", spec.unit or ""
        elif mid.startswith(USER_PREFIX) and mid[len(USER_PREFIX) :] in USER_CRITERIA:
            crit = USER_CRITERIA[mid[len(USER_PREFIX) :]]
            label, latex, fmt, unit, hib = f"User {crit}", f"User {crit}", ".2f", "", True
        else:
            label, latex, fmt, unit = mid, _latex_escape(mid), ".3f", ""
        if not _SAFE_FMT.fullmatch(fmt):
            fmt = ".3f"
        if unit:
            label, latex = f"{label} ({unit})", f"{latex} ({_latex_escape(unit)})"
        columns.append(Column(mid, label, latex, fmt, hib, unit))
    return columns


#: Number formats a column may have: an optional sign, a precision of at most two digits, fixed,
#: general, exponent or percent (a format is code of a metric plugin, but the site must stay small).
_SAFE_FMT = re.compile(r"[+\- ]?\.\d{1,2}[fgeE%]")


def _record(res: Mapping[str, Any], mid: str) -> Mapping[str, Any]:
    rec = (res.get("metrics") or {}).get(mid)
    return rec if isinstance(rec, Mapping) else {}


def _check_comparable(results: Sequence[Mapping[str, Any]], rows: Sequence[Row], ids: Sequence[str]) -> None:
    """Warn where rows that share a split were not scored on the same data or metric versions."""
    by_split: dict[str, list[Mapping[str, Any]]] = {}
    for res in results:
        by_split.setdefault(str(res["split"]["id"]), []).append(res)
    for split, group in sorted(by_split.items()):
        shas = sorted({str(r["split"].get("sha256", "")) for r in group} - {""})
        if len(shas) > 1:
            warnings.warn(
                f"split {split!r}: results were scored on different split contents "
                f"(sha256 {', '.join(s[:12] for s in shas)}); rows are not comparable",
                LeaderboardWarning,
                stacklevel=3,
            )
        for mid in ids:
            versions = sorted({str(_record(r, mid)["version"]) for r in group if "version" in _record(r, mid)})
            if len(versions) > 1:
                warnings.warn(
                    f"split {split!r}: metric {mid!r} was computed with different versions "
                    f"({', '.join(versions)}); its values are not comparable",
                    LeaderboardWarning,
                    stacklevel=3,
                )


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
        flagged = bool(r.flagged or r.intermediate_flagged or r.copies_ground_truth)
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


def _shown(v: float, fmt: str) -> float:
    """The value as the table displays it, so that displayed ties are all bold."""
    try:
        return float(format(v, fmt))
    except (ValueError, TypeError):
        return v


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


# ---------------------------------------------------------------------------- renderers


def format_value(v: float, fmt: str, infinity: str) -> str:
    if math.isinf(v):
        return infinity if v > 0 else "-" + infinity
    try:
        return format(v, fmt)
    except (ValueError, TypeError):
        return repr(v)


def _legend(rows: Sequence[Row], columns: Sequence[Column], missing: str) -> list[str]:
    """Notes under the table; the flag and pair notes only when some row carries them."""
    lines = [
        f"Bold: best per column within a split (ties all bold); {missing} = not reported.",
        "Track: 2D = image-pair (the method sees only the two endpoint images), 3D = multiview.",
    ]
    if any(c.id == "seconds" for c in columns):
        lines.append("Time: the method's wall seconds per pair, mean over the pairs it completed.")
    if _shows_ci(rows):
        lines.append(
            "±: the 95 % confidence interval of the mean over pairs × seeds (percentile bootstrap, pairs "
            "drawn with replacement, then each drawn pair's seeds; 10 000 resamples), shown as the larger "
            "distance from the mean to either end of it. Pairs × seeds: the scored pairs and the seeds "
            "per pair. Minima (Cov. min, Ends margin) and figures of the pair (s_AB) have no interval."
        )
    if any(c.higher_is_better is None and _registered_reference(c.id) for c in columns):
        lines.append(
            "s_AB: SSIM(GA, GB), how alike the two endpoints look: a figure of the pairs, the same for every "
            "method on them, not a score (no arrow, no bold); it sets the floor of MSE-SSIM (paper)."
        )
    if any(r.uses_meshes for r in rows):
        lines.append(
            f"{MESH_MARK} given the ground-truth meshes of A and B, not only images (declared by the "
            "method's inputs): a different task from the image-only rows."
        )
    if any(r.flagged for r in rows):
        lines.append(
            f"{FLAG_MARK} endpoints not reproduced (PSNR below {ENDPOINT_PSNR_MIN_DB:g} dB, or an end "
            f"frame within {ENDPOINT_MARGIN_MIN_DB:g} dB of the other object): its other scores are not "
            "comparable."
        )
    if any(r.copies_ground_truth for r in rows):
        lines.append(
            f"{COPY_MARK} a multiview row whose end frames reproduce the held-out evaluation images (endpoint "
            f"PSNR of {GROUND_TRUTH_COPY_DB:g} dB or more at some pair): no method renders those from its "
            "input views, so the frames were not made from the inputs alone; its scores are not comparable."
        )
    if any(r.intermediate_flagged for r in rows):
        lines.append(
            f"{INTERMEDIATE_MARK} intermediate frames empty or out of proportion (an intermediate frame "
            f"covers less than {COVERAGE_MIN:g} or more than {1 / COVERAGE_MIN:g} times the area the "
            "endpoints interpolate to): its other scores are not comparable."
        )
    if any(c.id.startswith(USER_PREFIX) and c.id[len(USER_PREFIX) :] in USER_CRITERIA for c in columns):
        lines.append(
            "User: the Bradley-Terry score of the method in a two-alternative user study, per criterion "
            "(the scores of a study's methods sum to 1; texmorph study-score gives their 95% intervals)."
        )
    if any(r.partial for r in rows):
        lines.append("(k/n pairs): the method failed on n - k of the n pairs (errors in its results file).")
    if any(r.pairs_skipped for r in rows):
        lines.append(
            "(s skipped): pairs the method does not take by its track (e.g. image-pair methods on phone "
            "pairs); not failures, not in the means."
        )
    if any(fewer_pairs(r, c.id) for r in rows for c in columns):
        lines.append(
            "[k] after a value: it is over k of the row's pairs only (the other pairs do not provide it, "
            "e.g. no geometry or no part labels)."
        )
    return lines


def _registered_reference(mid: str) -> bool:
    return bool(getattr(registered_metrics().get(mid), "reference", False))


def pairs_note(r: Row) -> str:
    note = f" ({r.pairs_ok}/{r.pairs_total} pairs)" if r.partial else ""
    return note + (f" ({r.pairs_skipped} skipped)" if r.pairs_skipped else "")


def fewer_pairs(r: Row, mid: str) -> int | None:
    """The number of pairs a value is over, when that is fewer than the row's scored pairs."""
    n = r.counts.get(mid, 0)
    return n if 0 < n < r.pairs_ok else None


_MD_SPECIAL = set("\\`*_[]|<>")


def md_escape(s: str) -> str:
    return "".join("\\" + ch if ch in _MD_SPECIAL else ch for ch in s).replace("\n", " ")


def _markdown(
    rows: Sequence[Row], columns: Sequence[Column], bold: set[tuple[int, str]], ours: set[int] = frozenset()
) -> str:
    with_ci = _shows_ci(rows)
    header = (
        ["Method", "Track", "Split"]
        + (["Pairs × seeds"] if with_ci else [])
        + [f"{c.label} {_ARROWS[c.higher_is_better]}".rstrip() for c in columns]
    )
    header = [md_escape(h) for h in header]
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join([":---", ":---:", ":---"] + ([":---:"] if with_ci else []) + ["---:"] * len(columns)) + "|",
    ]
    for i, r in enumerate(rows):
        method = (
            md_escape(r.name) + (" " + r.marks if r.marks else "") + pairs_note(r) + (" (ours)" if i in ours else "")
        )
        cells = [method, TRACK_MARKS.get(r.track, md_escape(r.track)), md_escape(r.split)] + (
            [_n_cell(r, " × ")] if with_ci else []
        )
        for c in columns:
            v = r.values.get(c.id)
            if v is None:
                cells.append("—")
            else:
                s = format_value(v, c.fmt, "∞")
                n = fewer_pairs(r, c.id)
                cells.append(_with_ci(f"**{s}**" if (i, c.id) in bold else s, r, c, "±") + (f" \\[{n}\\]" if n else ""))
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for text in _legend(rows, columns, "—"):  # our own text: nothing to escape
        lines += [text, ""]
    return "\n".join(lines).rstrip("\n") + "\n"


_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "<": r"\textless{}",
    ">": r"\textgreater{}",
    "|": r"\textbar{}",
}


def _latex_escape(s: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in s).replace("\n", " ")


def _latex(
    rows: Sequence[Row], columns: Sequence[Column], bold: set[tuple[int, str]], ours: set[int] = frozenset()
) -> str:
    with_ci = _shows_ci(rows)
    ncol = 3 + len(columns) + (1 if with_ci else 0)
    header = (
        ["Method", "Track", "Split"]
        + ([r"$n \times s$"] if with_ci else [])
        + [f"{c.latex} {_LATEX_ARROWS[c.higher_is_better]}".rstrip() for c in columns]
    )
    flag = r"\textsuperscript{\ddag}"
    iflag = r"\textsuperscript{\S}"
    mflag = r"\textsuperscript{\dag}"
    cflag = r"\textsuperscript{\P}"
    lines = [
        r"\begin{tabular}{lcl" + ("c" if with_ci else "") + "r" * len(columns) + "}",
        r"\toprule",
        " & ".join(header) + r" \\",
        r"\midrule",
    ]
    for i, r in enumerate(rows):
        if i > 0 and r.split != rows[i - 1].split:
            lines.append(r"\midrule")
        method = (
            _latex_escape(r.name)
            + (mflag if r.uses_meshes else "")
            + (flag if r.flagged else "")
            + (iflag if r.intermediate_flagged else "")
            + (cflag if r.copies_ground_truth else "")
            + pairs_note(r)
        )
        cells = [method, TRACK_MARKS.get(r.track, _latex_escape(r.track)), _latex_escape(r.split)] + (
            [_n_cell(r, r" $\times$ ")] if with_ci else []
        )
        for c in columns:
            v = r.values.get(c.id)
            if v is None:
                cells.append("--")
            else:
                s = format_value(v, c.fmt, r"$\infty$")
                n = fewer_pairs(r, c.id)
                cells.append(
                    _with_ci(rf"\textbf{{{s}}}" if (i, c.id) in bold else s, r, c, r"$\pm$") + (f" [{n}]" if n else "")
                )
        lines.append((r"\rowcolor{black!7} " if i in ours else "") + " & ".join(cells) + r" \\")
    lines.append(r"\bottomrule")
    for text in _legend(rows, columns, "--"):
        note = (
            _latex_escape(text)
            .replace("±", r"$\pm$")
            .replace("×", r"$\times$")
            .replace(FLAG_MARK, flag)
            .replace(INTERMEDIATE_MARK, iflag)
            .replace(MESH_MARK, mflag)
            .replace(COPY_MARK, cflag)
        )
        lines.append(rf"\multicolumn{{{ncol}}}{{l}}{{\footnotesize {note}}} \\")
    lines.append(r"\end{tabular}")
    return "\n".join(lines) + "\n"


def _csv_text(v: Any) -> Any:
    """A text cell a spreadsheet will not run: one that starts with = + - @ (or a tab or carriage
    return) gets a leading apostrophe. Numbers are written as they are."""
    if isinstance(v, str) and v[:1] in ("=", "+", "-", "@", "\t", "\r"):
        return "'" + v
    return v


def _csv(rows: Sequence[Row], columns: Sequence[Column]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    with_ci = _shows_ci(rows)
    w.writerow(
        [
            _csv_text(h)
            for h in list(_CSV_FIXED)
            + (["seeds"] if with_ci else [])
            + [f"{c.id} {_ARROWS[c.higher_is_better]}".rstrip() for c in columns]
            + [f"{c.id} pairs" for c in columns]
            + ([f"{c.id} {end}" for c in columns for end in ("ci_low", "ci_high")] if with_ci else [])
        ]
    )
    for r in rows:
        flag = "" if r.flagged is None else ("true" if r.flagged else "false")
        iflag = "" if r.intermediate_flagged is None else ("true" if r.intermediate_flagged else "false")
        fixed = [_csv_text(v) for v in (r.method_id, r.name, r.method_version, r.track, r.split, r.split_sha256)] + [
            r.pairs_ok,
            r.pairs_total,
            r.pairs_skipped,
            flag,
            iflag,
            "true" if r.copies_ground_truth else "false",
            _csv_text(" ".join(r.inputs)),
        ]
        w.writerow(
            fixed
            + ([r.seeds] if with_ci else [])
            + ["" if r.values.get(c.id) is None else repr(r.values[c.id]) for c in columns]
            + [r.counts.get(c.id, 0) for c in columns]
            + ([("" if c.id not in r.ci else repr(r.ci[c.id][j])) for c in columns for j in (0, 1)] if with_ci else [])
        )
    return buf.getvalue()
