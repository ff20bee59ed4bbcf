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

from .results import RESULTS_FORMAT, RESULTS_FORMAT_VERSION, LeaderboardWarning, collect
from .tables import DEFAULT_METRICS, ENDPOINT_PSNR_MIN_DB, FLAG_MARK, FORMATS, PAPER_METRICS, TRACK_MARKS, flags, table

__all__ = ["collect", "table", "main_table", "render_leaderboard", "LeaderboardWarning", "FORMATS",
           "PAPER_METRICS", "DEFAULT_METRICS", "ENDPOINT_PSNR_MIN_DB", "TRACK_MARKS", "FLAG_MARK",
           "RESULTS_FORMAT", "RESULTS_FORMAT_VERSION"]


def render_leaderboard(root: str | Path, fmt: str = "markdown", metrics: Sequence[str] | None = None) -> str:
    """The leaderboard of every ``results.json`` below ``root``, as ``fmt`` (one of :data:`FORMATS`).

    Raises :class:`~texmorph.errors.TexmorphError` for an unknown format (naming the
    available ones), a missing directory, an unreadable results file, or when no results
    are found.

        >>> print(render_leaderboard("runs/", "markdown"))  # doctest: +SKIP
        | Method | Track | Split | MSE-SSIM ↓ | ΔE ↓ | EI ↓ | ...
    """
    if fmt not in FORMATS:
        raise TexmorphError(f"unknown leaderboard format {fmt!r}; available: {', '.join(FORMATS)}")
    results = collect(root)
    if not results:
        raise TexmorphError(f"no texmorph results found under {str(root)!r} "
                            f"(looked for results.json files with format {RESULTS_FORMAT!r})")
    return table(results, fmt, metrics)


def main_table(root: str | Path, fmt: str = "markdown") -> str:
    """:func:`collect` + :func:`table` with the default columns (what the CLI prints)."""
    return render_leaderboard(root, fmt)
