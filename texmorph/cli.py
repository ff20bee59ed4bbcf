"""The `texmorph` command line.

Exit codes: 0 success; 1 the run finished but some pair failed (recorded in the
results); 2 bad input (unknown id, invalid submission, refused overwrite).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from . import __version__
from .errors import TexmorphError

EXIT_OK, EXIT_PAIR_FAILED, EXIT_BAD_INPUT = 0, 1, 2
#: texmorph itself failed (a bug): one line on stderr, the traceback in a crash log
EXIT_INTERNAL = 3


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="texmorph",
        description="texmorph: the open benchmark for textured 3D morphing. Build splits, run methods, "
                    "score predictions, print paper tables.",
        epilog="Data (built splits, caches) lives in $TEXMORPH_HOME (default ~/.cache/texmorph) or --data-dir.")
    p.add_argument("--version", action="version", version=f"texmorph {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def data_arg(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--data-dir", help="where splits are built and cached (default: $TEXMORPH_HOME or "
                                           "~/.cache/texmorph)")

    def executor_args(sp: argparse.ArgumentParser, unit: str) -> None:
        g = sp.add_argument_group("where the work runs (docs/cluster.md)")
        g.add_argument("--executor", choices=["local", "ray"], default="local",
                       help=f"local: here, one after another (default); ray: one Ray task per {unit} "
                            "(pip install 'texmorph[ray]')")
        g.add_argument("--address", help="with --executor ray: an existing Ray cluster ('auto', HOST:PORT, "
                                         "ray://HOST:10001); default: start a local Ray on this machine")
        g.add_argument("--workers", type=int, help="with --executor ray and no --address: CPU slots of the local "
                                                   "Ray (default: this machine's cores)")
        g.add_argument("--node-wait", type=float, metavar="SECONDS",
                       help="with --executor ray: how long tasks wait while no alive node can run them (a lost "
                            "node) before they fail as TaskLost (default 300)")
        if unit.startswith("object preparation"):
            g.add_argument("--resources", metavar="cpus=N,gpus=N,memory_mb=N",
                           help="with --executor ray: what each task asks for, instead of the method spec's")

    ls = sub.add_parser("ls", help="list methods, metrics or splits (and broken plugins)")
    ls.add_argument("what", choices=["methods", "metrics", "splits"])
    ls.add_argument("--json", action="store_true", help="machine-readable output")
    data_arg(ls)

    b = sub.add_parser("build", help="build a split (rendered ground truth) into the data directory")
    which = b.add_mutually_exclusive_group(required=True)
    which.add_argument("--split", help="split id (see `texmorph ls splits`)")
    which.add_argument("--pairs", metavar="FILE.yaml", help="build a custom split from your own objects "
                                                            "(see docs/datasets.md); needs --name")
    b.add_argument("--name", help="id of the custom split built from --pairs")
    b.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a render setting of a custom split (repeatable)")
    b.add_argument("--force", action="store_true", help="rebuild even if already built")
    data_arg(b)
    b.add_argument("--no-progress", action="store_true", help="no progress bars")
    executor_args(b, "object render")

    sh = sub.add_parser("show", help="contact sheet of a split's sources and targets (PNG)")
    sh.add_argument("--split", required=True)
    sh.add_argument("--out", required=True, help="PNG file to write")
    sh.add_argument("--per-row", type=int, default=4, help="pairs per row (default 4)")
    data_arg(sh)
    sh.add_argument("--no-progress", action="store_true", help="no progress bars")

    e = sub.add_parser("eval", help="run a method on a split, write predictions and results, print the table")
    e.add_argument("--method", required=True, help="method id (see `texmorph ls methods`), or the path of an "
                                                    "external method's .toml file (docs/external_methods.md)")
    e.add_argument("--split", default="mini", help="split id or path to a split folder (default: mini)")
    e.add_argument("--out", default="runs", help="runs folder; writes OUT/<method>/<split>/ (default: runs)")
    e.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a method config field (repeatable)")
    e.add_argument("--metrics", help="comma-separated metric ids (default: all registered)")
    e.add_argument("--pairs", help="comma-separated pair ids (default: all)")
    e.add_argument("--force", action="store_true", help="discard an earlier run with another config or split")
    e.add_argument("--seeds", metavar="S1,S2,...", help="run once per seed (the method's `seed` config field) into "
                                                        "OUT/<method>/<split>/seed-<s>/ and write one results.json of "
                                                        "all of them: tables show mean and 95%% CI over pairs x seeds")
    e.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="run every config of the grid of these values (repeatable: their product), each in "
                        "OUT/<method>/<split>/<config hash>/; one table row per config")
    e.add_argument("--no-progress", action="store_true", help="no progress bars")
    data_arg(e)
    executor_args(e, "object preparation (its fit) and per pair")

    mo = sub.add_parser("morph", help="morph two objects of your own: orbit-and-morph MP4, frames, per-t PLYs")
    mo.add_argument("source", help="capture folder, mesh file, GSO folder, photo folder or procedural:CATEGORY[:SEED]")
    mo.add_argument("target", help="the same kinds as SOURCE")
    mo.add_argument("--out", required=True, help="folder to write (morph.mp4, frames/, geometry/, gaussians/)")
    mo.add_argument("--method", default="semmorph3d", help="a multiview method id (default: semmorph3d)")
    mo.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a method config field (repeatable)")
    mo.add_argument("--frames", type=int, default=96, help="video frames: one orbit while t goes 0 -> 1 (default 96)")
    mo.add_argument("--size", type=int, default=256, help="video frame size in pixels (default 256)")
    mo.add_argument("--steps", type=int, default=11, help="times at which PLYs and the strip are written (default 11)")
    mo.add_argument("--fps", type=int, default=24)
    mo.add_argument("--no-progress", action="store_true", help="no progress bars")
    data_arg(mo)

    x = sub.add_parser("export", help="write a split in the public layout for third-party methods")
    x.add_argument("--split", required=True)
    x.add_argument("--out", required=True, help="new folder to write")
    x.add_argument("--track", choices=("multiview", "image-pair"),
                   help="write only what a method of this track may see (no ground truth); default: the whole "
                        "split, ground truth included, to score locally")
    data_arg(x)
    x.add_argument("--no-progress", action="store_true", help="no progress bars")

    s = sub.add_parser("score", help="validate and score a predictions folder or bundle (same code as eval)")
    s.add_argument("predictions", help="folder with predictions.json and <pair>/<camera>/<k>.png, or a bundle "
                                       "written by `texmorph pack` (.tar.gz)")
    s.add_argument("--split", required=True)
    s.add_argument("--out", help="results file (default: PREDICTIONS/results.json; for a bundle "
                                 "SUBMISSION.results.json beside it)")
    s.add_argument("--overwrite", action="store_true", help="replace an existing, different results file")
    s.add_argument("--metrics", help="comma-separated metric ids (default: all registered)")
    data_arg(s)
    s.add_argument("--no-progress", action="store_true", help="no progress bars")

    v = sub.add_parser("validate", help="check a predictions folder or bundle without scoring it")
    v.add_argument("predictions")
    v.add_argument("--split", required=True)
    data_arg(v)
    v.add_argument("--no-progress", action="store_true", help="no progress bars")

    pk = sub.add_parser("pack", help="a submission bundle: predictions, sha256 manifest, method card, results")
    pk.add_argument("predictions", help="predictions folder (as `eval` writes it, or your own)")
    pk.add_argument("--out", required=True, help="SUBMISSION.tar.gz to write")
    pk.add_argument("--inputs-used", default="", help="what the method used, for the card (default: the track's)")

    vf = sub.add_parser("verify", help="check a split (its files against the sha256 recorded at build) or a run "
                                       "folder (its split and every finished pair's frames against their hashes)")
    vf.add_argument("target", help="split id, split folder, or run folder (OUT/<method>/<split>, with run.json)")
    vf.add_argument("--split", help="for a run folder: the split (id or folder) it was made on (default: the id "
                                    "its run.json records)")
    data_arg(vf)

    tm = sub.add_parser("test-method", help="conformance checklist for a method (built-in or plugin)")
    tm.add_argument("method", help="method id, or the path of an external method's .toml file")
    tm.add_argument("--split", default="test", help="split to try it on (default: test)")
    tm.add_argument("--pair", help="pair id (default: the split's first)")
    tm.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a field of the method's config (repeatable)")
    tm.add_argument("--no-order-check", action="store_true",
                    help="skip the check that a pair's frames do not depend on the pair prepared before it "
                         "(it prepares the method twice more)")
    data_arg(tm)
    tm.add_argument("--no-progress", action="store_true", help="no progress bars")

    im = sub.add_parser("install-method", help="create (once) the virtualenv that an external method's TOML file "
                                               "declares in [env], in $TEXMORPH_HOME/envs/ (eval: on first use)")
    im.add_argument("method", help="an external method: its .toml file, or its id when $TEXMORPH_METHOD_FILES lists it")
    im.add_argument("--force", action="store_true", help="create the environment again")

    nm = sub.add_parser("new-method", help="write the skeleton of a new method (spec, implementation, test; or a "
                                           "TOML file and a program) that passes test-method as written")
    nm.add_argument("name", help="the method's id ([a-z0-9][a-z0-9_-]*)")
    nm.add_argument("--external", action="store_true", help="an external method: NAME.toml and a program, morph.py, "
                                                            "run in its own virtualenv (default: a plugin package)")
    nm.add_argument("--track", choices=["multiview", "image-pair"], default="multiview",
                    help="multiview: sees the input views (default); image-pair: the endpoint images")
    nm.add_argument("--out", help="the folder to write (default: ./NAME)")

    # Commands that plugin packages contribute (entry-point group texmorph.commands), e.g.
    # `texmorph fit` from texmorph_methods' Gaussian engine; they parse their own arguments.
    for name, help_text in _plugin_commands().items():
        pc = sub.add_parser(name, help=help_text, add_help=False)
        pc.add_argument("args", nargs=argparse.REMAINDER)

    st = sub.add_parser("site", help="a static leaderboard site: sortable tables, a page per method and pair "
                                     "with animations, filmstrips and curves")
    st.add_argument("runs", nargs="+", help="folders searched for results.json and *.results.json, results files, or "
                                            "submission bundles (checked and re-scored from their frames)")
    st.add_argument("--out", required=True, help="folder to write the site into (index.html)")
    st.add_argument("--split", action="append", default=[], help="a split folder or id with the ground truth, for "
                                                                 "the curves and to re-score bundles (default: the "
                                                                 "data folder); repeatable")
    st.add_argument("--metrics", help="comma-separated metric ids for the tables (default: the leaderboard's)")
    st.add_argument("--title", default="Leaderboard", help="the site's title (the index's heading and every page's "
                                                          "name; default: Leaderboard)")
    st.add_argument("--highlight", action="append", default=[], metavar="METHOD",
                    help="mark the rows and morphs of this method id as ours (repeatable)")
    st.add_argument("--viewer-mb", type=float, default=4.0, help="most data per 3D view on a pair page, in MB "
                                                                 "(default 4; the Gaussians are reduced to fit)")
    st.add_argument("--study", metavar="RESULTS.json", help="user-study scores (texmorph study-score) to add as "
                                                            "User columns")
    data_arg(st)
    st.add_argument("--no-progress", action="store_true", help="no progress bars")

    vw = sub.add_parser("view", help="an interactive 3D view of a morph (Gaussians and mesh over t) in the browser; "
                                     "one HTML file, no server needed")
    vw.add_argument("folder", help="a run folder (OUT/<method>/<split>, or its predictions folder) or a "
                                   "`texmorph morph` folder")
    vw.add_argument("--pair", help="for a run folder: the pair to show (default: the first with 3D output)")
    vw.add_argument("--out", help="the HTML file to write (default: FOLDER/viewer[-PAIR].html)")
    vw.add_argument("--max-gaussians", type=int, help="most Gaussians per t (the most visible are kept; default: "
                                                      "what fits 32 MB of page data, e.g. 128000 per t for 11 times)")
    vw.add_argument("--no-open", action="store_true", help="write the page, do not open a browser")
    vw.add_argument("--serve", type=int, metavar="PORT",
                    help="also serve the page on http://127.0.0.1:PORT/ until Ctrl-C (for a remote machine: "
                         "ssh -L PORT:127.0.0.1:PORT)")

    sy = sub.add_parser("study", help="a static two-alternative forced-choice user study of the runs' morphs "
                                      "(no server: the answers download as JSON)")
    sy.add_argument("runs", nargs="+", help="run folders or results files, as for `texmorph site`")
    sy.add_argument("--out", required=True, help="folder to write the study into (index.html)")
    sy.add_argument("--pairs", help="comma-separated pair ids (default: every pair two methods share)")
    sy.add_argument("--methods", help="comma-separated method ids (default: every method)")
    sy.add_argument("--criteria", default="structure,texture,edges,overall",
                    help="comma-separated criteria asked on every trial (default: structure,texture,edges,overall; "
                         "known: structure, texture, edges, overall)")
    sy.add_argument("--repeats", type=float, default=0.2, help="share of the trials shown a second time, sides "
                                                               "swapped, for consistency (default 0.2)")
    sy.add_argument("--checks", type=int, default=2, help="attention checks: a morph against its own frozen copy "
                                                          "(default 2)")
    sy.add_argument("--split", action="append", default=[], help="a split folder or id with the ground truth "
                                                                 "(default: the data folder); repeatable")
    sy.add_argument("--title", default="Which morph is better?", help="the study's title")
    sy.add_argument("--seed", type=int, default=0, help="seeds the attention checks' choice (each participant's "
                                                        "order is seeded by their id)")
    data_arg(sy)

    ss = sub.add_parser("study-score", help="Bradley-Terry scores per method and criterion, with bootstrap CIs, "
                                            "from the answers of a study")
    ss.add_argument("answers", nargs="+", help="answers files (JSON, as the study downloads them) or folders of them")
    ss.add_argument("--study", help="the study's study.json (default: answers must agree on one; needed to check "
                                    "them)", required=True)
    ss.add_argument("--out", required=True, help="results file to write (JSON)")
    ss.add_argument("--bootstrap", type=int, default=1000, help="bootstrap resamples of the participants "
                                                                "(default 1000)")
    ss.add_argument("--max-failed-checks", type=int, default=0, help="participants who failed more attention checks "
                                                                     "are left out (default 0)")
    ss.add_argument("--seed", type=int, default=0, help="seeds the bootstrap")

    lb = sub.add_parser("leaderboard", help="paper-style table of every results.json below DIR (several "
                                            "folders and results files may be given)")
    lb.add_argument("dir", nargs="+", help="folders searched for results.json and *.results.json, results files, or "
                                           "submission bundles (checked and re-scored from their frames)")
    lb.add_argument("--format", default="markdown", choices=["markdown", "latex", "csv"])
    lb.add_argument("--metrics", help="comma-separated metric ids (default: the paper's and the extras)")
    lb.add_argument("--ci", choices=["auto", "on", "off"], default="auto",
                    help="show each value with its 95%% confidence interval over pairs x seeds and a Pairs x seeds "
                         "column (auto: when some row has several seeds)")
    lb.add_argument("--compare", nargs=2, metavar=("A", "B"),
                    help="instead of the table: the paired difference A - B per metric, its 95%% CI and a paired "
                         "permutation p-value; A and B are method ids, METHOD@CONFIG_HASH, or a row's name")
    lb.add_argument("--paper", metavar="OUT", help="write the paper's Table 2 and Table 3 (LaTeX booktabs, with a "
                                                  "standalone tables.tex) and figure strips into OUT")
    lb.add_argument("--strips", help="with --paper: comma-separated pair ids to draw as strips over t (PNG, PDF)")
    lb.add_argument("--camera", help="with --strips: the evaluation camera (default: each pair's first)")
    lb.add_argument("--split", action="append", default=[], help="for bundles and --strips: a split folder or id "
                                                                 "holding the ground truth (default: the data folder)")
    lb.add_argument("--highlight", action="append", default=[], metavar="METHOD",
                    help="mark the rows of this method id as ours: '(ours)' in Markdown, a shaded row in LaTeX "
                         "(repeatable)")
    lb.add_argument("--study", metavar="RESULTS.json", help="user-study scores (texmorph study-score) to add as "
                                                            "User columns")
    return p


PLUGIN_COMMANDS_GROUP = "texmorph.commands"
_PLUGIN_HELP = {"fit": "fit 3D Gaussians to one capture, report held-out PSNR/SSIM, write a 3DGS PLY"}


def _plugin_commands() -> dict[str, str]:
    """Names of plugin commands, from entry-point metadata only (nothing is imported)."""
    from importlib.metadata import entry_points

    return {ep.name: _PLUGIN_HELP.get(ep.name, f"provided by {ep.value}")
            for ep in entry_points(group=PLUGIN_COMMANDS_GROUP)}


def run_plugin_command(name: str, argv: list[str]) -> int:
    from importlib.metadata import entry_points

    eps = {ep.name: ep for ep in entry_points(group=PLUGIN_COMMANDS_GROUP)}
    try:
        fn = eps[name].load()
    except Exception as e:
        raise TexmorphError(f"command {name!r} ({eps[name].value}) cannot be loaded: {e}") from e
    return int(fn(list(argv)))


def _csv(s: str | None) -> list[str] | None:
    """The ids of a comma-separated option; None when the option is not given. A value that
    names nothing (``--metrics ,``) is refused: it would otherwise mean "all" or "none"."""
    if s is None:
        return None
    items = [x.strip() for x in s.split(",") if x.strip()]
    if not items:
        raise TexmorphError(f"{s!r} names no id: give comma-separated ids, e.g. --metrics mse_ssim,delta_e "
                            "(`texmorph ls metrics`) or --pairs PAIR,PAIR")
    return items


def _metric_specs(ids: list[str] | None) -> list[Any]:
    from .registry import registry

    specs = registry.metric_specs(ids)
    if not specs:
        raise TexmorphError("no metrics are registered; is texmorph installed (pip install -e .)?")
    return specs


_SHOW_PROGRESS = True  # --no-progress, on every command that can run long


def _progress_bar(desc: str) -> Any:
    from tqdm.auto import tqdm

    bar = tqdm(desc=desc, unit="view", dynamic_ncols=True, disable=not _SHOW_PROGRESS)

    def cb(done: float, total: float, msg: str) -> None:
        bar.total = int(total)
        bar.n = done
        bar.set_postfix_str(msg[:70])
        bar.refresh()

    return bar, cb


def _load_split(name: str, data_dir: str | None) -> Any:
    """``load_split`` with a message and a progress bar when a registered split is built first."""
    from .splits import data_dir as ddir
    from .splits import load_split, pending_build

    data = ddir(data_dir)
    spec = pending_build(name, data)
    if spec is None:
        return load_split(name, data)
    print(f"building split {spec.id!r} (first use) into {data}", file=sys.stderr)
    bar, cb = _progress_bar(f"build {spec.id}")
    try:
        return load_split(name, data, progress=cb)
    finally:
        bar.close()


def _config_fields(spec: Any) -> list[dict[str, Any]] | str:
    """A method's config fields (name, type, default), what `--set KEY=VALUE` accepts."""
    import dataclasses

    try:
        cfg = spec.make_config()
    except Exception as e:  # a broken plugin is listed, not fatal
        return f"unavailable: {type(e).__name__}: {e}"
    if not dataclasses.is_dataclass(cfg):
        return []
    out = []
    for f in dataclasses.fields(cfg):
        typ = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        default = getattr(cfg, f.name)
        out.append({"name": f.name, "type": typ,
                    "default": default if isinstance(default, (bool, int, float, str, type(None))) else
                    (list(default) if isinstance(default, (list, tuple)) else repr(default))})
    return out


