"""The leaderboard's commands: ``texmorph leaderboard``, ``site``, ``study`` and ``study-score``.

Registered under the ``texmorph.commands`` entry-point group, as a third party's command would
be: the core lists them from their :class:`~texmorph.cli.CommandSpec` records and imports the
tables, the site and the study kit only when one of them runs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from texmorph.cli.common import EXIT_OK, csv_ids, data_dir_arg, no_progress_arg, shows_progress, warnings_as_lines
from texmorph.cli.plugins import CommandSpec
from texmorph.errors import TexmorphError

__all__ = ["LEADERBOARD", "SITE", "STUDY", "STUDY_SCORE"]


def _leaderboard_arguments(lb: argparse.ArgumentParser) -> None:
    lb.add_argument(
        "dir",
        nargs="+",
        help="folders searched for results.json and *.results.json, results files, or "
        "submission bundles (checked and re-scored from their frames)",
    )
    lb.add_argument("--format", default="markdown", choices=["markdown", "latex", "csv"])
    lb.add_argument("--metrics", help="comma-separated metric ids (default: the paper's and the extras)")
    lb.add_argument(
        "--ci",
        choices=["auto", "on", "off"],
        default="auto",
        help="show each value with its 95%% confidence interval over pairs x seeds and a Pairs x seeds "
        "column (auto: when some row has several seeds)",
    )
    lb.add_argument(
        "--compare",
        nargs=2,
        metavar=("A", "B"),
        help="instead of the table: the paired difference A - B per metric, its 95%% CI and a paired "
        "permutation p-value; A and B are method ids, METHOD@CONFIG_HASH, or a row's name",
    )
    lb.add_argument(
        "--paper",
        metavar="OUT",
        help="write the paper's Table 2 and Table 3 (LaTeX booktabs, with a "
        "standalone tables.tex) and figure strips into OUT",
    )
    lb.add_argument("--strips", help="with --paper: comma-separated pair ids to draw as strips over t (PNG, PDF)")
    lb.add_argument("--camera", help="with --strips: the evaluation camera (default: each pair's first)")
    lb.add_argument(
        "--split",
        action="append",
        default=[],
        help="for bundles and --strips: a split folder or id holding the ground truth (default: the data folder)",
    )
    lb.add_argument(
        "--highlight",
        action="append",
        default=[],
        metavar="METHOD",
        help="mark the rows of this method id as ours: '(ours)' in Markdown, a shaded row in LaTeX (repeatable)",
    )
    lb.add_argument(
        "--study", metavar="RESULTS.json", help="user-study scores (texmorph study-score) to add as User columns"
    )


def _site_arguments(st: argparse.ArgumentParser) -> None:
    st.add_argument(
        "runs",
        nargs="+",
        help="folders searched for results.json and *.results.json, results files, or "
        "submission bundles (checked and re-scored from their frames)",
    )
    st.add_argument("--out", required=True, help="folder to write the site into (index.html)")
    st.add_argument(
        "--split",
        action="append",
        default=[],
        help="a split folder or id with the ground truth, for "
        "the curves and to re-score bundles (default: the "
        "data folder); repeatable",
    )
    st.add_argument("--metrics", help="comma-separated metric ids for the tables (default: the leaderboard's)")
    st.add_argument(
        "--title",
        default="Leaderboard",
        help="the site's title (the index's heading and every page's name; default: Leaderboard)",
    )
    st.add_argument(
        "--highlight",
        action="append",
        default=[],
        metavar="METHOD",
        help="mark the rows and morphs of this method id as ours (repeatable)",
    )
    st.add_argument(
        "--viewer-mb",
        type=float,
        default=4.0,
        help="most data per 3D view on a pair page, in MB (default 4; the Gaussians are reduced to fit)",
    )
    st.add_argument(
        "--study", metavar="RESULTS.json", help="user-study scores (texmorph study-score) to add as User columns"
    )
    data_dir_arg(st)
    no_progress_arg(st)


def _study_arguments(sy: argparse.ArgumentParser) -> None:
    sy.add_argument("runs", nargs="+", help="run folders or results files, as for `texmorph site`")
    sy.add_argument("--out", required=True, help="folder to write the study into (index.html)")
    sy.add_argument("--pairs", help="comma-separated pair ids (default: every pair two methods share)")
    sy.add_argument("--methods", help="comma-separated method ids (default: every method)")
    sy.add_argument(
        "--criteria",
        default="structure,texture,edges,overall",
        help="comma-separated criteria asked on every trial (default: structure,texture,edges,overall; "
        "known: structure, texture, edges, overall)",
    )
    sy.add_argument(
        "--repeats",
        type=float,
        default=0.2,
        help="share of the trials shown a second time, sides swapped, for consistency (default 0.2)",
    )
    sy.add_argument(
        "--checks", type=int, default=2, help="attention checks: a morph against its own frozen copy (default 2)"
    )
    sy.add_argument(
        "--split",
        action="append",
        default=[],
        help="a split folder or id with the ground truth (default: the data folder); repeatable",
    )
    sy.add_argument("--title", default="Which morph is better?", help="the study's title")
    sy.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seeds the attention checks' choice (each participant's order is seeded by their id)",
    )
    data_dir_arg(sy)


def _study_score_arguments(ss: argparse.ArgumentParser) -> None:
    ss.add_argument("answers", nargs="+", help="answers files (JSON, as the study downloads them) or folders of them")
    ss.add_argument(
        "--study",
        help="the study's study.json (default: answers must agree on one; needed to check them)",
        required=True,
    )
    ss.add_argument("--out", required=True, help="results file to write (JSON)")
    ss.add_argument(
        "--bootstrap", type=int, default=1000, help="bootstrap resamples of the participants (default 1000)"
    )
    ss.add_argument(
        "--max-failed-checks",
        type=int,
        default=0,
        help="participants who failed more attention checks are left out (default 0)",
    )
    ss.add_argument("--seed", type=int, default=0, help="seeds the bootstrap")


@warnings_as_lines
def cmd_leaderboard(args: argparse.Namespace) -> int:
    from . import collect_with_bundles, load_splits, render_comparison, render_leaderboard

    if args.paper:
        import tempfile

        from .paper import write_paper

        with tempfile.TemporaryDirectory(prefix="texmorph-leaderboard-") as work:  # bundles are re-scored here
            results, _ = collect_with_bundles(args.dir, work, splits=load_splits(args.split))
            for path in write_paper(
                results,
                args.paper,
                strips=csv_ids(args.strips) or (),
                camera=args.camera,
                splits=args.split,
                highlight=args.highlight,
                study=_study_results(args.study),
            ):
                print(f"wrote {path}")
        return EXIT_OK
    if args.compare:
        if args.format == "latex":
            raise TexmorphError("--compare writes markdown or csv (--format markdown|csv), not latex")
        sys.stdout.write(
            render_comparison(
                args.dir, args.compare[0], args.compare[1], args.format, csv_ids(args.metrics), splits=args.split
            )
        )
        return EXIT_OK
    sys.stdout.write(
        render_leaderboard(
            args.dir,
            args.format,
            csv_ids(args.metrics),
            splits=args.split,
            ci=args.ci,
            highlight=args.highlight,
            study=_study_results(args.study),
        )
    )
    return EXIT_OK


def _study_results(path: str | None) -> Any:
    """The scores of ``texmorph study-score`` (checked), or None."""
    if path is None:
        return None
    from .study import load_study_results

    return load_study_results(path)


@warnings_as_lines
def cmd_site(args: argparse.Namespace) -> int:
    from .site import build_site

    index = build_site(
        args.runs,
        args.out,
        data_dir=args.data_dir,
        metrics=csv_ids(args.metrics),
        splits=args.split,
        progress=(lambda msg: print(msg, file=sys.stderr)) if shows_progress(args) else None,
        title=args.title,
        highlight=args.highlight,
        viewer_mb=args.viewer_mb,
        study=_study_results(args.study),
    )
    print(f"site: {index} (open it in a browser; it needs no server)")
    return EXIT_OK


@warnings_as_lines
def cmd_study(args: argparse.Namespace) -> int:
    from .study import build_study

    index = build_study(
        args.runs,
        args.out,
        pairs=csv_ids(args.pairs),
        methods=csv_ids(args.methods),
        criteria=csv_ids(args.criteria) or [],
        repeats=args.repeats,
        checks=args.checks,
        splits=args.split,
        data_dir=args.data_dir,
        title=args.title,
        seed=args.seed,
    )
    print(
        f"study: {index} (put the folder on any static host, or send it as a zip; participants open index.html, "
        "and their answers download as JSON)"
    )
    return EXIT_OK


def cmd_study_score(args: argparse.Namespace) -> int:
    from .study import format_scores, score_answers, write_study_results

    res = score_answers(
        args.answers, args.study, bootstrap=args.bootstrap, max_failed_checks=args.max_failed_checks, seed=args.seed
    )
    write_study_results(res, Path(args.out))
    sys.stdout.write(format_scores(res))
    print(f"results: {args.out}")
    return EXIT_OK


LEADERBOARD = CommandSpec(
    help="paper-style table of every results.json below DIR (several folders and results files may be given)",
    run="texmorph_leaderboard.cli:cmd_leaderboard",
    arguments=_leaderboard_arguments,
)
SITE = CommandSpec(
    help="a static leaderboard site: sortable tables, a page per method and pair with animations, filmstrips and "
    "curves",
    run="texmorph_leaderboard.cli:cmd_site",
    arguments=_site_arguments,
)
STUDY = CommandSpec(
    help="a static two-alternative forced-choice user study of the runs' morphs (no server: the answers download "
    "as JSON)",
    run="texmorph_leaderboard.cli:cmd_study",
    arguments=_study_arguments,
)
STUDY_SCORE = CommandSpec(
    help="Bradley-Terry scores per method and criterion, with bootstrap CIs, from the answers of a study",
    run="texmorph_leaderboard.cli:cmd_study_score",
    arguments=_study_score_arguments,
)
