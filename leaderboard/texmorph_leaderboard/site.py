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
"""

from __future__ import annotations

import html
import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from texmorph.errors import TexmorphError

from .results import load_splits
from .runs import MARKER, SUBMISSIONS, ProgressFn, collect_runs, inside, load_split_or_none, locate_run
from .tables import (
    DEFAULT_METRICS,
    TRACK_MARKS,
    USER_PREFIX,
    Row,
    best_cells,
    dedupe_rows,
    fewer_pairs,
    flags,
    format_value,
    metric_columns,
    pairs_note,
    result_row,
    sort_rows,
)

__all__ = ["build_site", "SUBMISSIONS", "MARKER"]

_HERE = Path(__file__).resolve().parent


@dataclass
class _Run:
    row: Row
    res: Mapping[str, Any]
    page: str
    pred: Path | None = None  # the predictions folder, when it is there
    sheets: Path | None = None  # a folder with <pair>.png / .webp / .mp4
    split: Any = None  # the loaded split (ground truth), when available


def _page_id(r: Row) -> str:
    return f"method-{r.method_id}-{r.config_key[:8]}.html"


def _arrow(c) -> str:
    return {True: "↑", False: "↓"}.get(c.higher_is_better, "")


def _cells(r: Row, columns, bold: set, index: int) -> list[dict[str, Any]]:
    cells = []
    for c in columns:
        v = r.values.get(c.id)
        if v is None:
            cells.append({"value": "", "text": "—", "best": False})
            continue
        n = fewer_pairs(r, c.id)
        cells.append(
            {
                "value": repr(float(v)),
                "text": format_value(v, c.fmt, "∞") + (f" [{n}]" if n else ""),
                "best": (index, c.id) in bold,
            }
        )
    return cells


def _table(rows: list[Row], columns, runs: Mapping[str, _Run], ours: Sequence[str] = ()) -> dict[str, Any]:
    rows = sort_rows(rows, columns)
    bold = best_cells(rows, columns)
    out = []
    for i, r in enumerate(rows):
        run = runs[r.source]
        notes = flags(run.res)
        out.append(
            {
                "key": f"{r.method_id}-{r.config_key[:8]}",
                "name": r.name,
                "method_page": run.page,
                "track": TRACK_MARKS.get(r.track, r.track),
                "marks": r.marks,
                "flag_notes": "; ".join(notes),
                "pairs_note": pairs_note(r),
                "cells": _cells(r, columns, bold, i),
                "ours": r.method_id in ours,
            }
        )
    return {"columns": [_header(c) for c in columns], "rows": out, "sort": _sort_note(columns)}


def _header(c) -> dict[str, Any]:
    """A column title for the site: the label split from its unit, so that neither wraps."""
    label, unit = c.label, c.unit
    if unit and label.endswith(f" ({unit})"):
        label = label[: -len(unit) - 3]
    # a long title may wrap at its spaces (a short one never), never inside a word ("MSE-SSIM" keeps its
    # hyphen: U+2011)
    label = label.replace("-", "\u2011")
    if len(label) <= 10:
        label = label.replace(" ", "\u00a0")
    return {"id": c.id, "label": label, "unit": unit, "arrow": _arrow(c), "higher": bool(c.higher_is_better)}


def _sort_note(columns) -> str:
    from .tables import sort_columns

    cols = sort_columns(columns)
    if len(cols) > 1:
        return (
            f"Default order: rows marked ‡ § ¶ after the others, then the worse of each row's ranks on "
            f"{' and '.join(c.label for c in cols)} (no single column is safe from a degenerate submission; "
            'docs/leaderboard.md, "Order"). Click a column title to sort by it.'
        )
    if not cols:
        return ""
    c = cols[0]
    return (
        f"Rows are ordered by {c.label} ({'higher' if c.higher_is_better else 'lower'} is better), rows marked "
        "‡ § ¶ after the others; click a column title to sort by it."
    )


def _series_specs() -> list[Any]:
    try:
        from texmorph.registry import registry

        return [s for s in registry.metrics.all().values() if getattr(s, "series", "")]
    except Exception:
        return []


def _curves(runs: list[_Run], pair_id: str) -> dict[str, dict[str, Any]]:
    """{series name: {"xlabel", "ylabel", "ideal": (x, y) | None, "lines": {method name: (x, y)}}}."""
    import numpy as np

    from texmorph.scoring import load_view

    specs = _series_specs()
    fns = {}
    for s in specs:  # one function per family
        fns.setdefault(s.series, s)
    curves: dict[str, dict[str, Any]] = {}
    for run in runs:
        if run.pred is None or run.split is None or not (run.pred / pair_id).is_dir():
            continue
        pair = run.split.pair(pair_id)
        acc: dict[str, list] = {}
        meta: dict[str, dict] = {}
        bg = (
            json.loads((run.pred / "predictions.json").read_text()).get("background")
            if (run.pred / "predictions.json").is_file()
            else None
        )
        for cid in pair.cameras:
            view = load_view(run.pred, run.split, pair, cid, tuple(bg) if bg else None)
            for spec in fns.values():
                if not view.provides(spec.needs):
                    continue
                for name, ser in spec.load_series()(view).items():
                    acc.setdefault(name, []).append(
                        (
                            np.asarray(ser["x"]),
                            np.asarray(ser["y"]),
                            np.asarray(ser["ideal"]) if "ideal" in ser else None,
                        )
                    )
                    meta[name] = ser
            view.clear()
        for name, items in acc.items():
            x = items[0][0]
            y = np.mean([it[1] for it in items], axis=0)
            entry = curves.setdefault(
                name,
                {
                    "xlabel": meta[name].get("xlabel", "t"),
                    "ylabel": meta[name].get("ylabel", name),
                    "ideal": None,
                    "lines": {},
                },
            )
            if items[0][2] is not None and entry["ideal"] is None:
                entry["ideal"] = (x, np.mean([it[2] for it in items], axis=0))
            label = (
                run.row.name
                if sum(r.row.name == run.row.name for r in runs) == 1
                else f"{run.row.name} [{run.row.method_id}]"
            )
            entry["lines"][label] = (x, y)
    return curves


def _plot(curve: Mapping[str, Any], path: Path) -> None:
    """One curve plot as SVG: no title (the page's caption is the title), the legend under the axes
    so that it never covers a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(curve["lines"]) + (curve["ideal"] is not None)
    rows = -(-n // 2)
    height = 2.9 + 0.22 * rows
    fig, ax = plt.subplots(figsize=(4.6, height), dpi=100)
    if curve["ideal"] is not None:
        ax.plot(*curve["ideal"], color="black", linestyle="--", linewidth=1.2, label="ideal (mse_ssim)")
    for name, (x, y) in curve["lines"].items():
        ax.plot(x, y, marker="o", markersize=3, linewidth=1.4, label=name)
    ax.set_xlabel(curve["xlabel"])
    ax.set_ylabel(curve["ylabel"])
    ax.grid(alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=7.5, frameon=False)
    fig.tight_layout(rect=(0, (0.17 * rows + 0.06) / height, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="svg", metadata={"Date": None})
    plt.close(fig)


def _seconds_text(v: float, columns) -> str:
    """Seconds as every page of the site shows them: the Time column's format, then " s"."""
    fmt = next((c.fmt for c in columns if c.id == "seconds"), ".3g")
    return f"{format_value(v, fmt, '∞')} s"


def _metrics_page(columns) -> list[dict[str, str]]:
    """What each column of the tables is, from the installed registry (never from a results file)."""
    try:
        from texmorph.registry import registry

        specs = registry.metrics.all()
    except Exception:
        specs = {}
    out = []
    for c in columns:
        spec = specs.get(c.id)
        out.append(
            {
                "id": c.id,
                "label": c.label,
                "arrow": _arrow(c),
                "direction": {True: "higher is better", False: "lower is better"}.get(c.higher_is_better, "—"),
                "description": getattr(spec, "description", "")
                or (
                    "the method's Bradley-Terry score in a user study, on this criterion (texmorph study-score; "
                    "docs/study.md)"
                    if c.id.startswith(USER_PREFIX)
                    else "not registered here: titled by its id"
                ),
                "version": getattr(spec, "version", "") or "—",
            }
        )
    return out


def _group_sizes(split: Any) -> dict[str, dict[str, int]]:
    """{aggregate_by field: {group name: pairs}} of a loaded split (texmorph.scoring.aggregate_by_group's keys)."""
    if split is None:
        return {}
    out: dict[str, dict[str, int]] = {"kind": {}, "group": {}, "category": {}}
    for p in split.pairs:
        for fld, name in (("kind", p.kind), ("group", p.group), ("category", f"{p.category[0]}->{p.category[1]}")):
            out[fld][name or "-"] = out[fld].get(name or "-", 0) + 1
    return out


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
    if out.is_symlink():
        raise TexmorphError(f"--out {out} is a link; give the folder itself")
    if not isinstance(title, str) or not title.strip() or len(title) > 200:
        raise TexmorphError(f"--title must be text of 1 to 200 characters, got {title!r}")
    if not (0.1 <= float(viewer_mb) <= 64):
        raise TexmorphError(f"--viewer-mb must be between 0.1 and 64, got {viewer_mb}")
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda msg: None)
    given = load_splits(list(splits), data_dir)
    results, refused = collect_runs([str(r) for r in roots], out, given, data_dir, progress)
    ids = list(metrics) if metrics else list(DEFAULT_METRICS)
    if study is not None:
        from .study import join_user_scores

        results, user_ids = join_user_scores(results, study)
        ids += [u for u in user_ids if u not in ids]
    rows = dedupe_rows([result_row(r, ids) for r in results])
    ours = [highlight] if isinstance(highlight, str) else list(highlight)
    missing = [h for h in ours if not any(r.method_id == h for r in rows)]
    if missing:
        raise TexmorphError(
            f"--highlight {', '.join(missing)}: no row of that method id; methods: "
            f"{', '.join(sorted({r.method_id for r in rows}))}"
        )
    by_path = {r["_path"]: r for r in results}
    columns = metric_columns(results, ids)
    pair_columns = [c for c in columns if not c.id.startswith(USER_PREFIX)]  # a study scores methods, not pairs
    splits_loaded: dict[str, Any] = {}
    runs: dict[str, _Run] = {}
    for r in rows:
        res = by_path[r.source]
        pred, sheets = locate_run(res)
        if r.split not in splits_loaded:
            splits_loaded[r.split] = load_split_or_none(r.split, Path(data_dir) if data_dir else None, given)
        split = splits_loaded[r.split]
        if split is not None and split.sha256 != r.split_sha256:
            split = None  # another version of the split: its ground truth is not this run's
        runs[r.source] = _Run(r, res, _page_id(r), pred, sheets, split)

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(_HERE / "templates")), autoescape=jinja2.select_autoescape(["html"])
    )
    inside(out, "static").mkdir(exist_ok=True)
    for f in ("site.js", "site.css"):
        shutil.copyfile(_HERE / "static" / f, inside(out, f"static/{f}"))
    from texmorph.viewer import STATIC_DIR as viewer_static

    for f in ("viewer.js", "viewer.css"):
        shutil.copyfile(viewer_static / f, inside(out, f"static/{f}"))
    generated = time.strftime("%Y-%m-%d %H:%M %Z")
    split_ids = sorted({r.split for r in rows})
    nav = [{"id": s, "page": f"split-{s}.html"} for s in split_ids]
    common = {"splits": nav, "version": __version__, "generated": generated, "site_title": title}

    def write(name: str, template: str, **kw: Any) -> None:
        inside(out, name).write_text(env.get_template(template).render(**common, **kw), encoding="utf-8")

    index_splits = []
    for s in split_ids:
        srows = [r for r in rows if r.split == s]
        sruns = [runs[r.source] for r in srows]
        table = _table(srows, columns, runs, ours)
        loaded = next((run.split for run in sruns if run.split is not None), None)
        index_splits.append(
            {
                "id": s,
                "page": f"split-{s}.html",
                "table": table,
                "n_methods": len(srows),
                "n_pairs": max(r.pairs_total + r.pairs_skipped for r in srows),
                "sha": srows[0].split_sha256,
                "resolution": "×".join(map(str, loaded.resolution)) if loaded else "",
                "K": loaded.K if loaded else None,
            }
        )
        # per group / category: aggregate_by of each results file; a group of one pair is that pair's page
        groups, single = [], []
        sizes = _group_sizes(loaded)
        fields = sorted({f for run in sruns for f in (run.res.get("aggregate_by") or {})})
        for fld in fields:
            names = sorted({n for run in sruns for n in (run.res.get("aggregate_by") or {}).get(fld, {})})
            if len(names) < 2:
                continue
            for name in names:
                if sizes.get(fld, {}).get(name) == 1:
                    single.append(f"{fld} {name.replace('->', ' → ')}")
                    continue
                grows = []
                for run in sruns:
                    agg = ((run.res.get("aggregate_by") or {}).get(fld) or {}).get(name)
                    if agg is None:
                        continue
                    vals = {
                        c.id: (float(agg[c.id]) if isinstance(agg.get(c.id), (int, float)) else None) for c in columns
                    }
                    n = sum(
                        1
                        for pid, pv in (run.res.get("per_pair") or {}).items()
                        if isinstance(pv, Mapping) and "error" not in pv and "skipped" not in pv
                    )
                    grows.append(Row(**{**run.row.__dict__, "values": vals, "counts": {c.id: n for c in columns}}))
                if grows:
                    label = name.replace("->", " → ")
                    groups.append(
                        {
                            "field": fld,
                            "name": label,
                            "pairs": sizes.get(fld, {}).get(name),
                            "table": _table(grows, columns, runs, ours),
                        }
                    )
        pairs_meta: dict[str, str] = {}
        for run in sruns:
            for pid in run.res.get("per_pair") or {}:
                pairs_meta.setdefault(pid, "")
            if run.split is not None:
                for p in run.split.pairs:
                    if p.id in pairs_meta:
                        pairs_meta[p.id] = f"{p.category[0]} → {p.category[1]}" if p.category[0] else p.kind
        pair_list = [{"id": p, "page": f"pair-{s}-{p}.html", "category": c} for p, c in sorted(pairs_meta.items())]
        write(
            f"split-{s}.html",
            "split.html",
            title=f"Split {s}",
            split={"table": table, "groups": groups, "single": single, "pairs": pair_list},
        )
        say(f"split {s}: {len(srows)} rows, {len(pair_list)} pairs")

        # pair pages: the morphs first, then the 3D views, the values, the filmstrips and the curves
        for p in pair_list:
            pid = p["id"]
            methods = []
            vrows = []
            for r in sort_rows(srows, columns):
                run = runs[r.source]
                vals = (run.res.get("per_pair") or {}).get(pid)
                if not isinstance(vals, Mapping):
                    continue
                entry: dict[str, Any] = {
                    "name": r.name,
                    "method_page": run.page,
                    "marks": r.marks,
                    "ours": r.method_id in ours,
                    "anchor": f"m-{r.method_id}-{r.config_key[:8]}",
                }
                if "error" in vals:
                    entry["error"] = str(vals["error"])
                elif "skipped" in vals:
                    entry["skipped"] = str(vals["skipped"])
                else:
                    pr = {c.id: _number_or_none(vals.get(c.id)) for c in pair_columns}
                    vrows.append(Row(**{**r.__dict__, "values": pr, "counts": {}}))
                    entry.update(_pictures(run, pid, out))
                    entry.update(_viewer(run, pid, out, viewer_mb))
                methods.append(entry)
            plots = []
            note = ""
            have = [runs[r.source] for r in srows if runs[r.source].split is not None and runs[r.source].pred]
            if have:
                for name, curve in sorted(_curves(have, pid).items()):
                    rel = f"assets/plots/{s}/{pid}-{name}.svg"
                    _plot(curve, inside(out, rel))
                    plots.append({"src": rel, "title": curve["ylabel"], "name": name})
            else:
                note = (
                    f"No curves: split {s!r} (the same version as the runs) is not built in the data folder, "
                    "or no run has its predictions here."
                )
            ends = _endpoints(have[0] if have else None, pid, out)
            write(
                p["page"],
                "pair.html",
                title=f"Pair {pid} ({s})",
                pair={
                    "id": pid,
                    "split": s,
                    "split_page": f"split-{s}.html",
                    "category": p["category"],
                    "plots": plots,
                    "plots_note": note,
                    "methods": methods,
                    "ends": ends,
                    "scores": _table(vrows, pair_columns, runs, ours) if vrows else None,
                    "viewers": [m for m in methods if m.get("viewer")],
                },
            )
        say(f"split {s}: {len(pair_list)} pair pages")

    # method pages: one per method and config
    by_page: dict[str, list[_Run]] = {}
    for run in runs.values():
        by_page.setdefault(run.page, []).append(run)
    from texmorph.bundle import inputs_in_words

    for page, mruns in by_page.items():
        first = mruns[0]
        m = first.res["method"]

        def text(*keys: str, m: Mapping[str, Any] = m) -> str:  # the card is what the results say, not the registry
            return next((v for k in keys if isinstance(v := m.get(k), str) and v), "—")

        rescored = first.res.get("rescored") if isinstance(first.res.get("rescored"), Mapping) else None
        secs = [
            s
            for s in (
                (pv.get("seconds") if isinstance(pv, Mapping) else None)
                for run in mruns
                for pv in (run.res.get("per_pair") or {}).values()
            )
            if isinstance(s, (int, float)) and not isinstance(s, bool)
        ]
        card = [
            ("id", m.get("id")),
            ("name", text("name")),
            ("version", text("version")),
            ("description", text("description")),
            ("paper", text("paper")),
            ("code", text("code", "url")),
            ("licence", text("license")),
            ("track", first.res.get("track")),
            ("inputs used", inputs_in_words(m.get("inputs"), first.res.get("track"))),
            ("hardware", first.res.get("hardware") or "—"),
            (
                "scores",
                f"re-scored here from the frames of the submitted bundle {rescored.get('bundle')} "
                f"(texmorph {rescored.get('texmorph_version')})"
                if rescored
                else f"as recorded in {Path(first.res['_path']).name} "
                f"(texmorph {first.res.get('texmorph_version', '?')})",
            ),
            (
                "time per pair",
                f"{_seconds_text(sum(secs) / len(secs), columns)} (mean over {len(secs)} pairs)" if secs else "—",
            ),
        ]
        mruns_out = []
        for run in sorted(mruns, key=lambda x: x.row.split):
            pairs = []
            for pid, pv in sorted((run.res.get("per_pair") or {}).items()):
                if not isinstance(pv, Mapping):
                    continue
                status = "failed" if "error" in pv else ("skipped" if "skipped" in pv else "")
                pairs.append(
                    {
                        "id": pid,
                        "page": f"pair-{run.row.split}-{pid}.html",
                        "status": status,
                        "cells": [
                            {
                                "value": repr(float(pv[c.id])) if isinstance(pv.get(c.id), (int, float)) else "",
                                "text": format_value(pv[c.id], c.fmt, "∞")
                                if isinstance(pv.get(c.id), (int, float))
                                else "—",
                            }
                            for c in columns
                        ],
                    }
                )
            mruns_out.append(
                {
                    "name": run.row.name,
                    "split": run.row.split,
                    "split_page": f"split-{run.row.split}.html",
                    "config": json.dumps(run.row.config, sort_keys=True),
                    "flag_notes": "; ".join(flags(run.res)),
                    "columns": [_header(c) for c in columns],
                    "pairs": pairs,
                }
            )
        write(page, "method.html", title=html.unescape(first.row.name), method={"card": card, "runs": mruns_out})
    write("metrics.html", "metrics.html", title="Columns and marks", metrics=_metrics_page(columns))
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