def cmd_ls(args: argparse.Namespace) -> int:
    from .registry import registry

    group = {"methods": registry.methods, "metrics": registry.metrics, "splits": registry.splits}[args.what]
    specs = group.all()
    rows: list[dict[str, Any]] = []
    for sid, spec in specs.items():
        row: dict[str, Any] = {"id": sid, "status": "ok", "description": spec.description,
                               "version": spec.version, "origin": group.origin(sid)}
        if args.what == "methods":
            row["track"] = spec.track
            row["config"] = _config_fields(spec)
            try:  # the implementation module must at least be findable
                import importlib.util

                mod = spec.implementation.split(":")[0]
                if importlib.util.find_spec(mod) is None:
                    row["status"] = f"broken: implementation module {mod!r} not found"
            except (ImportError, ValueError) as e:
                row["status"] = f"broken: {e}"
        elif args.what == "metrics":
            row["direction"] = ("none (pair)" if spec.higher_is_better is None
                                else "higher" if spec.higher_is_better else "lower")
            row["scope"] = spec.scope
        else:
            row["pairs"] = spec.pairs
            row["resolution"] = "x".join(map(str, spec.resolution))
            row["K"] = spec.K
            row["groups"] = len(spec.groups)
            row["categories"] = len(spec.categories)
        rows.append(row)
    if args.what == "splits":
        from .splits import custom_splits, data_dir

        rows += [{**r, "status": "ok (custom, built)"} for r in custom_splits(data_dir(getattr(args, "data_dir", None)))]
    for br in group.broken:
        rows.append({"id": br.id, "status": f"broken: {br.reason}", "description": "",
                     "origin": f"{br.entry_point} ({br.distribution})"})
    if args.json:
        print(json.dumps(rows, indent=2))
        return EXIT_OK
    cols = {"methods": ["id", "track", "version", "status", "description"],
            "metrics": ["id", "direction", "version", "status", "description"],
            "splits": ["id", "pairs", "groups", "categories", "resolution", "K", "version", "status",
                       "description"]}[args.what]
    table = [[str(r.get(c, "")) for c in cols] for r in rows]
    widths = [max([len(c)] + [len(t[i]) for t in table]) for i, c in enumerate(cols[:-1])]
    print("  ".join(c.upper().ljust(w) for c, w in zip(cols[:-1], widths)) + "  " + cols[-1].upper())
    for t in table:
        print("  ".join(v.ljust(w) for v, w in zip(t[:-1], widths)) + "  " + t[-1])
    return EXIT_OK


