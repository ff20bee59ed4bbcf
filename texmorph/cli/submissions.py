"""``texmorph score``, ``validate`` and ``pack``: predictions folders and bundles checked, scored and packed."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .common import (
    EXIT_BAD_INPUT,
    EXIT_OK,
    EXIT_PAIR_FAILED,
    csv_ids,
    data_dir_arg,
    load_split_shown,
    metric_specs,
    no_progress_arg,
    progress_bar,
    shows_progress,
)

__all__ = ["add_score", "cmd_score", "add_validate", "cmd_validate", "add_pack", "cmd_pack"]


def add_score(sub: Any) -> None:
    s = sub.add_parser("score", help="validate and score a predictions folder or bundle (same code as eval)")
    s.add_argument(
        "predictions",
        help="folder with predictions.json and <pair>/<camera>/<k>.png, or a bundle "
        "written by `texmorph pack` (.tar.gz)",
    )
    s.add_argument("--split", required=True)
    s.add_argument(
        "--out", help="results file (default: PREDICTIONS/results.json; for a bundle SUBMISSION.results.json beside it)"
    )
    s.add_argument("--overwrite", action="store_true", help="replace an existing, different results file")
    s.add_argument("--metrics", help="comma-separated metric ids (default: all registered)")
    data_dir_arg(s)
    no_progress_arg(s)


def add_validate(sub: Any) -> None:
    v = sub.add_parser("validate", help="check a predictions folder or bundle without scoring it")
    v.add_argument("predictions")
    v.add_argument("--split", required=True)
    data_dir_arg(v)
    no_progress_arg(v)


def add_pack(sub: Any) -> None:
    pk = sub.add_parser("pack", help="a submission bundle: predictions, sha256 manifest, method card, results")
    pk.add_argument("predictions", help="predictions folder (as `eval` writes it, or your own)")
    pk.add_argument("--out", required=True, help="SUBMISSION.tar.gz to write")
    pk.add_argument("--inputs-used", default="", help="what the method used, for the card (default: the track's)")


def _opened(predictions: str, stack: Any, split: Any) -> tuple[Path, dict | None]:
    """A predictions folder, or a bundle extracted (after its checks, within what ``split`` can
    need) into a temporary folder."""
    from ..bundle import extract, is_bundle, split_limits

    if not is_bundle(predictions):
        return Path(predictions), None
    import tempfile

    tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="texmorph-bundle-")))
    pred, manifest = extract(predictions, tmp / "bundle", **split_limits(split))
    print(f"bundle {predictions}: {len(manifest['files'])} files, all matching the manifest's sha256", file=sys.stderr)
    return pred, manifest


def cmd_validate(args: argparse.Namespace) -> int:
    import contextlib

    from ..validate import validate_predictions

    split = load_split_shown(args.split, args.data_dir, shows_progress(args))
    with contextlib.ExitStack() as stack:
        pred, manifest = _opened(args.predictions, stack, split)
        rep = validate_predictions(pred, split)
        if manifest is not None:
            rep.root = Path(args.predictions)  # the messages name the bundle, not the temporary folder
        print(rep.format())
    return EXIT_OK if rep.ok else EXIT_BAD_INPUT


def cmd_pack(args: argparse.Namespace) -> int:
    from ..bundle import pack, read_manifest

    out = pack(args.predictions, args.out, args.inputs_used)
    split = read_manifest(out).get("card", {}).get("split") or "ID"
    print(f"bundle: {out} ({out.stat().st_size} bytes); score it with `texmorph score {out} --split {split}`")
    return EXIT_OK


def cmd_score(args: argparse.Namespace) -> int:
    import contextlib

    from ..bundle import is_bundle

    split = load_split_shown(args.split, args.data_dir, shows_progress(args))
    given = Path(args.predictions)
    if args.out:
        out = Path(args.out)
    elif is_bundle(given):
        out = given.with_name(given.name.removesuffix(".tar.gz").removesuffix(".tgz") + ".results.json")
    else:
        out = given / "results.json"
    if out.exists() and not args.overwrite:  # refuse before the expensive part
        from ..results import ResultsExistError

        raise ResultsExistError(f"{out} already exists; pass --overwrite to replace it, or --out elsewhere")
    specs = metric_specs(csv_ids(args.metrics))
    with contextlib.ExitStack() as stack:
        pred, manifest = _opened(args.predictions, stack, split)
        return _score_folder(pred, split, specs, out, args, shown=given if manifest is not None else None)


def _score_folder(pred: Path, split, specs, out: Path, args: argparse.Namespace, shown: Path | None = None) -> int:
    """`score` of a folder: :func:`texmorph.scorefolder.score_folder`, the code the end of `eval` runs; the
    pictures go beside the results, never inside the submitted folder (they would travel in its bundle)."""
    from ..report import results_table
    from ..scorefolder import score_folder
    from ..sheets import sheets_dir

    sheets = sheets_dir(out, pred)
    bar, cb = progress_bar("scoring", shows_progress(args))
    try:
        scored = score_folder(pred, split, specs, out, sheets, overwrite=args.overwrite, progress=cb, shown=shown)
    finally:
        bar.close()
    for w in scored.report.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(results_table(scored.results, specs))
    print(f"\nresults: {out} ({scored.write_status})")
    print(f"pictures: {sheets}/ (contact sheet and orbit-and-morph animation per pair)")
    return EXIT_PAIR_FAILED if scored.results["pairs_failed"] else EXIT_OK
