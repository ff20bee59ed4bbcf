"""``texmorph study``: a static two-alternative forced-choice study of the runs' morphs (docs/study.md)."""

from __future__ import annotations

import json
import math
import random
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from texmorph.errors import ID_PATTERN, TexmorphError

from ..tables.rows import Row, table_rows
from .common import CRITERIA, PACKAGE_DIR, STUDY_FORMAT, sha256_hex

__all__ = ["build_study"]


@dataclass(frozen=True)
class _System:
    key: str  # method id + first 8 hex of its config hash: one row of the leaderboard
    method: str
    name: str
    config_key: str


def _check_options(
    crit: Sequence[str],
    repeats: float,
    checks: int,
    title: str,
    pairs: Sequence[str] | None,
    methods: Sequence[str] | None,
    out: Path,
) -> None:
    bad = [c for c in crit if c not in CRITERIA]
    if not crit or bad or len(set(crit)) != len(crit):
        raise TexmorphError(f"--criteria {','.join(crit)!r}: expected distinct criteria among {', '.join(CRITERIA)}")
    if not 0.0 <= float(repeats) <= 1.0:
        raise TexmorphError(f"--repeats is a share of the trials, in [0, 1]; got {repeats}")
    if not 0 <= int(checks) <= 50:
        raise TexmorphError(f"--checks must be between 0 and 50, got {checks}")
    if not isinstance(title, str) or not title.strip() or len(title) > 200:
        raise TexmorphError(f"--title must be text of 1 to 200 characters, got {title!r}")
    for kind, ids in (("pair", pairs), ("method", methods)):
        for i in ids or ():
            if not ID_PATTERN.match(i):
                raise TexmorphError(f"--{kind}s: {i!r} is not an id ([a-z0-9][a-z0-9_-]*)")
    if out.is_symlink():
        raise TexmorphError(f"--out {out} is a link; give the folder itself")


def _chosen_rows(results: Sequence[Mapping[str, Any]], methods: Sequence[str] | None) -> list[Row]:
    """The rows of the results (as the tables have them) of the chosen methods; an unknown method is refused."""
    rows = table_rows(results, [])
    if methods:
        unknown = [m for m in methods if not any(r.method_id == m for r in rows)]
        if unknown:
            raise TexmorphError(
                f"--methods {', '.join(unknown)}: no run of that method; methods found: "
                f"{', '.join(sorted({r.method_id for r in rows}))}"
            )
        rows = [r for r in rows if r.method_id in methods]
    return rows


@dataclass
class _Media:
    """The animations a study shows, copied (or made) under ``out/media/`` with aliases for names."""

    systems: dict[str, _System]
    media: dict[tuple[str, str], dict[str, str]]  # (split, pair) -> {system key: animation}
    frozen: dict[tuple[str, str, str], str]  # (split, pair, system key) -> its first frame, held


def _write_media(
    out: Path,
    rows: Sequence[Row],
    results: Sequence[Mapping[str, Any]],
    alias: Mapping[str, str],
    pairs: Sequence[str] | None,
    data_dir: str | Path | None,
    given: Mapping[str, Any],
) -> _Media:
    """Each row's animation of each pair it completed (its sheets' WebP, else made from its frames and the
    split's cameras) and its frozen copy, named by alias; a pair with neither is left out."""
    from ..runs import inside, load_split_or_none, locate_run

    found = _Media({}, {}, {})
    by_path = {r["_path"]: r for r in results}
    loaded: dict[str, Any] = {}
    for r in sorted(rows, key=lambda r: (r.split, r.method_id, r.config_key)):
        res = by_path[r.source]
        pred, sheets = locate_run(res)
        if r.split not in loaded:
            loaded[r.split] = load_split_or_none(r.split, Path(data_dir) if data_dir else None, given)
        split = loaded[r.split]
        if split is not None and split.sha256 != r.split_sha256:
            split = None
        for pid, vals in sorted((res.get("per_pair") or {}).items()):
            if (pairs and pid not in pairs) or not isinstance(vals, Mapping) or "error" in vals or "skipped" in vals:
                continue
            base = f"media/{r.split}/{pid}/{alias[r.key]}"
            dest = inside(out, f"media/{r.split}/{pid}")
            dest.mkdir(parents=True, exist_ok=True)
            anim = inside(out, f"{base}.webp")
            if sheets is not None and (sheets / f"{pid}.webp").is_file():
                shutil.copyfile(sheets / f"{pid}.webp", anim)
            elif pred is not None and split is not None and (pred / pid).is_dir():
                from texmorph.sheets import write_animations

                for p in write_animations(pred, split, [pid], dest):
                    p.replace(inside(out, f"{base}{p.suffix}"))
            else:
                continue
            _first_frame(anim, inside(out, f"{base}-still.png"))
            found.systems[r.key] = _System(r.key, r.method_id, r.name, r.config_key)
            found.media.setdefault((r.split, pid), {})[r.key] = f"{base}.webp"
            found.frozen[(r.split, pid, r.key)] = f"{base}-still.png"
    return found


def _trials(media: Mapping[tuple[str, str], Mapping[str, str]]) -> list[dict[str, Any]]:
    """One trial per pair and two systems that both have its animation."""
    trials: list[dict[str, Any]] = []
    for (split_id, pid), m in sorted(media.items()):
        keys = sorted(m)
        for i in range(len(keys)):
            for j in range(i + 1, len(keys)):
                trials.append(
                    {
                        "id": f"t{len(trials) + 1:03d}",
                        "split": split_id,
                        "pair": pid,
                        "a": keys[i],
                        "b": keys[j],
                        "media": {keys[i]: m[keys[i]], keys[j]: m[keys[j]]},
                    }
                )
    return trials