def cmd_build(args: argparse.Namespace) -> int:
    import contextlib
    import time

    from .splits import data_dir

    t0 = time.perf_counter()
    ray = _ray_options(args)
    with contextlib.ExitStack() as stack:
        if ray is not None:  # the objects' renders become Ray tasks (texmorph_datasets.builder.render_objects)
            from .executor import use_ray

            args.data_dir = str(data_dir(args.data_dir).resolve())  # workers may start elsewhere
            stack.enter_context(use_ray(ray, args.data_dir))
        root = _build(args)
    from .types import Split

    split = Split.load(root)
    print(f"split {split.id!r} v{split.version}: {len(split.pairs)} pairs at "
          f"{split.resolution[0]}x{split.resolution[1]}, K={split.K}, sha256 {split.sha256}\n  {root}  "
          f"({time.perf_counter() - t0:.1f} s)")
    failed = split.meta.get("failed_entries") or []
    if failed:  # in full, not only as a fragment of the progress bar
        print(f"{len(failed)} pair(s) of the pairs file were not built:", file=sys.stderr)
        for f in failed:
            print(f"  {f.get('pair')}: {f.get('error')}", file=sys.stderr)
    return EXIT_OK


def _build(args: argparse.Namespace) -> Path:
    from .registry import registry
    from .splits import build_split, data_dir

    if args.pairs:
        from .splits import build_custom_split

        if not args.name:
            raise TexmorphError("--pairs needs --name (the id of the split to build)")
        bar, cb = _progress_bar(f"build {args.name}")
        try:
            root = build_custom_split(args.pairs, args.name, data_dir(args.data_dir), cb, _overrides(args.set))
        finally:
            bar.close()
    else:
        from .splits import split_dir, verify_split

        spec = registry.split(args.split)
        root = split_dir(spec, data_dir(args.data_dir))
        if (root / "split.json").is_file() and not args.force:
            verify_split(root)  # a damaged split is refused with the files and the --force command, never shown as ok
            print(f"split {spec.id!r} is already built; its files match its sha256", file=sys.stderr)
            return root
        bar, cb = _progress_bar(f"build {spec.id}")
        try:
            root = build_split(spec, data_dir(args.data_dir), cb, force=args.force)
        finally:
            bar.close()
    return root


