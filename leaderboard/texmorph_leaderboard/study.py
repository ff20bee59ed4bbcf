"""The user-study kit: ``texmorph study`` writes a static two-alternative forced-choice study of
the runs' morphs, ``texmorph study-score`` turns its answers into Bradley-Terry scores per method
and criterion (docs/study.md).

A study is a folder of plain files (``index.html``, ``study.js``, ``study-data.js``, the
animations): a participant opens ``index.html`` (from the file system or any static host), types
an id, and judges trials: two morphs of the same pair side by side, one question per criterion
("which keeps the structure better?"), left or right. Their id seeds the order of the trials
and which side each morph is on; a share of the trials comes back later with the sides swapped
(consistency), and attention checks pit a morph against its own frozen copy (its first frame,
held: no morph at all, so an attentive participant never prefers it). At the end the answers
download as a JSON file; nothing is sent anywhere.

Scoring (:func:`score_answers`) checks every answers file against ``study.json`` (its sha256,
every trial, side and criterion), leaves out the participants who failed more attention checks
than allowed, fits a Bradley-Terry model per criterion to the first presentations (Hunter's MM
algorithm), bootstraps participants for 95 % intervals, and measures agreement between
participants (Fleiss' kappa per criterion) and within them (the repeated trials).
:func:`join_user_scores` puts the scores into the leaderboard as ``user_<criterion>`` columns.
"""

from __future__ import annotations

import hashlib
import json
import math
import random
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from texmorph.errors import ID_PATTERN, TexmorphError

from .tables.columns import USER_CRITERIA
from .tables.rows import Row, join_user_scores, table_rows

__all__ = [
    "build_study",
    "score_answers",
    "join_user_scores",
    "load_study_results",
    "write_study_results",
    "format_scores",
    "bradley_terry",
    "fleiss_kappa",
    "CRITERIA",
    "STUDY_FORMAT",
    "ANSWERS_FORMAT",
    "RESULTS_FORMAT",
]

