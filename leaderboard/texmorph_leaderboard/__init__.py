"""texmorph leaderboard: paper-style tables from a folder of ``results.json`` files.

Used by ``texmorph leaderboard DIR --format markdown|latex|csv`` (through
:func:`render_leaderboard`), or directly:

    >>> from texmorph_leaderboard import collect, table
    >>> print(table(collect("runs/"), "latex"))  # doctest: +SKIP
    \\begin{tabular}{lclrrrrrrrr}
    ...

Imports only ``texmorph``, the standard library and numpy; the metric plugins need not
be installed (titles fall back to built-in ones or to metric ids). The marks are
documented in docs/leaderboard.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from texmorph.errors import TexmorphError

from .results import RESULTS_FORMAT, RESULTS_FORMAT_VERSION, LeaderboardWarning, collect, collect_many
from .tables import DEFAULT_METRICS, ENDPOINT_PSNR_MIN_DB, FLAG_MARK, FORMATS, PAPER_METRICS, TRACK_MARKS, flags, table

__all__ = ["collect", "collect_many", "table", "render_leaderboard", "LeaderboardWarning", "FORMATS",
           "PAPER_METRICS", "DEFAULT_METRICS", "ENDPOINT_PSNR_MIN_DB", "TRACK_MARKS", "FLAG_MARK",
           "RESULTS_FORMAT", "RESULTS_FORMAT_VERSION"]


def render_leaderboard(root: str | Path | Sequence[str | Path], fmt: str = "markdown",
                       metrics: Sequence[str] | None = None) -> str:
    """The leaderboard of every ``results.json`` below ``root`` (a folder or a results file,
    or a list of them), as ``fmt`` (one of :data:`FORMATS`).

    Raises :class:`~texmorph.errors.TexmorphError` for an unknown format (naming the
    available ones), a missing directory, an unreadable results file, or when no results
    are found.

        >>> print(render_leaderboard("runs/", "markdown"))  # doctest: +SKIP
        | Method | Track | Split | MSE-SSIM ↓ | ΔE ↓ | EI ↓ | ...
    """
    if fmt not in FORMATS:
        raise TexmorphError(f"unknown leaderboard format {fmt!r}; available: {', '.join(FORMATS)}")
    roots = [root] if isinstance(root, (str, Path)) else list(root)
    results = collect_many(roots)
    if not results:
        raise TexmorphError(f"no texmorph results found under {', '.join(repr(str(r)) for r in roots)} "
                            f"(looked for results.json files with format {RESULTS_FORMAT!r})")
    return table(results, fmt, metrics)