def _number_or_none(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _scale(width: int) -> int:
    """The integer enlargement of a frame of ``width`` pixels (pixels kept sharp): frames of at least
    128 px are shown at their size, smaller ones at 2 or 3 times."""
    return max(1, min(3, 128 // max(1, width)))


def _endpoints(run: _Run | None, pid: str, out: Path) -> list[dict[str, Any]]:
    """GT A and GT B at the pair's first evaluation camera (over the background), for the top of the page."""
    if run is None or run.split is None:
        return []
    from texmorph.imageio import read_rgba
    from texmorph.imageops import over_background
    from texmorph.sheets import save_png
    from texmorph.imageio import to_uint8

    pair = run.split.pair(pid)
    cam = next(iter(pair.cameras))
    dest = inside(out, f"assets/ends/{run.row.split}")
    dest.mkdir(parents=True, exist_ok=True)
    ends = []
    for side, gts, label in (("a", pair.gt_source, "A (t = 0)"), ("b", pair.gt_target, "B (t = 1)")):
        if cam not in gts:
            continue
        img = read_rgba(gts[cam])
        rel = f"assets/ends/{run.row.split}/{pid}-{side}.png"
        save_png(inside(out, rel), to_uint8(over_background(img, tuple(run.split.background))))
        h, w = img.shape[:2]
        k = _scale(w)
        ends.append({"src": rel, "label": label, "width": w * k, "height": h * k})
    return ends


def _pictures(run: _Run, pid: str, out: Path) -> dict[str, Any]:
    """Copy (or make) the filmstrip and the animation of one run's pair into the site. The filmstrip
    is made without its baked-in titles when the predictions and the split are here (the page sets
    them as text); the animation is shown at an integer scale of its size."""
    dest = inside(out, f"assets/{run.page.removesuffix('.html')}/{run.row.split}")
    dest.mkdir(parents=True, exist_ok=True)
    found: dict[str, Any] = {}
    src = run.sheets
    local = run.pred is not None and run.split is not None and (run.pred / pid).is_dir()
    for ext, key in ((".png", "sheet"), (".webp", "animation"), (".mp4", "video")):
        if key == "sheet" and local:
            continue  # made below, without baked labels
        if src is not None and (src / f"{pid}{ext}").is_file():
            shutil.copyfile(src / f"{pid}{ext}", dest / f"{pid}{ext}")
            found[key] = str((dest / f"{pid}{ext}").relative_to(out))
    if local:
        from texmorph.sheets import morph_sheet, save_png, write_animations

        pad = 2
        sheet = morph_sheet(run.pred, run.split, pid, pad=pad, labels=False)
        save_png(dest / f"{pid}.png", sheet)
        found["sheet"] = str((dest / f"{pid}.png").relative_to(out))
        W, H = run.split.resolution
        k = _scale(W)
        found["strip"] = {
            "width": sheet.shape[1] * k,
            "height": sheet.shape[0] * k,
            "cell": (W + pad) * k,
            "labels": ["GT A"] + [f"t = {t:.2g}" for t in run.split.times] + ["GT B"],
            "cameras": list(run.split.pair(pid).cameras)[:3],
            "row": (H + pad) * k,
        }
        if "animation" not in found:
            for p in write_animations(run.pred, run.split, [pid], dest):
                found["animation" if p.suffix == ".webp" else "video"] = str(p.relative_to(out))
        found["anim_size"] = {"width": W * k, "height": H * k, "scale": k, "native": f"{W}×{H}"}
    return found


def _viewer(run: _Run, pid: str, out: Path, megabytes: float) -> dict[str, Any]:
    """The 3D viewer's data for one run's pair (its Gaussians and geometry per t), when it wrote them."""
    from texmorph.viewer import budget_gaussians, encode_scene, has_3d_output, scene_from_folder, write_viewer_data

    if run.pred is None or not (run.pred / pid).is_dir() or not has_3d_output(run.pred / pid):
        return {}
    times = run.split.times if run.split is not None else None
    if times is None:
        try:
            times = json.loads((run.pred / "predictions.json").read_text())["times"]
        except (OSError, ValueError, KeyError, TypeError):
            return {}
    bg = tuple(run.split.background) if run.split is not None else (1.0, 1.0, 1.0)
    try:
        scene = scene_from_folder(
            run.pred / pid,
            times,
            max_gaussians=budget_gaussians(megabytes * 0.8, len(times)),
            max_faces=max(500, int(megabytes * 0.2e6 / (len(times) * 25))),
            background=bg,
            title=run.row.name,
        )
        data = encode_scene(scene)
    except TexmorphError as e:  # a submitted file the viewer cannot read: said on the page, not fatal
        return {"viewer_error": str(e)}
    stem = run.page.removesuffix(".html")
    rel = f"assets/{stem}/{run.row.split}/{pid}.view.js"
    size = write_viewer_data(data, inside(out, rel), f"{stem}-{pid}")
    from texmorph.viewer import size_text

    return {
        "viewer": {
            "src": rel,
            "key": f"{stem}-{pid}",
            "size": size_text(size),
            "times": len(times),
            "gaussians": scene.n_gaussians,
            "notes": "; ".join(scene.notes),
            "mesh": any(m is not None for m in scene.meshes),
        }
    }
