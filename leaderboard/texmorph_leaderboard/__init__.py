"""texmorph leaderboard: paper-style tables from a folder of ``results.json`` files.

Used by ``texmorph leaderboard DIR --format markdown|latex|csv`` (through
:func:`render_leaderboard`), or directly:

    >>> from texmorph_leaderboard import collect, table
    >>> print(table(collect("runs/"), "latex"))  # doctest: +SKIP
    \\begin{tabular}{lclrrrrrrrr}
    ...

Imports only ``texmorph``, the standard library and numpy; the metric plugins need not
be installed for results files (titles fall back to metric ids), but a submission bundle is
re-scored from its frames, which needs them and the split (docs/leaderboard.md,
"Submissions"). The marks are documented in docs/leaderboard.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from texmorph.errors import TexmorphError

from .results import (
    RESULTS_FORMAT,
    RESULTS_FORMAT_VERSION,
    LeaderboardWarning,
    RefusedSubmission,
    collect,
    collect_many,
    collect_with_bundles,
    load_splits,
    read_bundle,
)
from .compare import comparison
from .tables import DEFAULT_METRICS, ENDPOINT_PSNR_MIN_DB, FLAG_MARK, FORMATS, PAPER_METRICS, TRACK_MARKS, flags, table

__all__ = [
    "collect",
    "collect_many",
    "collect_with_bundles",
    "read_bundle",
    "table",
    "render_leaderboard",
    "render_comparison",
    "comparison",
    "LeaderboardWarning",
    "RefusedSubmission",
    "FORMATS",
    "PAPER_METRICS",
    "DEFAULT_METRICS",
    "ENDPOINT_PSNR_MIN_DB",
    "TRACK_MARKS",
    "FLAG_MARK",
    "RESULTS_FORMAT",
    "RESULTS_FORMAT_VERSION",
    "flags",
]


def render_leaderboard(
    root: str | Path | Sequence[str | Path],
    fmt: str = "markdown",
    metrics: Sequence[str] | None = None,
    splits: Sequence[str | Path] = (),
    data_dir: str | Path | None = None,
    ci: str = "auto",
    highlight: Sequence[str] = (),
    study: Mapping[str, Any] | None = None,
) -> str:
    """The leaderboard of every results file below ``root`` (a folder, a results file or a
    submission bundle, or a list of them), as ``fmt`` (one of :data:`FORMATS`).

    A bundle is checked and re-scored from its frames (:func:`read_bundle`; its split from
    ``splits``, folders or ids, else the data folder); a bundle that fails is left out with a
    :class:`LeaderboardWarning` saying why. Raises :class:`~texmorph.errors.TexmorphError` for
    an unknown format (naming the available ones), a missing directory, an unreadable results
    file, or when no results are found (naming every refused bundle). ``highlight``: method ids
    whose rows are marked as ours; ``study``: user-study scores (:func:`texmorph_leaderboard.study.
    score_answers`) added as "User" columns.

        >>> print(render_leaderboard("runs/", "markdown"))  # doctest: +SKIP
        | Method | Track | Split | MSE-SSIM ↓ | ΔE ↓ | EI ↓ | ...

    ``ci``: confidence intervals, as :func:`~texmorph_leaderboard.table` takes it.
    """
    return table(_collected(root, fmt, splits, data_dir), fmt, metrics, ci=ci, highlight=highlight, study=study)


def render_comparison(
    root: str | Path | Sequence[str | Path],
    a: str,
    b: str,
    fmt: str = "markdown",
    metrics: Sequence[str] | None = None,
    splits: Sequence[str | Path] = (),
    data_dir: str | Path | None = None,
) -> str:
    """The paired comparison of rows ``a`` and ``b`` of the results below ``root`` (found as
    :func:`render_leaderboard` finds them): :func:`~texmorph_leaderboard.comparison`.

        >>> print(render_comparison("runs/", "crossfade", "cut"))  # doctest: +SKIP
        A = Cross-fade (`crossfade@44136fa3`), B = Cut (`cut@44136fa3`), split mini: 3 pairs matched ...
    """
    return comparison(_collected(root, "markdown", splits, data_dir), a, b, fmt, metrics)


def _collected(
    root: str | Path | Sequence[str | Path], fmt: str, splits: Sequence[str | Path], data_dir: str | Path | None
) -> list:
    """The results below ``root`` (folders, results files, bundles re-scored), or an error naming why none."""
    import tempfile

    from texmorph.bundle import is_bundle

    if fmt not in FORMATS:
        raise TexmorphError(f"unknown leaderboard format {fmt!r}; available: {', '.join(FORMATS)}")
    roots = [root] if isinstance(root, (str, Path)) else list(root)
    with tempfile.TemporaryDirectory(prefix="texmorph-leaderboard-") as work:
        given = load_splits(list(splits), data_dir) if any(is_bundle(r) for r in roots) else {}
        results, refused = collect_with_bundles(roots, Path(work), splits=given, data_dir=data_dir)
        if not results:
            raise TexmorphError(
                f"no texmorph results found under {', '.join(repr(str(r)) for r in roots)} "
                f"(looked for results.json and *.results.json files with format {RESULTS_FORMAT!r})"
                + "".join(f"\n  {why}" for why in refused)
            )
        return results
