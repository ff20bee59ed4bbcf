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
from .rows import COPY_MARK, FLAG_MARK, INTERMEDIATE_MARK, MESH_INPUTS, MESH_MARK, TRACK_MARKS, flags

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
    config, on the leaderboard's metrics among those scored (all of them when none is)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the rows are one method's configs: nothing to warn about
        return table(results, "markdown", [m for m in DEFAULT_METRICS if m in set(metric_ids)] or None)
