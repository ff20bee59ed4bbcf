"""Finding and reading results files (layout: docs/formats.md, "Results"), and submission
bundles, whose results are never taken on trust: :func:`read_bundle` checks a bundle and
re-scores its frames (docs/leaderboard.md, "Submissions")."""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping

from texmorph.errors import ID_PATTERN, TexmorphError
from texmorph.results import READ_FORMAT_VERSION, RESULTS_FORMAT, NotResultsError, read_results

__all__ = [
    "collect",
    "collect_many",
    "collect_with_bundles",
    "read_bundle",
    "load_splits",
    "RefusedSubmission",
    "LeaderboardWarning",
    "RESULTS_FORMAT",
    "RESULTS_FORMAT_VERSION",
    "RESULTS_NAME",
    "RESCORE_TOLERANCE",
]

RESULTS_NAME = "results.json"
#: What `texmorph score BUNDLE` writes beside a bundle: ``<bundle>.results.json``.
RESULTS_SUFFIX = ".results.json"
#: Recorded and re-scored values of a bundle may differ by this much (relative) before the
#: bundle is refused (other library builds move the last digits; the row shows the re-scored ones).
RESCORE_TOLERANCE = 0.01
#: The newest results format read (texmorph.results.READ_FORMAT_VERSION: the format is the core's, and so
#: is its reader; 2 is a multi-seed run's, texmorph eval --seeds; docs/formats.md).
RESULTS_FORMAT_VERSION = READ_FORMAT_VERSION


class LeaderboardWarning(UserWarning):
    """A results file was skipped, or rows cannot be compared honestly."""


class RefusedSubmission(TexmorphError):
    """A submission bundle whose results cannot be trusted; the message names it and says why."""


def collect(root: str | Path) -> list[dict[str, Any]]:
    """Read every ``results.json`` (and ``<bundle>.results.json``, as `texmorph score BUNDLE`
    writes it) below ``root`` (recursively, in path order).

    Files whose ``"format"`` is not ``"texmorph-results"`` are skipped with a
    :class:`LeaderboardWarning`; unreadable JSON, a newer ``format_version`` or a missing
    required key raise :class:`~texmorph.errors.TexmorphError` naming the file. Each
    returned dict is the file's content plus ``"_path"`` (where it was read from).
    ``root`` may also be a single results file. Method, split and pair ids must be ids (they
    name pages and files of the site), or the file is refused.

        >>> collect("runs/")  # doctest: +SKIP
        [{'format': 'texmorph-results', 'method': {'id': 'crossfade', ...}, ..., '_path': '...'}]
    """
    root = Path(root)
    from texmorph.bundle import is_bundle

    if is_bundle(root):
        raise TexmorphError(
            f"{root} is a submission bundle: its results are re-scored from its frames, through "
            "collect_with_bundles() or render_leaderboard() (texmorph leaderboard / site)"
        )
    if root.is_file():
        paths = [root]
    elif root.is_dir():
        paths = sorted(set(root.rglob(RESULTS_NAME)) | set(root.rglob("*" + RESULTS_SUFFIX)))
    else:
        raise TexmorphError(f"results directory {str(root)!r} does not exist")
    out = []
    for path in paths:
        res = _read(path)
        if res is not None:
            out.append(res)
    return out


def collect_many(roots: "str | Path | list[str | Path] | tuple[str | Path, ...]") -> list[dict[str, Any]]:
    """:func:`collect` over several folders and results files; a file reached through two of
    them counts once (compared by resolved path)."""
    roots = [roots] if isinstance(roots, (str, Path)) else list(roots)
    seen: set[str] = set()
    out = []
    for root in roots:
        for res in collect(root):
            key = str(Path(res["_path"]).resolve())
            if key not in seen:
                seen.add(key)
                out.append(res)
    return out


def _read(path: Path) -> dict[str, Any] | None:
    """A results file (:func:`texmorph.results.read_results`, the one reader of the format), or None with a
    :class:`LeaderboardWarning` for JSON of another format (a folder of runs may hold such files)."""
    try:
        return read_results(path)
    except NotResultsError as e:
        warnings.warn(_skipping(e), LeaderboardWarning, stacklevel=3)
        return None


def _skipping(e: NotResultsError) -> str:
    return f"skipping {e.path!r}: its format is {e.found!r}, expected {RESULTS_FORMAT!r}"


