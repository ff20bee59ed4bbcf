"""Self-describing results files (formats.md, "Results") and their provenance."""

from __future__ import annotations

import datetime as _dt
import json
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any, Mapping

from . import __version__
from .errors import ID_PATTERN, TexmorphError
from .imageio import atomic_write_bytes
from .scoring import ScoreResult
from .types import Split

__all__ = [
    "RESULTS_FORMAT",
    "RESULTS_FORMAT_VERSION",
    "READ_FORMAT_VERSION",
    "REQUIRED_KEYS",
    "SEEDS_FORMAT_VERSION",
    "build_results",
    "combine_seeds",
    "write_results",
    "read_results",
    "NotResultsError",
    "git_hash",
    "environment",
    "ResultsExistError",
]

#: What a results file's ``format`` says.
RESULTS_FORMAT = "texmorph-results"
#: The format of a results file of one run.
RESULTS_FORMAT_VERSION = 1
#: The format of the results file of a multi-seed run (``texmorph eval --seeds``): ``per_pair`` holds the
#: means over the seeds, ``per_seed`` each seed's own values (formats.md); a reader of format 1 must not
#: take its ``per_pair`` for one run's.
SEEDS_FORMAT_VERSION = 2
#: The newest format this texmorph reads.
READ_FORMAT_VERSION = SEEDS_FORMAT_VERSION
#: Keys a results file must have (what a table row reads).
REQUIRED_KEYS = ("split", "method", "track", "metrics", "aggregate", "per_pair")


class ResultsExistError(TexmorphError):
    pass


def git_hash() -> str:
    """The commit of the texmorph checkout (with '+dirty' if modified), or 'unknown'."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
        )
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return ""


def environment(device: str = "cpu") -> dict[str, str]:
    """Versions that can change a number, read from package metadata (nothing is imported)."""
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "numpy": _version("numpy"),
        "torch": _version("torch"),
        "mitsuba": _version("mitsuba"),
        "opencv": _version("opencv-contrib-python-headless") or _version("opencv-python"),
        "scikit-image": _version("scikit-image"),
        "colour-science": _version("colour-science"),
        "device": device,
    }


def build_results(
    split: Split,
    manifest: Mapping[str, Any],
    score: ScoreResult,
    predictions_sha: str,
    config: Mapping[str, Any] | None = None,
    device: str = "cpu",
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    method = dict(manifest.get("method", {}))
    if config is not None:
        method["config"] = dict(config)
    method.setdefault("config", {})
    doc: dict[str, Any] = {
        "format": RESULTS_FORMAT,
        "format_version": RESULTS_FORMAT_VERSION,
        "texmorph_version": __version__,
        "git_hash": git_hash(),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "split": {"id": split.id, "version": split.version, "sha256": split.sha256},
        "method": method,
        "track": manifest.get("track", ""),
        "hardware": manifest.get("hardware", ""),
        "predictions_sha256": predictions_sha,
        "metrics": {s.id: s.record() for s in score.specs},
        "aggregate": score.aggregate,
        "aggregate_by": score.aggregate_by,
        "pairs_total": len(score.per_pair),
        "pairs_failed": score.failed,
        "per_pair": score.per_pair,
        "env": environment(device),
    }
    if extra:
        doc.update(extra)
    return doc


def _seed_mean(entries: Mapping[str, Mapping[str, Any]], how: Mapping[str, str]) -> dict[str, Any]:
    """One pair's values over its scored seeds: each number's mean (the minimum for ``aggregation="min"``
    metrics, which must hold everywhere), and how many seeds it is over."""
    keys: list[str] = []
    for e in entries.values():
        keys += [k for k, v in e.items() if k not in keys and isinstance(v, (int, float)) and not isinstance(v, bool)]
    out: dict[str, Any] = {}
    for k in keys:
        vals = [
            float(e[k])
            for e in entries.values()
            if isinstance(e.get(k), (int, float)) and not isinstance(e.get(k), bool)
        ]
        out[k] = min(vals) if how.get(k) == "min" else sum(vals) / len(vals)
    out["seeds"] = len(entries)
    return out


def _seed_pairs(
    runs: Mapping[str, Mapping[str, Any]], seeds: list[str], how: Mapping[str, str]
) -> tuple[dict[str, Any], list[str]]:
    """(``per_pair`` of a multi-seed run, its pairs in order): each pair's mean over the seeds that scored it,
    with the seeds that failed it, or the errors of all of them, or why it was skipped."""
    order = list(runs[seeds[0]].get("per_pair") or {})
    for run in runs.values():
        order += [p for p in run.get("per_pair") or {} if p not in order]
    per_pair: dict[str, Any] = {}
    for pid in order:
        entries = {sd: runs[sd]["per_pair"][pid] for sd in seeds if pid in (runs[sd].get("per_pair") or {})}
        ok = {sd: e for sd, e in entries.items() if "error" not in e and "skipped" not in e}
        errors = {sd: str(e["error"]) for sd, e in entries.items() if "error" in e}
        if ok:
            per_pair[pid] = _seed_mean(ok, how)
            if errors:
                per_pair[pid]["failed_seeds"] = errors
        elif errors:
            per_pair[pid] = {"error": "; ".join(f"seed {sd}: {e}" for sd, e in errors.items())}
        else:
            per_pair[pid] = {"skipped": next(str(e["skipped"]) for e in entries.values())}
    return per_pair, order


def _per_seed(runs: Mapping[str, Mapping[str, Any]], folders: Mapping[str, str]) -> dict[str, Any]:
    """Each seed's own record in a multi-seed results document: its folder, hash, failures and values."""
    return {
        sd: {
            "folder": folders[sd],
            "predictions_sha256": run.get("predictions_sha256", ""),
            "pairs_failed": list(run.get("pairs_failed") or []),
            "aggregate": run.get("aggregate") or {},
            "per_pair": run.get("per_pair") or {},
            **({"method_reports": run["method_reports"]} if run.get("method_reports") else {}),
        }
        for sd, run in runs.items()
    }