def _ray_options(args: argparse.Namespace) -> Any:
    """The RayOptions of ``--executor ray`` (None for local); --address/--workers without it are refused."""
    from .executor import RayOptions

    if args.executor != "ray":
        given = [f"--{k.replace('_', '-')}" for k in ("address", "workers", "resources", "node_wait")
                 if getattr(args, k, None) is not None]
        if given:
            raise TexmorphError(f"{' and '.join(given)} apply to --executor ray only (now --executor {args.executor})")
        return None
    from .executor import parse_resources

    res = getattr(args, "resources", None)
    wait = {} if args.node_wait is None else {"node_wait_s": args.node_wait}
    return RayOptions(address=args.address, workers=args.workers, resources=parse_resources(res) if res else None,
                      **wait)


def _overrides(items: list[str]) -> dict[str, str]:
    out = {}
    for it in items:
        if "=" not in it:
            raise TexmorphError(f"--set expects KEY=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        out[k.strip()] = v
    return out


def cmd_eval(args: argparse.Namespace) -> int:
    from .registry import registry
    from .report import results_table
    from .runner import evaluate
    from .studies import check_seed_field, evaluate_seeds, parse_seeds, parse_sweep

    spec = registry.method(args.method)
    specs = _metric_specs(_csv(args.metrics))
    seeds = parse_seeds(args.seeds) if args.seeds is not None else None
    sweep = parse_sweep(args.sweep) if args.sweep else None
    if seeds is not None:
        check_seed_field(spec)  # before the split is built
    split = _load_split(args.split, args.data_dir)
    if sweep is not None:
        return _eval_sweep(args, spec, split, specs, sweep, seeds)
    if seeds is not None:
        outcome = evaluate_seeds(spec, split, Path(args.out), specs, seeds, _overrides(args.set), force=args.force,
                                 show_progress=not args.no_progress, pairs=_csv(args.pairs), ray=_ray_options(args))
    else:
        outcome = evaluate(spec, split, Path(args.out), specs, _overrides(args.set), force=args.force,
                           show_progress=not args.no_progress, pairs=_csv(args.pairs), ray=_ray_options(args))
    if outcome.resumed:
        print(f"resumed: {len(outcome.resumed)} finished pair(s) reused ({', '.join(outcome.resumed)})",
              file=sys.stderr)
    print(results_table(outcome.results, specs))
    print(f"\nresults: {outcome.results_path} ({outcome.write_status})")
    if outcome.sheets and seeds is not None:
        print(f"pictures: {outcome.results_path.parent}/seed-<s>/sheets/ ({len(outcome.sheets)} contact sheet(s): "
              "GT A, frames, GT B)")
    elif outcome.sheets:
        print(f"pictures: {outcome.sheets[0].parent}/ ({len(outcome.sheets)} contact sheet(s): GT A, frames, GT B)")
    if outcome.failed:
        print(f"{len(outcome.failed)} pair(s) failed: {', '.join(outcome.failed)} (errors in the results file; "
              "re-run the same command to retry them)", file=sys.stderr)
        return EXIT_PAIR_FAILED
    return EXIT_OK


def _eval_sweep(args: argparse.Namespace, spec: Any, split: Any, specs: list[Any], sweep: Any,
                seeds: list[int] | None) -> int:
    """`eval --sweep`: every config of the grid, then one table with a row per config (the leaderboard's,
    rows labelled by the values that differ)."""
    import importlib

    from .studies import evaluate_sweep

    runs = evaluate_sweep(spec, split, Path(args.out), specs, sweep, _overrides(args.set), seeds=seeds,
                          force=args.force, show_progress=not args.no_progress, pairs=_csv(args.pairs),
                          ray=_ray_options(args))
    for run in runs:
        what = ", ".join(f"{k}={v}" for k, v in run.values.items())
        print(f"{what}: {run.outcome.results_path} ({run.outcome.write_status})", file=sys.stderr)
    docs = [dict(r.outcome.results, _path=str(r.outcome.results_path)) for r in runs]
    try:
        lb = importlib.import_module("texmorph_leaderboard")  # a plugin package: found at run time
    except ImportError:
        from .report import results_table

        print("\n\n".join(results_table(d, specs) for d in docs))
    else:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the rows are one method's configs: nothing to warn about
            print(lb.table(docs, "markdown", [m for m in lb.DEFAULT_METRICS if m in {s.id for s in specs}] or None))
    failed = [f"{', '.join(f'{k}={v}' for k, v in r.values.items())}: {p}" for r in runs for p in r.outcome.failed]
    if failed:
        print(f"{len(failed)} pair(s) failed: {'; '.join(failed)} (errors in the results files; re-run the same "
              "command to retry them)", file=sys.stderr)
        return EXIT_PAIR_FAILED
    return EXIT_OK


def cmd_show(args: argparse.Namespace) -> int:
    from .sheets import save_png, split_sheet

    split = _load_split(args.split, args.data_dir)
    save_png(Path(args.out), split_sheet(split, per_row=args.per_row))
    print(f"wrote {args.out}: {len(split.pairs)} pairs of split {split.id!r} (source | target, first eval camera)")
    return EXIT_OK


def cmd_export(args: argparse.Namespace) -> int:
    from .export import export_split

    split = _load_split(args.split, args.data_dir)
    out = export_split(split, args.out, track=args.track)
    what = f"the inputs of the {args.track} track" if args.track else "inputs and ground truth"
    print(f"exported split {split.id!r} ({len(split.pairs)} pairs, sha256 {split.sha256[:12]}; {what}) to {out}")
    return EXIT_OK


def _opened(predictions: str, stack: Any, split: Any) -> tuple[Path, dict | None]:
    """A predictions folder, or a bundle extracted (after its checks, within what ``split`` can
    need) into a temporary folder."""
    from .bundle import extract, is_bundle, split_limits

    if not is_bundle(predictions):
        return Path(predictions), None
    import tempfile

    tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="texmorph-bundle-")))
    pred, manifest = extract(predictions, tmp / "bundle", **split_limits(split))
    print(f"bundle {predictions}: {len(manifest['files'])} files, all matching the manifest's sha256",
          file=sys.stderr)
    return pred, manifest