def collect_with_bundles(
    roots: "list[str | Path] | tuple[str | Path, ...]",
    work: str | Path,
    splits: dict[str, Any] | None = None,
    data_dir: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[dict[str, Any]], list[str]]:
    """:func:`collect_many` over the folders and results files of ``roots``, and
    :func:`read_bundle` over its bundles; returns ``(results, why each refused bundle was)``.
    ``splits`` (id -> loaded split, as :func:`load_splits` gives them) is where bundles find
    their split first; the splits found in the data folder are added to it.

    ``work`` is a folder the caller owns: each bundle is extracted into
    ``work/<first 16 hex of the bundle's sha256>`` (named by content, so two bundles never
    share a folder), replacing what is there; a refused bundle's folder is removed. A refused
    bundle is also a :class:`LeaderboardWarning` (or a ``progress`` line, when given).
    """
    import shutil

    from texmorph.bundle import is_bundle
    from texmorph.hashing import file_sha256

    roots = list(roots)
    results = collect_many([r for r in roots if not is_bundle(r)])
    bundles = [Path(r) for r in roots if is_bundle(r)]
    refused: list[str] = []
    if not bundles:
        return results, refused
    given = splits if splits is not None else {}
    seen: set[str] = set()
    for bundle in bundles:
        sha = file_sha256(bundle)
        if sha in seen:
            continue
        seen.add(sha)
        dest = Path(work) / sha[:16]
        if dest.is_symlink() or dest.is_file():
            raise TexmorphError(f"{dest} is a link or a file where texmorph extracts bundles; remove it")
        shutil.rmtree(dest, ignore_errors=True)
        if progress:
            progress(f"bundle {bundle}: checking and re-scoring its frames")
        try:
            results.append(read_bundle(bundle, dest, given, data_dir))
        except RefusedSubmission as e:
            shutil.rmtree(dest, ignore_errors=True)
            refused.append(str(e))
            if progress:  # the command line says it once, through its progress lines
                progress(str(e))
            else:
                warnings.warn(str(e), LeaderboardWarning, stacklevel=2)
    return results, refused


def load_splits(
    splits: "list[str | Path] | tuple[str | Path, ...]" = (), data_dir: str | Path | None = None
) -> dict[str, Any]:
    """The splits named (folders or ids, never built here), by id, each verified against its sha256."""
    from texmorph.splits import data_dir as default_data_dir
    from texmorph.splits import load_split, verify_split

    out = {}
    for sp in splits:
        loaded = load_split(str(sp), default_data_dir(data_dir), build=False)
        verify_split(loaded.root)
        out[loaded.id] = loaded
    return out


def _refuse(bundle: Path, why: str) -> RefusedSubmission:
    return RefusedSubmission(f"submission {str(bundle)!r} refused: {why}")


def _bundle_split(bundle: Path, splits: dict[str, Any] | None, data_dir: str | Path | None) -> Any:
    """The split a bundle's manifest names, from ``splits`` or else the data folder (then added to ``splits``)."""
    from texmorph.bundle import read_manifest

    try:
        manifest = read_manifest(bundle)
    except TexmorphError as e:
        raise _refuse(bundle, str(e)) from None
    card = manifest.get("card") if isinstance(manifest.get("card"), dict) else {}
    sid = card.get("split")
    if not isinstance(sid, str) or not ID_PATTERN.match(sid):
        raise _refuse(bundle, f"its manifest names no split (card.split is {sid!r:.40})")
    split = (splits or {}).get(sid)
    if split is None:
        try:
            split = load_splits([sid], data_dir)[sid]
        except TexmorphError as e:
            raise _refuse(
                bundle, f"its frames cannot be re-scored here: {e} (or name the split's folder with --split)"
            ) from None
        if splits is not None:
            splits[sid] = split
    return split


def _recorded(bundle: Path, pred: Path) -> dict[str, Any] | None:
    """The results a bundle records (None when it has none), refused when they cannot be read or are not
    of its frames (their ``predictions_sha256``)."""
    from texmorph.scoring import predictions_sha256

    if not (pred / RESULTS_NAME).is_file():
        return None
    try:
        recorded = read_results(pred / RESULTS_NAME)
    except NotResultsError as e:
        raise _refuse(bundle, f"its results.json cannot be read: {_skipping(e)}") from None
    except TexmorphError as e:
        raise _refuse(bundle, f"its results.json cannot be read: {e}") from None
    actual = predictions_sha256(pred)
    if recorded.get("predictions_sha256") != actual:
        raise _refuse(
            bundle,
            f"its results.json records predictions_sha256 {str(recorded.get('predictions_sha256'))[:16]!r}"
            f", but its frames hash to {actual[:16]!r}: the results are not of these frames",
        )
    return recorded


def _rescored_ids(bundle: Path, recorded: Mapping[str, Any] | None, known: Mapping[str, Any]) -> tuple[list, list]:
    """(the metrics to re-score: those its results record that are registered here, all of them when it
    records none; those left out, warned about)."""
    ids = [m for m in recorded["metrics"] if m in known] if recorded else list(known)
    dropped = sorted(m for m in (recorded or {}).get("metrics", {}) if m not in known)
    if dropped:
        warnings.warn(
            f"{bundle}: metric(s) {', '.join(dropped)} of its results are not registered here; they are "
            "not re-scored and not shown",
            LeaderboardWarning,
            stacklevel=3,
        )
    if not ids:
        raise _refuse(bundle, "none of the metrics its results record is registered here, so none can be re-scored")
    return ids, dropped


