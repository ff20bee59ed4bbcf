"""The site's pages, one function per kind: a split's index entry and page (its table, the tables per
group and category, its pairs), a pair's page, a method's page, the columns page. Each reads a
:class:`Site` (what every page shares) and writes through it, only inside the output folder."""

from __future__ import annotations

import html
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from ..runs import inside
from ..tables.columns import USER_PREFIX, Column, format_value, registered_metrics
from ..tables.model import sort_rows
from ..tables.rows import Row, flags
from . import assets
from .tables import ARROWS, Run, header, plain_cell, site_table

__all__ = ["Site", "split_pages", "method_page", "metrics_page"]


@dataclass
class Site:
    """What the pages of one site share: where they go, how they are written, their columns and runs."""

    out: Path
    write: Callable[..., None]  # write(name, template, **values): one page from its template
    columns: list[Column]
    pair_columns: list[Column]  # a study scores methods, not pairs: its columns are not on pair pages
    runs: Mapping[str, Run]  # by results path (Row.source)
    ours: Sequence[str]
    viewer_mb: float
    say: Callable[[str], None]


def _group_sizes(split: Any) -> dict[str, dict[str, int]]:
    """{aggregate_by field: {group name: pairs}} of a loaded split (texmorph.scoring.aggregate_by_group's keys)."""
    if split is None:
        return {}
    out: dict[str, dict[str, int]] = {"kind": {}, "group": {}, "category": {}}
    for p in split.pairs:
        for fld, name in (("kind", p.kind), ("group", p.group), ("category", f"{p.category[0]}->{p.category[1]}")):
            out[fld][name or "-"] = out[fld].get(name or "-", 0) + 1
    return out


def _scored(res: Mapping[str, Any]) -> int:
    """The pairs a results document scored (neither failed nor skipped)."""
    return sum(
        1
        for pv in (res.get("per_pair") or {}).values()
        if isinstance(pv, Mapping) and "error" not in pv and "skipped" not in pv
    )


def _groups(site: Site, sruns: Sequence[Run], loaded: Any) -> tuple[list[dict[str, Any]], list[str]]:
    """The tables per group and category of a split (each results file's ``aggregate_by``), and the groups
    of one pair (whose table would be that pair's: its page has it)."""
    groups: list[dict[str, Any]] = []
    single: list[str] = []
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
                    c.id: (float(agg[c.id]) if isinstance(agg.get(c.id), (int, float)) else None) for c in site.columns
                }
                n = _scored(run.res)
                grows.append(replace(run.row, values=vals, counts={c.id: n for c in site.columns}))
            if grows:
                groups.append(
                    {
                        "field": fld,
                        "name": name.replace("->", " → "),
                        "pairs": sizes.get(fld, {}).get(name),
                        "table": site_table(grows, site.columns, site.runs, site.ours),
                    }
                )
    return groups, single


def _pair_list(split_id: str, sruns: Sequence[Run]) -> list[dict[str, Any]]:
    """The pairs of a split's runs, each with its page and its category in words."""
    pairs_meta: dict[str, str] = {}
    for run in sruns:
        for pid in run.res.get("per_pair") or {}:
            pairs_meta.setdefault(pid, "")
        if run.split is not None:
            for p in run.split.pairs:
                if p.id in pairs_meta:
                    pairs_meta[p.id] = f"{p.category[0]} → {p.category[1]}" if p.category[0] else p.kind
    return [{"id": p, "page": f"pair-{split_id}-{p}.html", "category": c} for p, c in sorted(pairs_meta.items())]


def split_pages(site: Site, split_id: str, srows: Sequence[Row]) -> dict[str, Any]:
    """Write a split's page and its pairs' pages; returns the split's entry on the index."""
    sruns = [site.runs[r.source] for r in srows]
    table = site_table(srows, site.columns, site.runs, site.ours)
    loaded = next((run.split for run in sruns if run.split is not None), None)
    entry = {
        "id": split_id,
        "page": f"split-{split_id}.html",
        "table": table,
        "n_methods": len(srows),
        "n_pairs": max(r.pairs_total + r.pairs_skipped for r in srows),
        "sha": srows[0].split_sha256,
        "resolution": "×".join(map(str, loaded.resolution)) if loaded else "",
        "K": loaded.K if loaded else None,
    }
    groups, single = _groups(site, sruns, loaded)
    pair_list = _pair_list(split_id, sruns)
    site.write(
        f"split-{split_id}.html",
        "split.html",
        title=f"Split {split_id}",
        split={"table": table, "groups": groups, "single": single, "pairs": pair_list},
    )
    site.say(f"split {split_id}: {len(srows)} rows, {len(pair_list)} pairs")
    for p in pair_list:
        pair_page(site, split_id, srows, p)
    site.say(f"split {split_id}: {len(pair_list)} pair pages")
    return entry