def cmd_validate(args: argparse.Namespace) -> int:
    import contextlib

    from .validate import validate_predictions

    split = _load_split(args.split, args.data_dir)
    with contextlib.ExitStack() as stack:
        pred, manifest = _opened(args.predictions, stack, split)
        rep = validate_predictions(pred, split)
        if manifest is not None:
            rep.root = Path(args.predictions)  # the messages name the bundle, not the temporary folder
        print(rep.format())
    return EXIT_OK if rep.ok else EXIT_BAD_INPUT


def cmd_pack(args: argparse.Namespace) -> int:
    from .bundle import pack, read_manifest

    out = pack(args.predictions, args.out, args.inputs_used)
    split = read_manifest(out).get("card", {}).get("split") or "ID"
    print(f"bundle: {out} ({out.stat().st_size} bytes); score it with `texmorph score {out} --split {split}`")
    return EXIT_OK


def cmd_score(args: argparse.Namespace) -> int:
    import contextlib

    from .bundle import is_bundle

    split = _load_split(args.split, args.data_dir)
    given = Path(args.predictions)
    if args.out:
        out = Path(args.out)
    elif is_bundle(given):
        out = given.with_name(given.name.removesuffix(".tar.gz").removesuffix(".tgz") + ".results.json")
    else:
        out = given / "results.json"
    if out.exists() and not args.overwrite:  # refuse before the expensive part
        from .results import ResultsExistError

        raise ResultsExistError(f"{out} already exists; pass --overwrite to replace it, or --out elsewhere")
    specs = _metric_specs(_csv(args.metrics))
    with contextlib.ExitStack() as stack:
        pred, manifest = _opened(args.predictions, stack, split)
        return _score_folder(pred, split, specs, out, args, shown=given if manifest is not None else None)


