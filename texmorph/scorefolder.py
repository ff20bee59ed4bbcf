"""The scoring tail of `texmorph eval` and all of `texmorph score`: a predictions folder validated, scored,
its results written, its contact sheets and animations drawn. Both commands call :func:`score_folder`, so
`score` runs the code `eval` uses by construction; what `eval` knows of its own run and a folder does
not say (the failed and skipped pairs, each pair's peak memory and device, the config, the score cache)
comes in as a :class:`RunFacts`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from .metric import MetricSpec, PairCost
from .results import build_results, write_results
from .scoring import ProgressFn, ScoreCache, predictions_sha256, score_predictions
from .sheets import write_animations, write_sheets
from .splits import check_unchanged, verify_split
from .types import Split
from .validate import SubmissionError, ValidationReport, validate_predictions

__all__ = ["score_folder", "RunFacts", "Scored"]


@dataclass(frozen=True)
class RunFacts:
    """What `eval` knows of the run that wrote a predictions folder."""

    pairs: list[str]  # every pair asked for: finished, failed or skipped
    ok: list[str]  # the pairs that finished (the ones validated, scored and drawn)
    costs: Mapping[str, PairCost]  # of the finished pairs: seconds, peak memory, device
    errors: Mapping[str, str]  # pairs whose method failed: the error
    skipped: Mapping[str, str]  # pairs the method cannot take: why
    manifest: Mapping[str, Any]  # the predictions.json the run wrote
    config: Mapping[str, Any]  # the method's config, as run.json holds it
    reports: Mapping[str, Any]  # the method's own report per pair (its ``summary()``), where it gives one
    cache: ScoreCache  # the run folder's per-pair scores, reused when frames and metric versions match
    digests: Mapping[str, str]  # the split's files' sha256 when the run started: unchanged, or nothing is scored


@dataclass(frozen=True)
class Scored:
    """What :func:`score_folder` made: the results document, the validation report (its warnings), how the
    results file was written, the contact sheets, and the pairs that failed."""

    results: dict[str, Any]
    report: ValidationReport
    write_status: str
    sheets: list[Path]
    failed: list[str]


def score_folder(
    pred: str | Path,
    split: Split,
    metrics: list[MetricSpec],
    results_path: Path | None,
    sheets: Path | None,
    run: RunFacts | None = None,
    overwrite: bool = False,
    keep_previous: bool = False,
    progress: ProgressFn | None = None,
    shown: str | Path | None = None,
) -> Scored:
    """Validate ``pred`` against ``split``, score it with ``metrics``, write the results to ``results_path``
    (None: not written; ``overwrite`` and ``keep_previous`` as :func:`texmorph.results.write_results`
    takes them) and the contact sheets and animations of its finished pairs into ``sheets`` (None: none drawn,
    as the leaderboard re-scores a bundle).

    Without ``run`` (`score`: a third party's folder) the split's files are verified first and every pair
    of the manifest is validated; with it (`eval`) the pairs that finished are, and the ground truth is
    checked unchanged since the run started. Raises :class:`~texmorph.validate.SubmissionError` listing
    every problem; ``shown`` is the name its messages give the submission (a bundle, not the temporary
    folder it was extracted into).
    """
    pred = Path(pred)
    if run is None:
        verify_split(split.root)  # ground truth that changed since it was built would give other scores
    rep = validate_predictions(pred, split, pairs=run.ok if run is not None else None)
    if shown is not None:
        rep.root = Path(shown)
    if not rep.ok:
        raise SubmissionError(rep)
    if run is not None:
        check_unchanged(split.root, run.digests, run.ok)
    bg = rep.manifest.get("background")
    score = score_predictions(
        pred,
        split,
        metrics,
        pairs=run.pairs if run is not None else None,
        frame_background=(float(bg[0]), float(bg[1]), float(bg[2])) if bg else None,
        costs=run.costs if run is not None else _submitted_costs(rep.manifest),
        errors=run.errors if run is not None else None,
        skipped=run.skipped if run is not None else None,
        cache=run.cache if run is not None else None,
        progress=progress,
    )
    doc = _results(split, rep, score, pred, run)
    if results_path is None:
        status = "not written"
    else:
        status = write_results(results_path, doc, overwrite=overwrite, keep_previous=keep_previous)
    ok = (
        run.ok
        if run is not None
        else [p for p, v in doc["per_pair"].items() if "error" not in v and "skipped" not in v]
    )
    drawn: list[Path] = []
    if sheets is not None:
        drawn = write_sheets(pred, split, ok, sheets)
        write_animations(pred, split, ok, sheets)  # <pair>.webp / .mp4 beside each contact sheet
    return Scored(doc, rep, status, drawn, score.failed)


def _submitted_costs(manifest: Mapping[str, Any]) -> dict[str, PairCost]:
    """A submission's cost per pair: the seconds its manifest states (peak memory and device unknown)."""
    return {p: PairCost(seconds=float(s)) for p, s in manifest.get("seconds_per_pair", {}).items()}


def _results(split: Split, rep: ValidationReport, score: Any, pred: Path, run: RunFacts | None) -> dict[str, Any]:
    """The results document: a run's with its config, devices and the method's reports; a submission's
    with its manifest as validated and its device unknown."""
    if run is None:
        return build_results(split, rep.manifest, score, predictions_sha256(pred), device="unknown (submitted)")
    devices = sorted({c.device for c in run.costs.values() if c.device}) or ["cpu"]
    return build_results(
        split,
        run.manifest,
        score,
        predictions_sha256(pred),
        config=run.config,
        device=", ".join(devices),
        extra={"method_reports": dict(run.reports)} if run.reports else None,
    )
