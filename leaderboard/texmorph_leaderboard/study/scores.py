"""``texmorph study-score``: Bradley-Terry scores per method and criterion from a study's answers, with
bootstrap intervals over participants, agreement between them and consistency within them (docs/study.md,
"Results"), and the results file the leaderboard joins as User columns."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from texmorph.errors import TexmorphError

from .answers import answer_files, load_study, read_answers
from .common import CRITERIA, PRIOR_WINS, RESULTS_FORMAT, load_json

__all__ = [
    "bradley_terry",
    "fleiss_kappa",
    "score_answers",
    "write_study_results",
    "format_scores",
    "load_study_results",
]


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
    for f in answer_files(answers):
        p = read_answers(f, study, sha)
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

    study, sha = load_study(Path(study_path))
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


def load_study_results(path: str | Path) -> dict[str, Any]:
    """A results file of ``texmorph study-score``, checked enough to be joined to a table."""
    path = Path(path)
    doc = load_json(path, 64 << 20, "study results")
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