def _score_folder(pred: Path, split, specs, out: Path, args: argparse.Namespace, shown: Path | None = None) -> int:
    from .report import results_table
    from .results import score_submission, write_results
    from .splits import verify_split

    verify_split(split.root)  # ground truth that changed since it was built would give other scores
    bar, cb = _progress_bar("scoring")
    try:
        doc, rep = score_submission(pred, split, specs, progress=cb, shown=shown)
    finally:
        bar.close()
    for w in rep.warnings:
        print(f"warning: {w}", file=sys.stderr)
    status = write_results(out, doc, overwrite=args.overwrite)
    print(results_table(doc, specs))
    print(f"\nresults: {out} ({status})")
    from .sheets import sheets_dir, write_animations, write_sheets

    ok = [p for p, v in doc["per_pair"].items() if "error" not in v and "skipped" not in v]
    sheets = sheets_dir(out, pred)  # never inside the submitted folder: they would travel in its bundle
    write_sheets(pred, split, ok, sheets)
    write_animations(pred, split, ok, sheets)
    print(f"pictures: {sheets}/ (contact sheet and orbit-and-morph animation per pair)")
    return EXIT_PAIR_FAILED if doc["pairs_failed"] else EXIT_OK


def cmd_morph(args: argparse.Namespace) -> int:
    from .morph import resolve_captures, run_morph
    from .registry import registry
    from .splits import data_dir

    spec = registry.method(args.method)
    if spec.track != "multiview":  # before the inputs are rendered (minutes), not after
        raise TexmorphError(f"method {spec.id!r} is on the {spec.track} track: it needs ground-truth endpoint images "
                            "at fixed cameras, which your own objects do not have; use a multiview method "
                            f"({', '.join(s.id for s in registry.methods.all().values() if s.track == 'multiview')})")
    config = spec.make_config(_overrides(args.set))
    if args.frames < 2 or args.size < 8 or args.steps < 2:
        raise TexmorphError(f"need --frames >= 2, --size >= 8 and --steps >= 2, got {args.frames}, {args.size}, "
                            f"{args.steps}")
    bar, cb = _progress_bar("prepare inputs")
    try:
        a, b = resolve_captures(args.source, args.target, data_dir(args.data_dir), cb)
    finally:
        bar.close()
    doc = run_morph(spec, config, a, b, Path(args.out), frames=args.frames, size=args.size, steps=args.steps,
                    fps=args.fps, show_progress=not args.no_progress,
                    inputs_desc={"source": args.source, "target": args.target})
    print(f"morph {args.source} -> {args.target} with {spec.id}: prepared in {doc['prepare_seconds']:.1f} s")
    for k, v in doc["written"].items():
        print(f"  {k}: {v}")
    print(f"  {Path(args.out) / 'morph.json'}")
    return EXIT_OK