def _intervals(doc: Mapping[str, Any], specs: list[Any]) -> dict[str, Any]:
    """The ``ci`` record: the 95 % interval of each mean aggregate (not of minima or figures of the pair)."""
    from .stats import CONFIDENCE, RESAMPLES, RNG_SEED, bootstrap_ci, cells

    intervals = {}
    for sp in specs:
        if sp.aggregation != "mean" or getattr(sp, "reference", False):
            continue
        ci = bootstrap_ci(cells(doc, sp.id))
        if ci is not None:
            intervals[sp.id] = [ci[0], ci[1]]
    return {
        "level": CONFIDENCE,
        "method": "percentile bootstrap over pairs, then seeds within each pair",
        "resamples": RESAMPLES,
        "rng_seed": RNG_SEED,
        "intervals": intervals,
    }


def combine_seeds(
    split: Split, runs: Mapping[str, Mapping[str, Any]], specs: list[Any], folders: Mapping[str, str]
) -> dict[str, Any]:
    """The one results document of a multi-seed run (format :data:`SEEDS_FORMAT_VERSION`, formats.md)
    from each seed's results document (``runs``: seed as text -> document, in seed order; ``folders``:
    seed -> its run folder, relative to the results file).

    ``per_pair[pair]`` is the pair's mean over the seeds that scored it (``seeds``: how many; a
    ``failed_seeds`` map when some failed; the error itself when every seed failed), ``aggregate`` the
    macro mean over pairs of those means (the minimum for ``aggregation="min"``), ``per_seed`` each
    seed's own ``per_pair`` and ``aggregate``, and ``ci`` the 95 % interval of each aggregate
    (:func:`texmorph.stats.bootstrap_ci`, over pairs x seeds).
    """
    import copy
    import hashlib

    from .scoring import aggregate, aggregate_by_group

    seeds = list(runs)
    first = runs[seeds[0]]
    per_pair, order = _seed_pairs(runs, seeds, {sp.id: sp.aggregation for sp in specs})
    method = copy.deepcopy(dict(first.get("method") or {}))
    config = dict(method.get("config") or {})
    config["seed"] = [int(sd) if sd.lstrip("-").isdigit() else sd for sd in seeds]
    method["config"] = config
    digest = hashlib.sha256("".join(f"{sd}:{runs[sd].get('predictions_sha256', '')}\n" for sd in seeds).encode())
    doc: dict[str, Any] = {k: copy.deepcopy(v) for k, v in first.items() if k not in ("method_reports",)}
    doc.update(
        {
            "format_version": SEEDS_FORMAT_VERSION,
            "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "git_hash": git_hash(),
            "method": method,
            "seeds": config["seed"],
            "predictions_sha256": digest.hexdigest(),
            "aggregate": aggregate(per_pair, specs),
            "aggregate_by": aggregate_by_group(per_pair, split, specs),
            "pairs_total": len(per_pair),
            "pairs_failed": [p for p in order if "error" in per_pair[p] or "failed_seeds" in per_pair[p]],
            "per_pair": per_pair,
            "per_seed": _per_seed(runs, folders),
        }
    )
    doc["ci"] = _intervals(doc, specs)
    return doc


