"""``texmorph eval``: a method run on a split, scored, its table printed (``--seeds``, ``--sweep``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from .common import (
    EXIT_OK,
    EXIT_PAIR_FAILED,
    csv_ids,
    data_dir_arg,
    executor_args,
    load_split_shown,
    metric_specs,
    no_progress_arg,
    overrides,
    ray_options,
    shows_progress,
)

__all__ = ["add_eval", "cmd_eval"]


def add_eval(sub: Any) -> None:
    e = sub.add_parser("eval", help="run a method on a split, write predictions and results, print the table")
    e.add_argument(
        "--method",
        required=True,
        help="method id (see `texmorph ls methods`), or the path of an "
        "external method's .toml file (docs/external_methods.md)",
    )
    e.add_argument("--split", default="mini", help="split id or path to a split folder (default: mini)")
    e.add_argument("--out", default="runs", help="runs folder; writes OUT/<method>/<split>/ (default: runs)")
    e.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a method config field (repeatable)"
    )
    e.add_argument("--metrics", help="comma-separated metric ids (default: all registered)")
    e.add_argument("--pairs", help="comma-separated pair ids (default: all)")
    e.add_argument("--force", action="store_true", help="discard an earlier run with another config or split")
    e.add_argument(
        "--seeds",
        metavar="S1,S2,...",
        help="run once per seed (the method's `seed` config field) into "
        "OUT/<method>/<split>/seed-<s>/ and write one results.json of "
        "all of them: tables show mean and 95%% CI over pairs x seeds",
    )
    e.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="run every config of the grid of these values (repeatable: their product), each in "
        "OUT/<method>/<split>/<config hash>/; one table row per config",
    )
    no_progress_arg(e)
    data_dir_arg(e)
    executor_args(e, "object preparation (its fit) and per pair")


def cmd_eval(args: argparse.Namespace) -> int:
    from ..registry import registry
    from ..report import results_table
    from ..runner import evaluate
    from ..studies import check_seed_field, evaluate_seeds, parse_seeds, parse_sweep

    spec = registry.method(args.method)
    specs = metric_specs(csv_ids(args.metrics))
    seeds = parse_seeds(args.seeds) if args.seeds is not None else None
    sweep = parse_sweep(args.sweep) if args.sweep else None
    if seeds is not None:
        check_seed_field(spec)  # before the split is built
    split = load_split_shown(args.split, args.data_dir, shows_progress(args))
    if sweep is not None:
        return _eval_sweep(args, spec, split, specs, sweep, seeds)
    if seeds is not None:
        outcome = evaluate_seeds(
            spec,
            split,
            Path(args.out),
            specs,
            seeds,
            overrides(args.set),
            force=args.force,
            show_progress=not args.no_progress,
            pairs=csv_ids(args.pairs),
            ray=ray_options(args),
        )
    else:
        outcome = evaluate(
            spec,
            split,
            Path(args.out),
            specs,
            overrides(args.set),
            force=args.force,
            show_progress=not args.no_progress,
            pairs=csv_ids(args.pairs),
            ray=ray_options(args),
        )
    if outcome.resumed:
        print(
            f"resumed: {len(outcome.resumed)} finished pair(s) reused ({', '.join(outcome.resumed)})", file=sys.stderr
        )
    print(results_table(outcome.results, specs))
    print(f"\nresults: {outcome.results_path} ({outcome.write_status})")
    if outcome.sheets and seeds is not None:
        print(
            f"pictures: {outcome.results_path.parent}/seed-<s>/sheets/ ({len(outcome.sheets)} contact sheet(s): "
            "GT A, frames, GT B)"
        )
    elif outcome.sheets:
        print(f"pictures: {outcome.sheets[0].parent}/ ({len(outcome.sheets)} contact sheet(s): GT A, frames, GT B)")
    if outcome.failed:
        print(
            f"{len(outcome.failed)} pair(s) failed: {', '.join(outcome.failed)} (errors in the results file; "
            "re-run the same command to retry them)",
            file=sys.stderr,
        )
        return EXIT_PAIR_FAILED
    return EXIT_OK


def _eval_sweep(
    args: argparse.Namespace, spec: Any, split: Any, specs: list[Any], sweep: Any, seeds: list[int] | None
) -> int:
    """`eval --sweep`: every config of the grid, then one table with a row per config (the leaderboard's,
    rows labelled by the values that differ)."""
    from ..studies import evaluate_sweep

    runs = evaluate_sweep(
        spec,
        split,
        Path(args.out),
        specs,
        sweep,
        overrides(args.set),
        seeds=seeds,
        force=args.force,
        show_progress=not args.no_progress,
        pairs=csv_ids(args.pairs),
        ray=ray_options(args),
    )
    for run in runs:
        what = ", ".join(f"{k}={v}" for k, v in run.values.items())
        print(f"{what}: {run.outcome.results_path} ({run.outcome.write_status})", file=sys.stderr)
    docs = [dict(r.outcome.results, _path=str(r.outcome.results_path)) for r in runs]
    print(_sweep_table(docs, specs))
    failed = [f"{', '.join(f'{k}={v}' for k, v in r.values.items())}: {p}" for r in runs for p in r.outcome.failed]
    if failed:
        print(
            f"{len(failed)} pair(s) failed: {'; '.join(failed)} (errors in the results files; re-run the same "
            "command to retry them)",
            file=sys.stderr,
        )
        return EXIT_PAIR_FAILED
    return EXIT_OK


#: entry-point group of table renderers; ``sweep(docs, metric_ids) -> str`` draws `eval --sweep`'s table
TABLES_GROUP = "texmorph.tables"


def _sweep_table(docs: list[dict[str, Any]], specs: list[Any]) -> str:
    """The sweep's table: the ``sweep`` renderer of the ``texmorph.tables`` group (the leaderboard's: one
    row per config), else, none installed, the core's table of each config one after another."""
    from importlib.metadata import entry_points

    for ep in entry_points(group=TABLES_GROUP):
        if ep.name == "sweep":
            try:
                render = ep.load()
            except ImportError:
                break
            return render(docs, [s.id for s in specs])
    from ..report import results_table

    return "\n\n".join(results_table(d, specs) for d in docs)