def _check_recorded(bundle: Path, recorded: Mapping[str, Any], doc: Mapping[str, Any], split: Any) -> None:
    """Refuse a bundle whose recorded values its frames do not give; warn when it was scored on another build
    of the split."""
    lies = _disagreements(recorded, doc)
    if lies:
        raise _refuse(
            bundle,
            f"{len(lies)} recorded value(s) differ from its frames re-scored here (more than "
            f"{RESCORE_TOLERANCE:.0%}): " + "; ".join(lies[:5]) + (" ..." if len(lies) > 5 else ""),
        )
    sha = str(recorded["split"].get("sha256", ""))
    if sha and sha != split.sha256:
        warnings.warn(
            f"{bundle}: it was scored on split {split.id!r} with sha256 {sha[:12]}, another build than the "
            f"one here ({split.sha256[:12]}); its row is re-scored on the one here",
            LeaderboardWarning,
            stacklevel=3,
        )


def read_bundle(
    bundle: str | Path,
    dest: str | Path,
    splits: dict[str, Any] | None = None,
    data_dir: str | Path | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> dict[str, Any]:
    """The results of a submission bundle, re-scored here from its frames; raises
    :class:`RefusedSubmission` (naming the bundle, saying why) when it cannot be trusted.

    The split the bundle was made for must be available (``splits``, else built in the data
    folder, then added to ``splits``; it is never built here) and intact. The bundle is extracted into ``dest`` within
    what that split can need (:func:`texmorph.bundle.split_limits`; every file checked against
    the manifest), validated, and scored with the code `texmorph score` uses, with the metrics
    its own results record (all registered ones when it has none). It is refused when its
    recorded ``predictions_sha256`` does not match its frames, or when a recorded value of a
    metric of the same version on the same split differs from the re-scored one by more than
    :data:`RESCORE_TOLERANCE`. The returned document is the re-scored one, plus ``"rescored"``
    (what was checked), ``"_path"`` (the bundle) and ``"_pred"`` (the extracted predictions).
    """
    from texmorph import __version__
    from texmorph.bundle import extract, split_limits
    from texmorph.hashing import file_sha256
    from texmorph.registry import registry
    from texmorph.scorefolder import score_folder
    from texmorph.validate import SubmissionError

    bundle, dest = Path(bundle), Path(dest)
    split = _bundle_split(bundle, splits, data_dir)
    try:
        pred, _ = extract(bundle, dest, **split_limits(split))
    except TexmorphError as e:
        raise _refuse(bundle, str(e).removeprefix(f"{bundle}: ").removeprefix("refused, ")) from None
    recorded = _recorded(bundle, pred)
    ids, dropped = _rescored_ids(bundle, recorded, registry.metrics.all())
    try:
        scored = score_folder(pred, split, registry.metric_specs(ids), None, None, progress=progress, shown=bundle)
    except SubmissionError as e:
        raise _refuse(bundle, str(e)) from None
    doc = scored.results
    if recorded is not None:
        _check_recorded(bundle, recorded, doc, split)
    doc["rescored"] = {
        "bundle": bundle.name,
        "bundle_sha256": file_sha256(bundle),
        "texmorph_version": __version__,
        "recorded_results": recorded is not None,
        "not_rescored": dropped,
        "recorded_split_sha256": str(recorded["split"].get("sha256", "")) if recorded else "",
    }
    doc["_path"], doc["_pred"] = str(bundle), str(pred)
    return doc


def _disagreements(recorded: Mapping[str, Any], doc: Mapping[str, Any]) -> list[str]:
    """Where a bundle's recorded values differ from the re-scored ones: only metrics of the same
    version, and only on the same split contents (another build gives other numbers honestly)."""
    if str(recorded["split"].get("sha256", "")) != str(doc["split"]["sha256"]):
        return []
    same = [
        m
        for m, rec in doc["metrics"].items()
        if isinstance(recorded["metrics"].get(m), Mapping) and recorded["metrics"][m].get("version") == rec["version"]
    ]
    out = []

    def compare(where: str, rec: Mapping[str, Any], new: Mapping[str, Any]) -> None:
        for m in same:
            r, v = rec.get(m), new.get(m)
            if not isinstance(r, (int, float)) or isinstance(r, bool):
                continue
            if not isinstance(v, (int, float)):
                out.append(f"{where} {m}: recorded {r:.6g}, not computable from the frames")
            elif not math.isclose(r, v, rel_tol=RESCORE_TOLERANCE, abs_tol=1e-6):
                out.append(f"{where} {m}: recorded {r:.6g}, re-scored {v:.6g}")

    compare("aggregate", recorded["aggregate"], doc["aggregate"])
    for pid, vals in doc["per_pair"].items():
        rec = recorded["per_pair"].get(pid)
        if isinstance(rec, Mapping) and "error" not in vals:
            compare(pid, rec, vals)
    return out