def _same_science(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Equal up to when and where it was computed."""
    keys = ("split", "method", "track", "predictions_sha256", "metrics", "aggregate", "per_pair")
    return all(a.get(k) == b.get(k) for k in keys)


def _method_identity(doc: Mapping[str, Any]) -> Any:
    """The method record without its provenance (the installed package, how a program was run)."""
    method = doc.get("method")
    if not isinstance(method, Mapping):
        return method
    return {k: v for k, v in method.items() if k not in ("package", "provenance")}


def _same_run(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Results of one experiment: the same split, method, config, track and metric versions. Two
    such files differ only in which pairs had finished (a resumed or retried run), so the newer
    one replaces the older without keeping it."""
    return _method_identity(a) == _method_identity(b) and all(
        a.get(k) == b.get(k) for k in ("split", "track", "metrics")
    )


def write_results(
    path: str | Path, doc: Mapping[str, Any], overwrite: bool = False, keep_previous: bool = False
) -> str:
    """Write ``doc`` atomically. Returns 'written', 'unchanged', 'updated' or 'replaced (previous
    kept as ...)'.

    An existing file is never overwritten silently: with neither ``overwrite`` nor
    ``keep_previous`` it raises :class:`ResultsExistError`. With ``keep_previous`` an old file of
    the same experiment (split, method, config, metric versions: a resumed run, a retry of failed
    pairs) is replaced ('updated'); one whose science differs is renamed beside the new one, and
    the returned message says where.
    """
    path = Path(path)
    text = json.dumps(doc, indent=2, sort_keys=False, allow_nan=False) + "\n"
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            old = {}
        if not isinstance(old, dict):
            old = {}
        if _same_science(old, doc):
            return "unchanged"
        if keep_previous and _same_run(old, doc):
            atomic_write_bytes(path, text.encode())
            return "updated"
        if keep_previous:
            stamp = str(old.get("date", "")).replace(":", "").replace("-", "").replace("+", "_") or "old"
            prev = path.with_name(f"results.previous-{stamp}.json")
            n = 1
            while prev.exists():
                prev = path.with_name(f"results.previous-{stamp}-{n}.json")
                n += 1
            path.rename(prev)
            atomic_write_bytes(path, text.encode())
            return f"replaced (previous results kept as {prev.name})"
        if not overwrite:
            raise ResultsExistError(
                f"{path} already exists and differs from the new results; pass --overwrite to replace it, "
                "or --out to write elsewhere"
            )
    atomic_write_bytes(path, text.encode())
    return "written"


class NotResultsError(TexmorphError):
    """A JSON file that is not a texmorph results file (its ``format`` is another); a folder of results may
    hold such files, so readers of folders skip them."""

    def __init__(self, path: str | Path, found: Any):
        self.path, self.found = str(path), found
        super().__init__(
            f"{self.path!r} is not a texmorph results file: its format is {found!r}, expected {RESULTS_FORMAT!r}"
        )


def _load(path: Path) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
        return json.loads(text)
    except (OSError, UnicodeDecodeError) as e:
        raise TexmorphError(f"cannot read results file {str(path)!r}: {type(e).__name__}: {e}") from e
    except json.JSONDecodeError as e:
        raise TexmorphError(f"results file {str(path)!r} is not valid JSON: {e}") from e


def _check_version(path: Path, data: Mapping[str, Any]) -> None:
    version = data.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise TexmorphError(f"results file {str(path)!r}: format_version must be an integer, got {version!r}")
    if version > READ_FORMAT_VERSION:
        raise TexmorphError(
            f"results file {str(path)!r} has format_version {version}, newer than this texmorph reads "
            f"({READ_FORMAT_VERSION}); upgrade texmorph"
        )


def _check_layout(path: Path, data: Mapping[str, Any]) -> None:
    """The keys a table row reads, of the right types, and ids that can name pages and files."""
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise TexmorphError(f"results file {str(path)!r} lacks {missing}; required: {list(REQUIRED_KEYS)}")
    for key in ("split", "method", "metrics", "aggregate", "per_pair"):
        if not isinstance(data[key], dict):
            raise TexmorphError(
                f"results file {str(path)!r}: {key!r} must be a JSON object, got {type(data[key]).__name__}"
            )
    for key in ("split", "method"):
        if not isinstance(data[key].get("id"), str) or not ID_PATTERN.match(data[key]["id"]):
            raise TexmorphError(
                f"results file {str(path)!r}: {key}.id must be an id matching [a-z0-9][a-z0-9_-]*, "
                f"got {data[key].get('id')!r:.80}"
            )
    bad = [p for p in data["per_pair"] if not ID_PATTERN.match(p)]
    if bad:
        raise TexmorphError(
            f"results file {str(path)!r}: per_pair keys must be pair ids matching "
            f"[a-z0-9][a-z0-9_-]*, got {bad[0]!r:.80}" + (f" and {len(bad) - 1} more" if len(bad) > 1 else "")
        )


def read_results(path: str | Path) -> dict[str, Any]:
    """A results file (formats.md, "Results"), checked: the one reader of the format (the leaderboard's
    tables, site and bundles read through it).

    Raises :class:`NotResultsError` for JSON of another ``format``, and
    :class:`~texmorph.errors.TexmorphError` naming the file for unreadable JSON, a ``format_version``
    newer than :data:`READ_FORMAT_VERSION`, a missing required key (:data:`REQUIRED_KEYS`) or one of the
    wrong type, or a method, split or pair id that is not an id. Returns the file's content plus
    ``"_path"`` (where it was read from).
    """
    path = Path(path)
    data = _load(path)
    fmt = data.get("format") if isinstance(data, dict) else None
    if fmt != RESULTS_FORMAT:
        raise NotResultsError(path, fmt)
    _check_version(path, data)
    _check_layout(path, data)
    data["_path"] = str(path)
    return data