def cmd_verify(args: argparse.Namespace) -> int:
    import json

    from .runner import _changed_frames
    from .splits import data_dir, load_split, verify_split

    target = Path(args.target)
    if (target / "run.json").is_file():
        ident = json.loads((target / "run.json").read_text())
        sid, sha = ident.get("split", {}).get("id", ""), ident.get("split", {}).get("sha256", "")
        split = load_split(args.split or sid, data_dir(args.data_dir), build=False)  # checked, never built here
        verify_split(split.root)
        if split.sha256 != sha:
            raise TexmorphError(f"run {target} was made on split {sid!r} with sha256 {sha[:12]}, but the split "
                                f"here is {split.sha256[:12]}: a different build; its scores are not comparable")
        bad_pairs = 0
        for st_path in sorted((target / "pairs").glob("*.json")):
            st = json.loads(st_path.read_text())
            pid = st_path.stem
            if st.get("status") != "ok":
                print(f"{pid}: {st.get('status')} (not checked)")
                continue
            bad = _changed_frames(target / "predictions" / pid, st.get("frames_sha256"), split.pair(pid), split.K)
            how = "hashes" if st.get("frames_sha256") else "presence only (run of before the frame hashes)"
            if bad:
                bad_pairs += 1
                print(f"{pid}: {len(bad)} file(s) missing or changed: {', '.join(bad[:5])}{' ...' if len(bad) > 5 else ''}")
            else:
                print(f"{pid}: ok ({how})")
        print(f"split {split.id} v{split.version}: ok (sha256 {split.sha256[:12]})")
        if bad_pairs:
            print(f"{bad_pairs} pair(s) damaged: `texmorph eval` with the same --out renders them again")
            return EXIT_PAIR_FAILED
        return EXIT_OK
    split = load_split(args.target, data_dir(args.data_dir), build=False)
    verify_split(split.root)
    print(f"split {split.id} v{split.version} at {split.root}: ok (sha256 {split.sha256})")
    return EXIT_OK


def cmd_test_method(args: argparse.Namespace) -> int:
    from .conformance import check_method
    from .registry import registry

    spec = registry.method(args.method)
    split = _load_split(args.split, args.data_dir)
    print(f"texmorph test-method {spec.id} ({spec.track}, v{spec.version}) on {split.id}")
    marks = {"pass": "PASS", "warn": "WARN", "fail": "FAIL"}
    checks = check_method(spec, split, args.pair, overrides=_overrides(args.set), order_check=not args.no_order_check,
                          report=lambda c: print(f"  {marks[c.status]}  {c.name}" + (f": {c.detail}" if c.detail else "")))
    failed = [c for c in checks if c.status == "fail"]
    print(f"{len(checks) - len(failed)}/{len(checks)} checks passed without failure"
          + (f"; {len(failed)} failed" if failed else ""))
    return EXIT_BAD_INPUT if failed else EXIT_OK


def cmd_install_method(args: argparse.Namespace) -> int:
    from .external import ExternalSpec, environment_dir, install_environment
    from .registry import registry

    spec = registry.method(args.method)
    if not isinstance(spec, ExternalSpec) or spec.program is None:
        raise TexmorphError(f"method {spec.id!r} is not an external method (a .toml file): it comes with its "
                            "package, which pip installs")
    if spec.program.environment is None:
        print(f"method {spec.id!r} declares no [env] table: it runs with {spec.program.python or 'its command'} "
              "as it is; nothing to install")
        return EXIT_OK
    had = (environment_dir(spec.program.environment) / "texmorph-env.json").is_file()
    python = install_environment(spec, force=args.force)
    print(f"method {spec.id!r}: {'environment already there' if had and not args.force else 'environment ready'}: "
          f"{python.parent.parent} ({{python}} = {python})")
    return EXIT_OK


def cmd_new_method(args: argparse.Namespace) -> int:
    from .skeleton import write_skeleton

    out = Path(args.out or args.name)
    files = write_skeleton(args.name, out, track=args.track, external=args.external)
    kind = "an external method" if args.external else "a plugin package"
    print(f"wrote {kind} for {args.name!r} ({args.track}) into {out}/:")
    for f in files:
        print(f"  {f.relative_to(out)}")
    if args.external:
        print(f"next: texmorph test-method {out / (args.name + '.toml')}   (creates its virtualenv on first use)")
    else:
        print(f"next: pip install -e {out} && texmorph test-method {args.name}")
    return EXIT_OK


def _warnings_as_lines(command: Any) -> Any:
    """The command's warnings (a refused bundle, rows that cannot be compared) as one
    ``texmorph CMD: warning: ...`` line each on stderr, not Python's file:line form."""
    import functools

    @functools.wraps(command)
    def run(args: argparse.Namespace) -> int:
        import warnings

        with warnings.catch_warnings():
            warnings.showwarning = lambda message, *_, **__: print(f"texmorph {args.command}: warning: {message}",
                                                                    file=sys.stderr)
            return command(args)

    return run


@_warnings_as_lines
def cmd_leaderboard(args: argparse.Namespace) -> int:
    import importlib

    try:
        lb = importlib.import_module("texmorph_leaderboard")
    except ImportError as e:
        raise TexmorphError(f"the leaderboard package is not installed ({e}); pip install -e . in the "
                            "texmorph checkout") from e
    if args.paper:
        import tempfile

        paper = importlib.import_module("texmorph_leaderboard.paper")  # a plugin package: found at run time
        with tempfile.TemporaryDirectory(prefix="texmorph-leaderboard-") as work:  # bundles are re-scored here
            results, _ = lb.collect_with_bundles(args.dir, work, splits=lb.load_splits(args.split))
            for path in paper.write_paper(results, args.paper, strips=_csv(args.strips) or (), camera=args.camera,
                                          splits=args.split, highlight=args.highlight,
                                          study=_study_results(args.study)):
                print(f"wrote {path}")
        return EXIT_OK
    if args.compare:
        if args.format == "latex":
            raise TexmorphError("--compare writes markdown or csv (--format markdown|csv), not latex")
        sys.stdout.write(lb.render_comparison(args.dir, args.compare[0], args.compare[1], args.format,
                                              _csv(args.metrics), splits=args.split))
        return EXIT_OK
    sys.stdout.write(lb.render_leaderboard(args.dir, args.format, _csv(args.metrics), splits=args.split, ci=args.ci,
                                           highlight=args.highlight, study=_study_results(args.study)))
    return EXIT_OK


def _study_results(path: str | None) -> Any:
    """The scores of ``texmorph study-score`` (checked), or None."""
    if path is None:
        return None
    return _study_module().load_study_results(path)


