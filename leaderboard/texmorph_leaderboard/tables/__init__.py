"""Paper-style tables (Markdown, LaTeX, CSV) from loaded results files.

One model, several renderers: :func:`~.model.compile_table` turns results into a
:class:`~.model.Table` (rows in their order, columns, each cell once: its value, whether it is the
best of its column, the pairs it is over, its interval), and :mod:`.markdown`, :mod:`.latex` and
:mod:`.csv` write that table; the site (:mod:`texmorph_leaderboard.site`) reads the same model.

- :mod:`.columns`: which metrics, and how each column is titled and formatted (the registry's, never
  a results file's);
- :mod:`.rows`: one row per (method, config, split), its marks, and a user study's scores joined in;
- :mod:`.model`: the order of the rows, the best cells, the intervals, the ``--highlight`` check;
- :mod:`.notes`: the notes under a table; :mod:`.text`: escaping for each format.
"""

from __future__ import annotations

import warnings
from typing import Any, Mapping, Sequence

from texmorph.errors import TexmorphError
from texmorph.report import COVERAGE_MIN, ENDPOINT_MARGIN_MIN_DB, ENDPOINT_PSNR_MIN_DB

from .columns import DEFAULT_METRICS, PAPER_METRICS, USER_CRITERIA, USER_PREFIX
from .csv import render_csv
from .latex import render_latex
from .markdown import render_markdown
from .model import CI_MODES, DEFAULT_SORT, Table, compile_table
from .rows import (
    COPY_MARK,
    FLAG_MARK,
    INTERMEDIATE_MARK,
    MESH_INPUTS,
    MESH_MARK,
    TRACK_MARKS,
    config_label,
    flags,
)

__all__ = [
    "table",
    "render",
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
    "MESH_MARK",
    "COPY_MARK",
    "MESH_INPUTS",
    "flags",
    "USER_PREFIX",
    "USER_CRITERIA",
    "sweep_table",
    "gradient_share_table",
]

#: The formats a table is written in, and their renderers.
_RENDERERS = {"csv": render_csv, "latex": render_latex, "markdown": render_markdown}
FORMATS = tuple(_RENDERERS)


def render(t: Table, fmt: str) -> str:
    """A table model as ``fmt`` (one of :data:`FORMATS`)."""
    if fmt not in _RENDERERS:
        raise TexmorphError(f"unknown table format {fmt!r}; available: {', '.join(FORMATS)}")
    return _RENDERERS[fmt](t)


def table(
    results: Sequence[Mapping[str, Any]],
    fmt: str = "markdown",
    metrics: Sequence[str] | None = None,
    ci: str = "auto",
    highlight: Sequence[str] = (),
    study: Mapping[str, Any] | None = None,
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
    ``\\usepackage[table]{xcolor}``; an id that names no row is refused, in every format).
    ``ci``: "on" shows each value with its 95 % interval over pairs x seeds and a Pairs x seeds column
    (:mod:`texmorph.stats`; the CSV gets ``<id> ci_low`` / ``<id> ci_high`` columns), "off" never,
    "auto" (default) when some row has several seeds (``texmorph eval --seeds``). ``study``: user-study
    scores (:func:`texmorph_leaderboard.study.load_study_results`) added as "User" columns.

        >>> print(table(collect("runs/"), "markdown"))  # doctest: +SKIP
        | Method | Track | Split | MSE-SSIM ↓ | ΔE ↓ | EI ↓ | ...
    """
    if fmt not in FORMATS:
        raise TexmorphError(f"unknown table format {fmt!r}; available: {', '.join(FORMATS)}")
    return render(compile_table(results, metrics, ci=ci, highlight=highlight, study=study), fmt)


def sweep_table(results: Sequence[Mapping[str, Any]], metric_ids: Sequence[str]) -> str:
    """``texmorph eval --sweep``'s table (entry point ``texmorph.tables: sweep``): one Markdown row per
    config, on the leaderboard's metrics among those scored (all of them when none is), then, when the
    method reports them, each loss term's share of the training gradient per config
    (:func:`gradient_share_table`)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the rows are one method's configs: nothing to warn about
        out = table(results, "markdown", [m for m in DEFAULT_METRICS if m in set(metric_ids)] or None)
    shares = gradient_share_table(results)
    return out + "\n\n" + shares if shares else out