def _number_or_none(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _pair_methods(site: Site, srows: Sequence[Row], pid: str) -> tuple[list[dict[str, Any]], list[Row]]:
    """Each run's entry on a pair page (its pictures and 3D view, or why it has none), and its row of
    values on the pair, in the tables' order."""
    methods, vrows = [], []
    for r in sort_rows(list(srows), site.columns):
        run = site.runs[r.source]
        vals = (run.res.get("per_pair") or {}).get(pid)
        if not isinstance(vals, Mapping):
            continue
        entry: dict[str, Any] = {
            "name": r.name,
            "method_page": run.page,
            "marks": r.marks,
            "ours": r.method_id in site.ours,
            "anchor": f"m-{r.key}",
        }
        if "error" in vals:
            entry["error"] = str(vals["error"])
        elif "skipped" in vals:
            entry["skipped"] = str(vals["skipped"])
        else:
            pr = {c.id: _number_or_none(vals.get(c.id)) for c in site.pair_columns}
            vrows.append(replace(r, values=pr, counts={}))
            entry.update(assets.pictures(run, pid, site.out))
            entry.update(assets.viewer(run, pid, site.out, site.viewer_mb))
        methods.append(entry)
    return methods, vrows


def pair_page(site: Site, split_id: str, srows: Sequence[Row], p: Mapping[str, Any]) -> None:
    """A pair's page: the morphs first, then the 3D views, the values, the filmstrips and the curves."""
    pid = p["id"]
    methods, vrows = _pair_methods(site, srows, pid)
    plots = []
    note = ""
    have = [site.runs[r.source] for r in srows if site.runs[r.source].split is not None and site.runs[r.source].pred]
    if have:
        for name, curve in sorted(assets.curves(have, pid).items()):
            rel = f"assets/plots/{split_id}/{pid}-{name}.svg"
            assets.plot(curve, inside(site.out, rel))
            plots.append({"src": rel, "title": curve["ylabel"], "name": name})
    else:
        note = (
            f"No curves: split {split_id!r} (the same version as the runs) is not built in the data folder, "
            "or no run has its predictions here."
        )
    site.write(
        p["page"],
        "pair.html",
        title=f"Pair {pid} ({split_id})",
        pair={
            "id": pid,
            "split": split_id,
            "split_page": f"split-{split_id}.html",
            "category": p["category"],
            "plots": plots,
            "plots_note": note,
            "methods": methods,
            "ends": assets.endpoints(have[0] if have else None, pid, site.out),
            "scores": site_table(vrows, site.pair_columns, site.runs, site.ours) if vrows else None,
            "viewers": [m for m in methods if m.get("viewer")],
        },
    )


def _seconds_text(v: float, columns: Sequence[Column]) -> str:
    """Seconds as every page of the site shows them: the Time column's format, then " s"."""
    fmt = next((c.fmt for c in columns if c.id == "seconds"), ".3g")
    return f"{format_value(v, fmt, '∞')} s"


def _card(mruns: Sequence[Run], columns: Sequence[Column]) -> list[tuple[str, Any]]:
    """A method card: what the results say of the method (not the registry), how it was scored, its time."""
    from texmorph.bundle import inputs_in_words

    first = mruns[0]
    m = first.res["method"]

    def text(*keys: str) -> str:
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
    return [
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
            else f"as recorded in {Path(first.res['_path']).name} (texmorph {first.res.get('texmorph_version', '?')})",
        ),
        (
            "time per pair",
            f"{_seconds_text(sum(secs) / len(secs), columns)} (mean over {len(secs)} pairs)" if secs else "—",
        ),
    ]


def _method_run(run: Run, columns: Sequence[Column]) -> dict[str, Any]:
    """One split of a method page: its config, its flags, and its values per pair."""
    pairs = []
    for pid, pv in sorted((run.res.get("per_pair") or {}).items()):
        if not isinstance(pv, Mapping):
            continue
        pairs.append(
            {
                "id": pid,
                "page": f"pair-{run.row.split}-{pid}.html",
                "status": "failed" if "error" in pv else ("skipped" if "skipped" in pv else ""),
                "cells": [plain_cell(c, pv.get(c.id)) for c in columns],
            }
        )
    return {
        "name": run.row.name,
        "split": run.row.split,
        "split_page": f"split-{run.row.split}.html",
        "config": json.dumps(run.row.config, sort_keys=True),
        "flag_notes": "; ".join(flags(run.res)),
        "columns": [header(c) for c in columns],
        "pairs": pairs,
    }


def method_page(site: Site, page: str, mruns: Sequence[Run]) -> None:
    """A method's page (one per method and config): its card, then its values per pair on each split."""
    runs_out = [_method_run(run, site.columns) for run in sorted(mruns, key=lambda x: x.row.split)]
    site.write(
        page,
        "method.html",
        title=html.unescape(mruns[0].row.name),
        method={"card": _card(mruns, site.columns), "runs": runs_out},
    )


def metrics_page(site: Site) -> None:
    """What each column of the tables is, from the installed registry (never from a results file)."""
    specs = registered_metrics()
    out = []
    for c in site.columns:
        spec = specs.get(c.id)
        out.append(
            {
                "id": c.id,
                "label": c.label,
                "arrow": ARROWS[c.higher_is_better],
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
    site.write("metrics.html", "metrics.html", title="Columns and marks", metrics=out)