def _study_module() -> Any:
    """texmorph_leaderboard.study, found at run time (a plugin package: the core does not import it)."""
    import importlib

    try:
        return importlib.import_module("texmorph_leaderboard.study")
    except ImportError as e:
        raise TexmorphError(f"the study kit needs the leaderboard package ({e}); pip install -e . in the texmorph "
                            "checkout") from e


@_warnings_as_lines
def cmd_site(args: argparse.Namespace) -> int:
    import importlib

    try:
        site = importlib.import_module("texmorph_leaderboard.site")
    except ImportError as e:
        raise TexmorphError(f"the site needs the leaderboard package with jinja2 and matplotlib ({e}); "
                            "pip install -e . in the texmorph checkout") from e
    index = site.build_site(args.runs, args.out, data_dir=args.data_dir, metrics=_csv(args.metrics),
                            splits=args.split, progress=(lambda msg: print(msg, file=sys.stderr)) if _SHOW_PROGRESS
                            else None, title=args.title, highlight=args.highlight, viewer_mb=args.viewer_mb,
                            study=_study_results(args.study))
    print(f"site: {index} (open it in a browser; it needs no server)")
    return EXIT_OK


def cmd_view(args: argparse.Namespace) -> int:
    from .viewer import open_view

    page = open_view(Path(args.folder), pair=args.pair, out=Path(args.out) if args.out else None,
                     max_gaussians=args.max_gaussians)
    print(f"view: {page} (one file: open it in a browser; it needs no server)")
    if args.serve:
        from .viewer import serve

        print(f"serving {page.parent} on http://127.0.0.1:{args.serve}/{page.name} (Ctrl-C to stop)")
        serve(page, args.serve)
    elif not args.no_open:
        import webbrowser

        webbrowser.open(page.resolve().as_uri())
    return EXIT_OK


@_warnings_as_lines
def cmd_study(args: argparse.Namespace) -> int:
    index = _study_module().build_study(args.runs, args.out, pairs=_csv(args.pairs), methods=_csv(args.methods),
                                        criteria=_csv(args.criteria) or [], repeats=args.repeats, checks=args.checks,
                                        splits=args.split, data_dir=args.data_dir, title=args.title, seed=args.seed)
    print(f"study: {index} (put the folder on any static host, or send it as a zip; participants open index.html, "
          "and their answers download as JSON)")
    return EXIT_OK


def cmd_study_score(args: argparse.Namespace) -> int:
    study = _study_module()
    res = study.score_answers(args.answers, args.study, bootstrap=args.bootstrap,
                              max_failed_checks=args.max_failed_checks, seed=args.seed)
    study.write_study_results(res, Path(args.out))
    sys.stdout.write(study.format_scores(res))
    print(f"results: {args.out}")
    return EXIT_OK


COMMANDS = {"ls": cmd_ls, "build": cmd_build, "show": cmd_show, "eval": cmd_eval, "export": cmd_export, "score": cmd_score,
            "validate": cmd_validate, "pack": cmd_pack, "test-method": cmd_test_method, "morph": cmd_morph,
            "leaderboard": cmd_leaderboard, "site": cmd_site, "verify": cmd_verify,
            "install-method": cmd_install_method, "new-method": cmd_new_method, "view": cmd_view, "study": cmd_study,
            "study-score": cmd_study_score}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] not in COMMANDS and argv[0] in _plugin_commands():
        try:  # a plugin command parses its own arguments (argparse's REMAINDER drops a leading --flag)
            return run_plugin_command(argv[0], argv[1:])
        except TexmorphError as e:
            print(f"texmorph {argv[0]}: error: {e}", file=sys.stderr)
            return EXIT_BAD_INPUT
    parser = _parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return EXIT_BAD_INPUT
    global _SHOW_PROGRESS
    _SHOW_PROGRESS = not getattr(args, "no_progress", False)
    try:
        if args.command not in COMMANDS:
            return run_plugin_command(args.command, args.args)
        return COMMANDS[args.command](args)
    except TexmorphError as e:
        print(f"texmorph {args.command}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as e:
        import errno

        if e.errno in (errno.ENOTDIR, errno.EEXIST, errno.EISDIR, errno.ENAMETOOLONG):
            # e.g. --out below a regular file: the path given cannot be a folder
            where = e.filename or "a path"
            print(f"texmorph {args.command}: error: cannot write {where}: {e.strerror} (a part of the path is a file "
                  "where a folder is needed, or the reverse); choose another --out", file=sys.stderr)
            return EXIT_BAD_INPUT
        if e.errno not in (errno.EACCES, errno.EPERM, errno.EROFS):
            raise
        where = e.filename or "a file"
        print(f"texmorph {args.command}: error: cannot write {where}: {e.strerror}. Choose a writable data folder "
              f"with --data-dir or TEXMORPH_HOME (now {getattr(args, 'data_dir', None) or 'the default'}), and a "
              "writable --out", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"\ntexmorph {args.command}: interrupted; finished work is kept, re-run the same command to resume",
              file=sys.stderr)
        return 130
    except Exception as e:  # a bug of texmorph (or of a plugin): not a failed pair, not bad input
        log = _crash_log(args, argv)
        print(f"texmorph {args.command}: internal error: {type(e).__name__}: {e}\n"
              f"  the traceback is in {log}; please report it with that file", file=sys.stderr)
        return EXIT_INTERNAL


def _crash_log(args: argparse.Namespace, argv: Sequence[str]) -> str:
    """Write the current exception's traceback to a crash log; returns its path."""
    import tempfile
    import time
    import traceback

    from . import __version__

    text = (f"texmorph {__version__}, {time.strftime('%Y-%m-%d %H:%M:%S')}\n$ texmorph {' '.join(argv)}\n\n"
            + traceback.format_exc())
    for folder in (Path(getattr(args, "data_dir", None) or os.environ.get("TEXMORPH_HOME", "~/.cache/texmorph"))
                   .expanduser() / "logs", Path(tempfile.gettempdir())):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / f"crash-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.txt"
            path.write_text(text)
            return str(path)
        except OSError:
            continue
    sys.stderr.write(text)
    return "(could not be written; printed above)"


if __name__ == "__main__":
    sys.exit(main())
