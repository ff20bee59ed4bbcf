"""`texmorph site RUNS... --out DIR`: a static leaderboard site (docs/leaderboard.md, "Site").

Pages, all plain files that open from the file system or any static host (no server, no
network): ``index.html`` (every split's table), ``split-<split>.html`` (the table, the
tables per group and category, the pairs), ``method-<id>-<config>.html`` (the method card
and its per-pair values), ``pair-<split>-<pair>.html`` (for every method: the orbit-and-morph
animation (animated WebP, and MP4 when imageio-ffmpeg is installed), the filmstrip of its
frames over t per camera, its values; and the curves over t of every metric that declares
them, all methods on one plot: SSIM against the ideal line, Delta-E per step, ghosting per
t). Tables sort by clicking a column (``site.js``), or by opening a page with
``#sort=<metric>[:asc|:desc]``.

Runs are read like ``texmorph leaderboard`` reads them (several folders, results files, and
submission bundles, which are checked, extracted under ``DIR/_submissions/<content hash>/`` and
re-scored from their frames; a bundle that fails is refused, with its reason on the index).
Pictures come from each run's sheets when present, else are made from its predictions; curves
need the split's ground truth in the data folder (a page says so when it is missing).

The site writes only below ``DIR``, through :func:`~texmorph_leaderboard.runs.inside` (every name it writes is checked,
links are never followed out), and deletes only below ``DIR/_submissions/``, a folder it
marks as its own (``.texmorph-site``) when it creates it.

Its tables are the table model's (:mod:`texmorph_leaderboard.tables.model`: the same rows, order and best
cells as ``texmorph leaderboard``); :mod:`.tables` turns it into what the templates read, :mod:`.pages`
writes the pages, :mod:`.assets` the pictures, 3D views and curves.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

from texmorph.errors import TexmorphError

from ..results import load_splits
from ..runs import MARKER, SUBMISSIONS, ProgressFn, collect_runs, inside, load_split_or_none, locate_run
from ..tables.columns import DEFAULT_METRICS, USER_PREFIX, metric_columns
from ..tables.model import check_highlight
from ..tables.rows import Row, table_rows, with_study
from .pages import Site, method_page, metrics_page, split_pages
from .tables import Run, page_id

__all__ = ["build_site", "SUBMISSIONS", "MARKER"]

_HERE = Path(__file__).resolve().parent.parent


def _check_options(out: Path, title: str, viewer_mb: float) -> None:
    if out.is_symlink():
        raise TexmorphError(f"--out {out} is a link; give the folder itself")
    if not isinstance(title, str) or not title.strip() or len(title) > 200:
        raise TexmorphError(f"--title must be text of 1 to 200 characters, got {title!r}")
    if not (0.1 <= float(viewer_mb) <= 64):
        raise TexmorphError(f"--viewer-mb must be between 0.1 and 64, got {viewer_mb}")


def _runs(rows: Sequence[Row], results: Sequence[Mapping[str, Any]], data_dir: Path | None, given: Any) -> dict:
    """Each row's run: its results, page, predictions and sheets, and its split when the same version is here."""
    by_path = {r["_path"]: r for r in results}
    splits_loaded: dict[str, Any] = {}
    runs: dict[str, Run] = {}
    for r in rows:
        res = by_path[r.source]
        pred, sheets = locate_run(res)
        if r.split not in splits_loaded:
            splits_loaded[r.split] = load_split_or_none(r.split, data_dir, given)
        split = splits_loaded[r.split]
        if split is not None and split.sha256 != r.split_sha256:
            split = None  # another version of the split: its ground truth is not this run's
        runs[r.source] = Run(r, res, page_id(r), pred, sheets, split)
    return runs


def _copy_static(out: Path) -> None:
    """The site's scripts and styles, and the 3D viewer's, into ``out/static``."""
    from texmorph.viewer import STATIC_DIR as viewer_static

    inside(out, "static").mkdir(exist_ok=True)
    for f in ("site.js", "site.css"):
        shutil.copyfile(_HERE / "static" / f, inside(out, f"static/{f}"))
    for f in ("viewer.js", "viewer.css"):
        shutil.copyfile(viewer_static / f, inside(out, f"static/{f}"))


def build_site(
    roots: Sequence[str | Path],
    out: str | Path,
    data_dir: str | Path | None = None,
    metrics: Sequence[str] | None = None,
    splits: Sequence[str | Path] = (),
    progress: ProgressFn | None = None,
    title: str = "Leaderboard",
    highlight: Sequence[str] = (),
    viewer_mb: float = 4.0,
    study: Mapping[str, Any] | None = None,
) -> Path:
    """Write the site for the runs below ``roots`` into ``out``; returns ``out / "index.html"``.

    The ground truth of a split (for the curves, and pictures a run folder lacks) is found in
    ``splits`` (split folders or ids), else in the data folder; a split is never built here.
    ``title`` heads the index; the rows of the method ids in ``highlight`` are marked as ours;
    a pair page embeds a 3D viewer of each method that wrote Gaussians or geometry per t, at most
    ``viewer_mb`` MB of data each (loaded when asked for); ``study`` (from
    :func:`texmorph_leaderboard.study.score_answers`) adds its "User" columns.
    """
    import jinja2

    from texmorph import __version__

    out = Path(out)
    _check_options(out, title, viewer_mb)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda msg: None)
    given = load_splits(list(splits), data_dir)
    results, refused = collect_runs([str(r) for r in roots], out, given, data_dir, progress)
    results, ids = with_study(results, study, list(metrics) if metrics else DEFAULT_METRICS)
    rows = table_rows(results, ids)
    ours = check_highlight(highlight, (r.method_id for r in rows))
    columns = metric_columns(results, ids)
    runs = _runs(rows, results, Path(data_dir) if data_dir else None, given)

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(_HERE / "templates")), autoescape=jinja2.select_autoescape(["html"])
    )
    _copy_static(out)
    generated = time.strftime("%Y-%m-%d %H:%M %Z")
    split_ids = sorted({r.split for r in rows})
    nav = [{"id": s, "page": f"split-{s}.html"} for s in split_ids]
    common = {"splits": nav, "version": __version__, "generated": generated, "site_title": title}

    def write(name: str, template: str, **kw: Any) -> None:
        inside(out, name).write_text(env.get_template(template).render(**common, **kw), encoding="utf-8")

    site = Site(
        out, write, columns, [c for c in columns if not c.id.startswith(USER_PREFIX)], runs, ours, viewer_mb, say
    )
    index_splits = [split_pages(site, s, [r for r in rows if r.split == s]) for s in split_ids]
    by_page: dict[str, list[Run]] = {}
    for run in runs.values():
        by_page.setdefault(run.page, []).append(run)
    for page, mruns in by_page.items():
        method_page(site, page, mruns)
    metrics_page(site)
    # the index's `splits` are the navigation entries with their tables
    inside(out, "index.html").write_text(
        env.get_template("index.html").render(
            splits=index_splits,
            version=__version__,
            generated=generated,
            title=title,
            site_title=title,
            refused=refused,
            index=True,
        ),
        encoding="utf-8",
    )
    say(f"site: {out / 'index.html'}")
    return out / "index.html"