def _attention_checks(found: _Media, checks: int, rng: random.Random) -> list[dict[str, Any]]:
    """``checks`` attention checks: a morph drawn at random against its own frozen copy."""
    out = []
    pool = sorted(found.frozen)
    for c in range(int(checks)):
        split_id, pid, key = pool[rng.randrange(len(pool))]
        out.append(
            {
                "id": f"c{c + 1:02d}",
                "split": split_id,
                "pair": pid,
                "system": key,
                "morph": found.media[(split_id, pid)][key],
                "frozen": found.frozen[(split_id, pid, key)],
            }
        )
    return out


def _write_page(out: Path, doc: Mapping[str, Any], sha: str, alias: Mapping[str, str]) -> Path:
    """What participants open: the study without method names (they must not know which is which), its
    script, style and page."""
    import html

    from ..runs import inside

    public = {
        "id": doc["id"],
        "sha256": sha,
        "title": doc["title"],
        "criteria": doc["criteria"],
        "trials": [
            {
                "id": t["id"],
                "a": alias[t["a"]],
                "b": alias[t["b"]],
                "media": {alias[k]: v for k, v in t["media"].items()},
            }
            for t in doc["trials"]
        ],
        "repeats": doc["repeats"],
        "checks": [
            {"id": c["id"], "system": alias[c["system"]], "morph": c["morph"], "frozen": c["frozen"]}
            for c in doc["checks"]
        ],
    }
    inside(out, "study-data.js").write_text(
        "window.TEXMORPH_STUDY = " + json.dumps(public).replace("</", "<\\/") + ";\n", encoding="utf-8"
    )
    for f in ("study.js", "study.css"):
        shutil.copyfile(PACKAGE_DIR / "static" / f, inside(out, f))
    page = (
        (PACKAGE_DIR / "templates" / "study.html")
        .read_text(encoding="utf-8")
        .replace("{{ title }}", html.escape(doc["title"]))
    )
    inside(out, "index.html").write_text(page, encoding="utf-8")
    return out / "index.html"


def build_study(
    roots: Sequence[str | Path],
    out: str | Path,
    pairs: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    criteria: Sequence[str] = tuple(CRITERIA),
    repeats: float = 0.2,
    checks: int = 2,
    splits: Sequence[str | Path] = (),
    data_dir: str | Path | None = None,
    title: str = "Which morph is better?",
    seed: int = 0,
) -> Path:
    """Write a study of the morphs below ``roots`` into ``out``; returns ``out / "index.html"``.

    Every pair that two or more of the (chosen) methods completed gives one trial per two methods;
    ``repeats`` (a share, 0..1) of the trials are shown again with the sides swapped; ``checks``
    attention checks are added. Runs are read as ``texmorph site`` reads them (bundles checked and
    re-scored); a method's animation is its run's ``sheets/<pair>.webp``, else made from its frames
    and the split's cameras. Writes only inside ``out``.
    """
    import tempfile

    from ..results import load_splits
    from ..runs import collect_runs, inside

    out = Path(out)
    crit = list(criteria)
    _check_options(crit, repeats, checks, title, pairs, methods, out)
    out.mkdir(parents=True, exist_ok=True)
    given = load_splits(list(splits), data_dir)
    work = tempfile.mkdtemp(prefix="texmorph-study-")  # bundles are extracted (and re-scored) here, not in out
    try:
        results, _ = collect_runs([str(r) for r in roots], Path(work), given, data_dir, None)
        rows = _chosen_rows(results, methods)
        # participants see aliases, never method ids (file names and the page's data included)
        rng = random.Random(seed)
        all_keys = sorted({r.key for r in rows})
        order = list(range(1, len(all_keys) + 1))
        rng.shuffle(order)
        alias = {k: f"s{n}" for k, n in zip(all_keys, order)}
        found = _write_media(out, rows, results, alias, pairs, data_dir, given)
        trials = _trials(found.media)
        if not trials:
            raise TexmorphError(
                "no trial to make: no pair was completed by two of the chosen methods"
                + (f" (pairs {', '.join(pairs)})" if pairs else "")
                + f"; methods with animations: {', '.join(sorted(found.systems)) or '(none)'}"
            )
        n_rep = int(math.ceil(float(repeats) * len(trials))) if repeats else 0
        rep_ids = sorted(rng.sample([t["id"] for t in trials], min(n_rep, len(trials))))
        doc = {
            "format": STUDY_FORMAT,
            "format_version": 1,
            "title": title,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "criteria": [{"id": c, "question": CRITERIA[c][0], "hint": CRITERIA[c][1]} for c in crit],
            "systems": {
                k: {
                    "method": s.method,
                    "name": s.name,
                    "config_key": s.config_key,
                    "alias": alias[k],
                    "splits": sorted({t["split"] for t in trials if k in (t["a"], t["b"])}),
                }
                for k, s in sorted(found.systems.items())
            },
            "trials": trials,
            "repeats": rep_ids,
            "checks": _attention_checks(found, checks, rng),
            "seed": seed,
        }
        raw = (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode()
        doc["id"] = sha256_hex(raw)[:16]
        raw = (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode()
        inside(out, "study.json").write_bytes(raw)
        return _write_page(out, doc, sha256_hex(raw), alias)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _first_frame(webp: Path, png: Path) -> None:
    """The frozen copy of an animation: its first frame, held (a still PNG)."""
    from PIL import Image

    with Image.open(webp) as im:
        im.seek(0)
        im.convert("RGB").save(png, format="PNG")