def gradient_share_table(results: Sequence[Mapping[str, Any]]) -> str:
    """Each loss term's share of the training gradient, one Markdown row per results document (a sweep's
    configs, labelled by the config values that differ): the mean over its runs (pairs, and for a
    multi-seed document the pairs of every seed, ``per_seed[seed].method_reports``) of
    ``method_reports[pair].grad_norm_ratio[term]`` (``|grad(lambda_k L_k)| / |grad L|``, what
    SemMorph3D's training measures; docs/semmorph3d.md), with the number of runs it is over. "—" where a
    config did not compute the term (its weight is 0). Empty when no document reports ratios.

    >>> zero = {"a": {"grad_norm_ratio": {"align": 1.0}}}  # labels as the table's rows: lambda_geo=0.0
    >>> fifty = {"a": {"grad_norm_ratio": {"align": 1.0, "geo": 0.25}},
    ...          "b": {"grad_norm_ratio": {"align": 0.5, "geo": 0.75}}}
    >>> docs = [{"method": {"config": {"lambda_geo": 0.0}}, "method_reports": zero},
    ...         {"method": {"config": {"lambda_geo": 50.0}}, "method_reports": fifty}]
    >>> print("\\n".join(gradient_share_table(docs).splitlines()[:4]))
    | config | runs | align | geo |
    |:---|---:|---:|---:|
    | lambda_geo=0.0 | 1 | 1.0000 | — |
    | lambda_geo=50.0 | 2 | 0.7500 | 0.5000 |

    A multi-seed document (``texmorph eval --seeds``) keeps each seed's reports; its row is over all of them:

    >>> seeds = {"method": {"config": {"lambda_geo": 50.0}},
    ...          "per_seed": {"0": {"method_reports": fifty}, "1": {"method_reports": zero}}}
    >>> print(gradient_share_table([docs[0], seeds]).splitlines()[3])
    | lambda_geo=50.0 | 3 | 0.8333 | 0.5000 |
    """
    rows = []
    for doc in results:
        ratios = [
            r["grad_norm_ratio"]
            for reports in _method_reports(doc)
            for r in reports.values()
            if isinstance(r, Mapping) and isinstance(r.get("grad_norm_ratio"), Mapping)
        ]
        if ratios:
            cfg = (doc.get("method") or {}).get("config") or {}
            rows.append((cfg if isinstance(cfg, Mapping) else {}, ratios))
    if not rows:
        return ""
    configs = [cfg for cfg, _ in rows]
    terms = sorted({t for _, ratios in rows for r in ratios for t in r})
    lines = [
        "| config | runs | " + " | ".join(terms) + " |",
        "|:---|---:|" + "---:|" * len(terms),
    ]
    for cfg, ratios in rows:
        label = config_label(cfg, configs)
        cells = []
        for t in terms:
            vals = [
                float(r[t]) for r in ratios if isinstance(r.get(t), (int, float)) and not isinstance(r.get(t), bool)
            ]
            cells.append(f"{sum(vals) / len(vals):.4f}" if vals else "—")
        lines.append(f"| {label} | {len(ratios)} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        "Each loss term's share of the training gradient, |∇(λ_k L_k)| / |∇L| over both networks' "
        "parameters, measured at 11 steps of each training and averaged over them and over the pairs "
        "(`method_reports[pair].grad_norm_ratio`); runs: the trainings averaged (pairs x seeds); shares need "
        "not sum to 1. —: the term was not computed (weight 0)."
    )
    return "\n".join(lines)


def _method_reports(doc: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """A results document's method reports (``{pair: report}``): its own, or each seed's for a multi-seed one."""
    own = doc.get("method_reports")
    if isinstance(own, Mapping):
        return [own]
    per_seed = doc.get("per_seed")
    if not isinstance(per_seed, Mapping):
        return []
    return [
        run["method_reports"]
        for run in per_seed.values()
        if isinstance(run, Mapping) and isinstance(run.get("method_reports"), Mapping)
    ]