STUDY_FORMAT, ANSWERS_FORMAT, RESULTS_FORMAT = "texmorph-study", "texmorph-study-answers", "texmorph-study-results"
#: The criteria a study may ask, with the question and the explanation participants see (the paper's four).
CRITERIA = {
    "structure": (
        "Which morph keeps the structure better?",
        "The shape stays a coherent object in the frames in between: no tearing, melting or parts "
        "that resemble neither object.",
    ),
    "texture": (
        "Which morph's texture changes more smoothly?",
        "Colours and patterns change steadily, without flicker, jumps or smearing.",
    ),
    "edges": (
        "Which morph has cleaner edges?",
        "Outlines and edges stay continuous: no breaks, holes, speckle or floating fragments.",
    ),
    "overall": (
        "Which is the better morph overall?",
        "Your overall judgement of the transformation from the first object to the second.",
    ),
}
assert set(CRITERIA) == set(USER_CRITERIA)  # one list of criteria (the tables' User columns)
#: Largest answers file read (a participant's browser wrote it; it is input, not trusted).
MAX_ANSWERS_BYTES = 4 << 20
#: Virtual wins each way per compared pair of methods: a method that never wins gets a small score, not 0.
PRIOR_WINS = 0.05
_HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class _System:
    key: str  # method id + first 8 hex of its config hash: one row of the leaderboard
    method: str
    name: str
    config_key: str


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# ---------------------------------------------------------------------------- building a study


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
    from .runs import inside, load_split_or_none, locate_run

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

    from .runs import inside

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
        shutil.copyfile(_HERE / "static" / f, inside(out, f))
    page = (
        (_HERE / "templates" / "study.html")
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

    from .results import load_splits
    from .runs import collect_runs, inside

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
        doc["id"] = _sha256(raw)[:16]
        raw = (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode()
        inside(out, "study.json").write_bytes(raw)
        return _write_page(out, doc, _sha256(raw), alias)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _first_frame(webp: Path, png: Path) -> None:
    """The frozen copy of an animation: its first frame, held (a still PNG)."""
    from PIL import Image

    with Image.open(webp) as im:
        im.seek(0)
        im.convert("RGB").save(png, format="PNG")


# ---------------------------------------------------------------------------- reading answers


def _load_json(path: Path, limit: int, what: str) -> Any:
    try:
        size = path.stat().st_size
    except OSError as e:
        raise TexmorphError(f"{path}: cannot read the {what} ({e.strerror})") from e
    if size > limit:
        raise TexmorphError(f"{path}: {size} bytes; {what} files are at most {limit} bytes")
    try:
        return json.loads(
            path.read_text(encoding="utf-8"),
            parse_constant=lambda c: (_ for _ in ()).throw(ValueError(f"{c} is not JSON")),
        )
    except (UnicodeDecodeError, ValueError) as e:
        raise TexmorphError(f"{path}: not valid JSON ({e}); expected the {what}") from e


def _load_study(path: Path) -> tuple[dict[str, Any], str]:
    path = Path(path)
    doc = _load_json(path, 64 << 20, "study (study.json)")
    if not isinstance(doc, dict) or doc.get("format") != STUDY_FORMAT or doc.get("format_version") != 1:
        raise TexmorphError(f"{path}: not a texmorph study (format {STUDY_FORMAT!r}, version 1)")
    return doc, _sha256(path.read_bytes())


def _answer_files(paths: Sequence[str | Path]) -> list[Path]:
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files += sorted(f for f in p.glob("*.json") if f.is_file())
        elif p.is_file():
            files.append(p)
        else:
            raise TexmorphError(f"{p}: no such answers file or folder")
    if not files:
        raise TexmorphError(f"no answers files (*.json) in {', '.join(map(str, paths))}")
    return files


def _read_answers(path: Path, study: Mapping[str, Any], sha: str) -> dict[str, Any]:
    """One participant's answers, checked against the study: every trial known, its two sides the
    trial's two methods (or a check's morph and its frozen copy), one answer per criterion."""
    doc = _load_json(path, MAX_ANSWERS_BYTES, "answers")
    where = str(path)
    if not isinstance(doc, dict) or doc.get("format") != ANSWERS_FORMAT or doc.get("format_version") != 1:
        raise TexmorphError(f"{where}: not a texmorph study answers file (format {ANSWERS_FORMAT!r}, version 1)")
    if doc.get("study_sha256") != sha:
        raise TexmorphError(
            f"{where}: answers to another study (study_sha256 {str(doc.get('study_sha256'))[:16]}...; "
            f"this study.json is {sha[:16]}...)"
        )
    pid = doc.get("participant")
    if not isinstance(pid, str) or not pid.strip() or len(pid) > 200:
        raise TexmorphError(f"{where}: 'participant' must be a non-empty id of at most 200 characters")
    crit = [c["id"] for c in study["criteria"]]
    trials = {t["id"]: t for t in study["trials"]}
    checks = {c["id"]: c for c in study["checks"]}
    alias = {v["alias"]: k for k, v in study["systems"].items()}
    alias["frozen"] = "frozen"
    answers = doc.get("answers")
    if not isinstance(answers, list) or len(answers) > 10 * (len(trials) + len(checks)) + 10:
        raise TexmorphError(f"{where}: 'answers' must be a list of at most one entry per trial")
    seen: set[tuple[str, str]] = set()
    out = []
    for i, a in enumerate(answers):
        at = f"{where}: answers[{i}]"
        if not isinstance(a, dict):
            raise TexmorphError(f"{at}: expected an object")
        kind, tid, left, right, choices = a.get("kind"), a.get("trial"), a.get("left"), a.get("right"), a.get("choices")
        if kind not in ("trial", "repeat", "check"):
            raise TexmorphError(f"{at}: kind {kind!r}; expected trial, repeat or check")
        if kind == "check":
            if tid not in checks:
                raise TexmorphError(f"{at}: unknown attention check {tid!r}")
            want = {checks[tid]["system"], "frozen"}
        else:
            if tid not in trials or (kind == "repeat" and tid not in study["repeats"]):
                raise TexmorphError(f"{at}: unknown {kind} {tid!r}")
            want = {trials[tid]["a"], trials[tid]["b"]}
        if not isinstance(left, str) or not isinstance(right, str) or left not in alias or right not in alias:
            raise TexmorphError(
                f"{at}: sides {left!r} / {right!r} are not the study's (aliases s1, s2, ... or 'frozen')"
            )
        left, right = alias[left], alias[right]
        if {left, right} != want or left == right:
            raise TexmorphError(f"{at}: sides {left!r} / {right!r}; trial {tid} shows {sorted(want)}")
        if (
            not isinstance(choices, dict)
            or set(choices) != set(crit)
            or any(v not in ("left", "right") for v in choices.values())
        ):
            raise TexmorphError(f"{at}: choices must answer each of {crit} with 'left' or 'right', got {choices!r}")
        if (kind, tid) in seen:
            raise TexmorphError(f"{at}: {kind} {tid} answered twice")
        seen.add((kind, tid))
        out.append(
            {
                "kind": kind,
                "trial": tid,
                "chosen": {c: left if choices[c] == "left" else right for c in crit},
                "other": {c: right if choices[c] == "left" else left for c in crit},
            }
        )
    return {"participant": pid.strip(), "answers": out, "file": where}


# ---------------------------------------------------------------------------- statistics


def bradley_terry(
    wins: np.ndarray, prior: float = PRIOR_WINS, iterations: int = 10_000, tol: float = 1e-10
) -> np.ndarray:
    """Bradley-Terry strengths ``[n]`` (summing to 1) from a win matrix ``wins[i, j]`` (times i was
    preferred to j), by Hunter's (2004) MM updates; ``prior`` virtual wins each way per compared pair.

        >>> bradley_terry(np.array([[0, 3], [1, 0]]), prior=0).round(3).tolist()
        [0.75, 0.25]
    """
    w = np.asarray(wins, dtype=np.float64)
    n = w.shape[0]
    if w.shape != (n, n):
        raise TexmorphError(f"bradley_terry: wins must be square, got shape {list(w.shape)}")
    games = w + w.T
    w = w + prior * (games > 0)
    games = w + w.T
    p = np.full(n, 1.0 / n)
    won = w.sum(1)
    for _ in range(iterations):
        denom = (games / np.maximum(p[:, None] + p[None, :], 1e-300)).sum(1)
        new = np.where(denom > 0, won / np.maximum(denom, 1e-300), p)
        new = new / new.sum() if new.sum() > 0 else np.full(n, 1.0 / n)
        if np.abs(new - p).max() < tol:
            p = new
            break
        p = new
    return p


def fleiss_kappa(counts: np.ndarray) -> tuple[float, float]:
    """(Fleiss' kappa, observed agreement) of ``counts[item, category]`` (raters per category), items
    with at least two raters; the raters per item may differ. (nan, nan) without such items.

        >>> fleiss_kappa(np.array([[3, 0], [0, 3]]))
        (1.0, 1.0)
    """
    c = np.asarray(counts, dtype=np.float64)
    c = c[c.sum(1) >= 2]
    if not len(c):
        return float("nan"), float("nan")
    n = c.sum(1)
    p_item = ((c * c).sum(1) - n) / (n * (n - 1))
    p_obs = float(p_item.mean())
    pj = c.sum(0) / n.sum()
    p_exp = float((pj * pj).sum())
    kappa = 1.0 if p_exp >= 1.0 else (p_obs - p_exp) / (1.0 - p_exp)
    return float(kappa), p_obs


def _participants(answers: Sequence[str | Path], study: Mapping[str, Any], sha: str) -> dict[str, dict[str, Any]]:
    """Every participant's checked answers, by participant id; one id with two files is refused."""
    parts: dict[str, dict[str, Any]] = {}
    for f in _answer_files(answers):
        p = _read_answers(f, study, sha)
        if p["participant"] in parts:
            raise TexmorphError(
                f"participant {p['participant']!r} answered twice ({parts[p['participant']]['file']} "
                f"and {f}); keep one file per participant"
            )
        parts[p["participant"]] = p
    return parts


def _wins(parts: Mapping[str, Mapping[str, Any]], pids: Sequence[str], c: str, index: Mapping[str, int]) -> np.ndarray:
    """``wins[i, j]``: how often the participants ``pids`` preferred system i to j on criterion ``c``, over
    the first presentations (repeats measure consistency, checks attention)."""
    w = np.zeros((len(index), len(index)))
    for pid in pids:
        for a in parts[pid]["answers"]:
            if a["kind"] == "trial":
                w[index[a["chosen"][c]], index[a["other"][c]]] += 1
    return w


def _scores(
    parts: Mapping[str, Mapping[str, Any]], included: Sequence[str], c: str, index: Mapping[str, int], draws: list
) -> dict[str, dict[str, Any]]:
    """Each system's Bradley-Terry score on criterion ``c``, its 95 % interval over the bootstrap ``draws``
    of the participants, its wins and comparisons."""
    w = _wins(parts, included, c, index)
    p = bradley_terry(w)
    boot = np.array([bradley_terry(_wins(parts, [included[i] for i in d], c, index)) for d in draws]) if draws else None
    out = {}
    for k, i in index.items():
        games = float(w[i].sum() + w[:, i].sum())
        lo, hi = np.percentile(boot[:, i], [2.5, 97.5]).tolist() if boot is not None else [None, None]
        out[k] = {
            "score": float(p[i]),
            "ci95": [lo, hi],
            "wins": float(w[i].sum()),
            "comparisons": games,
            "win_share": float(w[i].sum() / games) if games else None,
        }
    return out


def _agreement(parts: Mapping[str, Mapping[str, Any]], included: Sequence[str], c: str, trials: list) -> dict:
    """Fleiss' kappa of the participants on criterion ``c``, over the trials (first presentations)."""
    counts = []
    for t in trials:
        row = [0, 0]
        for pid in included:
            for a in parts[pid]["answers"]:
                if a["kind"] == "trial" and a["trial"] == t["id"]:
                    row[0 if a["chosen"][c] == t["a"] else 1] += 1
        counts.append(row)
    kappa, observed = fleiss_kappa(np.array(counts))
    return {
        "fleiss_kappa": None if math.isnan(kappa) else kappa,
        "observed": None if math.isnan(observed) else observed,
        "items": int(sum(1 for r in counts if sum(r) >= 2)),
    }


def _consistency(parts: Mapping[str, Mapping[str, Any]], included: Sequence[str], c: str) -> dict[str, Any]:
    """How often a repeated trial (sides swapped) was answered as its first presentation, on criterion ``c``."""
    same = total = 0
    for pid in included:
        first = {a["trial"]: a["chosen"][c] for a in parts[pid]["answers"] if a["kind"] == "trial"}
        for a in parts[pid]["answers"]:
            if a["kind"] == "repeat" and a["trial"] in first:
                total += 1
                same += first[a["trial"]] == a["chosen"][c]
    return {"same": same, "repeats": total, "share": same / total if total else None}


def score_answers(
    answers: Sequence[str | Path],
    study_path: str | Path,
    bootstrap: int = 1000,
    max_failed_checks: int = 0,
    seed: int = 0,
) -> dict[str, Any]:
    """The study's results (docs/study.md, "Results"): per criterion, each method's Bradley-Terry score
    with a 95 % bootstrap interval over participants, its wins; Fleiss' kappa; the share of failed
    attention checks; the consistency of repeated trials."""
    from texmorph import __version__

    study, sha = _load_study(Path(study_path))
    if not 0 <= int(bootstrap) <= 100_000:
        raise TexmorphError(f"--bootstrap must be between 0 and 100000, got {bootstrap}")
    if int(max_failed_checks) < 0:
        raise TexmorphError(f"--max-failed-checks must be >= 0, got {max_failed_checks}")
    parts = _participants(answers, study, sha)
    crit = [c["id"] for c in study["criteria"]]
    index = {k: i for i, k in enumerate(sorted(study["systems"]))}
    failed = {
        pid: sum(1 for a in p["answers"] if a["kind"] == "check" and "frozen" in a["chosen"].values())
        for pid, p in parts.items()
    }
    n_checks = sum(1 for p in parts.values() for a in p["answers"] if a["kind"] == "check")
    included = sorted(pid for pid in parts if failed[pid] <= max_failed_checks)
    if not included:
        raise TexmorphError(
            f"every participant failed more than {max_failed_checks} attention check(s) "
            f"({', '.join(f'{k}: {v}' for k, v in sorted(failed.items()))}); nothing to score"
        )
    rng = np.random.default_rng(seed)
    draws = [rng.choice(len(included), len(included), replace=True) for _ in range(int(bootstrap))]
    return {
        "format": RESULTS_FORMAT,
        "format_version": 1,
        "texmorph_version": __version__,
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "study": {"id": study.get("id"), "sha256": sha, "title": study.get("title")},
        "criteria": crit,
        "systems": study["systems"],
        "participants": {
            "total": len(parts),
            "included": included,
            "excluded": sorted(set(parts) - set(included)),
            "failed_checks": failed,
            "max_failed_checks": int(max_failed_checks),
        },
        "attention": {
            "checks": n_checks,
            "failed": int(sum(failed.values())),
            "share_failed": sum(failed.values()) / n_checks if n_checks else None,
        },
        "scores": {c: _scores(parts, included, c, index, draws) for c in crit},
        "agreement": {c: _agreement(parts, included, c, study["trials"]) for c in crit},
        "consistency": {c: _consistency(parts, included, c) for c in crit},
        "model": {
            "name": "bradley-terry",
            "fit": "MM (Hunter 2004)",
            "prior_wins": PRIOR_WINS,
            "bootstrap": int(bootstrap),
            "seed": seed,
            "normalised": "scores sum to 1 per criterion",
        },
    }


def write_study_results(res: Mapping[str, Any], path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    return path


def format_scores(res: Mapping[str, Any]) -> str:
    """The scores as a text table, one row per method, one column per criterion (score [95 % CI])."""
    crit = res["criteria"]
    names = {k: str(v.get("name") or k) for k, v in res["systems"].items()}
    head = ["method"] + crit
    lines = []
    for k in sorted(names, key=lambda k: -res["scores"][crit[-1]][k]["score"]):
        cells = [names[k]]
        for c in crit:
            s = res["scores"][c][k]
            ci = s["ci95"]
            cells.append(f"{s['score']:.2f}" + (f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci[0] is not None else ""))
        lines.append(cells)
    widths = [max(len(r[i]) for r in [head] + lines) for i in range(len(head))]
    fmt = lambda r: "  ".join(x.ljust(w) for x, w in zip(r, widths)).rstrip()  # noqa: E731
    p = res["participants"]
    att = res["attention"]
    out = [fmt(head), fmt(["-" * w for w in widths])] + [fmt(r) for r in lines]
    out.append("")
    out.append(
        f"participants: {len(p['included'])} scored of {p['total']} (left out for failed attention checks: "
        f"{', '.join(p['excluded']) or 'none'}); attention checks failed: {att['failed']} of {att['checks']}"
    )
    out.append(
        "agreement (Fleiss' kappa): "
        + ", ".join(
            f"{c} {a['fleiss_kappa']:.2f}" if a["fleiss_kappa"] is not None else f"{c} -"
            for c, a in res["agreement"].items()
        )
    )
    out.append(
        "consistency (repeated trials answered alike): "
        + ", ".join(
            f"{c} {v['share']:.2f}" if v["share"] is not None else f"{c} -" for c, v in res["consistency"].items()
        )
    )
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------------- joining the leaderboard


def load_study_results(path: str | Path) -> dict[str, Any]:
    """A results file of ``texmorph study-score``, checked enough to be joined to a table."""
    path = Path(path)
    doc = _load_json(path, 64 << 20, "study results")
    if not isinstance(doc, dict) or doc.get("format") != RESULTS_FORMAT or doc.get("format_version") != 1:
        raise TexmorphError(
            f"{path}: not texmorph study results (format {RESULTS_FORMAT!r}, version 1; "
            "written by texmorph study-score)"
        )
    crit, systems, scores = doc.get("criteria"), doc.get("systems"), doc.get("scores")
    if (
        not isinstance(crit, list)
        or not all(c in CRITERIA for c in crit)
        or not isinstance(systems, dict)
        or not isinstance(scores, dict)
    ):
        raise TexmorphError(f"{path}: study results without valid criteria, systems and scores")
    for c in crit:
        for k in systems:
            v = ((scores.get(c) or {}).get(k) or {}).get("score")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= float(v) <= 1.0:
                raise TexmorphError(f"{path}: score of {k!r} on {c!r} must be a number in [0, 1], got {v!r}")
    return doc
