"""``texmorph build``, ``show``, ``export`` and ``verify``: split folders built, drawn, exported and checked."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..errors import TexmorphError
from .common import (
    EXIT_OK,
    EXIT_PAIR_FAILED,
    data_dir_arg,
    executor_args,
    load_split_shown,
    no_progress_arg,
    overrides,
    progress_bar,
    ray_options,
    shows_progress,
)

__all__ = ["add_build", "cmd_build", "add_show", "cmd_show", "add_export", "cmd_export", "add_verify", "cmd_verify"]


def add_build(sub: Any) -> None:
    b = sub.add_parser("build", help="build a split (rendered ground truth) into the data directory")
    which = b.add_mutually_exclusive_group(required=True)
    which.add_argument("--split", help="split id (see `texmorph ls splits`)")
    which.add_argument(
        "--pairs",
        metavar="FILE.yaml",
        help="build a custom split from your own objects (see docs/datasets.md); needs --name",
    )
    b.add_argument("--name", help="id of the custom split built from --pairs")
    b.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a render setting of a custom split (repeatable)",
    )
    b.add_argument("--force", action="store_true", help="rebuild even if already built")
    data_dir_arg(b)
    no_progress_arg(b)
    executor_args(b, "object render")


def add_show(sub: Any) -> None:
    sh = sub.add_parser("show", help="contact sheet of a split's sources and targets (PNG)")
    sh.add_argument("--split", required=True)
    sh.add_argument("--out", required=True, help="PNG file to write")
    sh.add_argument("--per-row", type=int, default=4, help="pairs per row (default 4)")
    data_dir_arg(sh)
    no_progress_arg(sh)


def add_export(sub: Any) -> None:
    x = sub.add_parser("export", help="write a split in the public layout for third-party methods")
    x.add_argument("--split", required=True)
    x.add_argument("--out", required=True, help="new folder to write")
    x.add_argument(
        "--track",
        choices=("multiview", "image-pair"),
        help="write only what a method of this track may see (no ground truth); default: the whole "
        "split, ground truth included, to score locally",
    )
    data_dir_arg(x)
    no_progress_arg(x)


def add_verify(sub: Any) -> None:
    vf = sub.add_parser(
        "verify",
        help="check a split (its files against the sha256 recorded at build) or a run "
        "folder (its split and every finished pair's frames against their hashes)",
    )
    vf.add_argument("target", help="split id, split folder, or run folder (OUT/<method>/<split>, with run.json)")
    vf.add_argument(
        "--split",
        help="for a run folder: the split (id or folder) it was made on (default: the id its run.json records)",
    )
    data_dir_arg(vf)


def cmd_build(args: argparse.Namespace) -> int:
    import contextlib
    import time

    from ..splits import data_dir

    t0 = time.perf_counter()
    ray = ray_options(args)
    with contextlib.ExitStack() as stack:
        if ray is not None:  # the objects' renders become Ray tasks (texmorph_datasets.render_exec.RayRenders)
            from ..executor import use_ray

            args.data_dir = str(data_dir(args.data_dir).resolve())  # workers may start elsewhere
            stack.enter_context(use_ray(ray, args.data_dir))
        root = _build(args)
    from ..types import Split

    split = Split.load(root)
    print(
        f"split {split.id!r} v{split.version}: {len(split.pairs)} pairs at "
        f"{split.resolution[0]}x{split.resolution[1]}, K={split.K}, sha256 {split.sha256}\n  {root}  "
        f"({time.perf_counter() - t0:.1f} s)"
    )
    failed = split.meta.get("failed_entries") or []
    if failed:  # in full, not only as a fragment of the progress bar
        print(f"{len(failed)} pair(s) of the pairs file were not built:", file=sys.stderr)
        for f in failed:
            print(f"  {f.get('pair')}: {f.get('error')}", file=sys.stderr)
    return EXIT_OK


def _build(args: argparse.Namespace) -> Path:
    from ..registry import registry
    from ..splits import build_split, data_dir

    if args.pairs:
        from ..splits import build_custom_split

        if not args.name:
            raise TexmorphError("--pairs needs --name (the id of the split to build)")
        bar, cb = progress_bar(f"build {args.name}", shows_progress(args))
        try:
            root = build_custom_split(args.pairs, args.name, data_dir(args.data_dir), cb, overrides(args.set))
        finally:
            bar.close()
    else:
        from ..splits import split_dir, verify_split

        spec = registry.split(args.split)
        root = split_dir(spec, data_dir(args.data_dir))
        if (root / "split.json").is_file() and not args.force:
            verify_split(root)  # a damaged split is refused with the files and the --force command, never shown as ok
            print(f"split {spec.id!r} is already built; its files match its sha256", file=sys.stderr)
            return root
        bar, cb = progress_bar(f"build {spec.id}", shows_progress(args))
        try:
            root = build_split(spec, data_dir(args.data_dir), cb, force=args.force)
        finally:
            bar.close()
    return root


def cmd_show(args: argparse.Namespace) -> int:
    from ..sheets import save_png, split_sheet

    split = load_split_shown(args.split, args.data_dir, shows_progress(args))
    save_png(Path(args.out), split_sheet(split, per_row=args.per_row))
    print(f"wrote {args.out}: {len(split.pairs)} pairs of split {split.id!r} (source | target, first eval camera)")
    return EXIT_OK


def cmd_export(args: argparse.Namespace) -> int:
    from ..export import export_split

    split = load_split_shown(args.split, args.data_dir, shows_progress(args))
    out = export_split(split, args.out, track=args.track)
    what = f"the inputs of the {args.track} track" if args.track else "inputs and ground truth"
    print(f"exported split {split.id!r} ({len(split.pairs)} pairs, sha256 {split.sha256[:12]}; {what}) to {out}")
    return EXIT_OK


def cmd_verify(args: argparse.Namespace) -> int:
    from ..runfolder import RunFolder
    from ..splits import data_dir, load_split, verify_split

    target = Path(args.target)
    if (target / "run.json").is_file():
        folder = RunFolder(target)
        ident = folder.identity()
        sid, sha = ident.get("split", {}).get("id", ""), ident.get("split", {}).get("sha256", "")
        split = load_split(args.split or sid, data_dir(args.data_dir), build=False)  # checked, never built here
        verify_split(split.root)
        if split.sha256 != sha:
            raise TexmorphError(
                f"run {target} was made on split {sid!r} with sha256 {sha[:12]}, but the split "
                f"here is {split.sha256[:12]}: a different build; its scores are not comparable"
            )
        bad_pairs = 0
        for check in folder.check(split):
            if check.status != "ok":
                print(f"{check.pair}: {check.status} (not checked)")
            elif check.changed:
                bad_pairs += 1
                shown = ", ".join(check.changed[:5]) + (" ..." if len(check.changed) > 5 else "")
                print(f"{check.pair}: {len(check.changed)} file(s) missing or changed: {shown}")
            else:
                how = "hashes" if check.by_hashes else "presence only (run of before the frame hashes)"
                print(f"{check.pair}: ok ({how})")
        print(f"split {split.id} v{split.version}: ok (sha256 {split.sha256[:12]})")
        if bad_pairs:
            print(f"{bad_pairs} pair(s) damaged: `texmorph eval` with the same --out renders them again")
            return EXIT_PAIR_FAILED
        return EXIT_OK
    split = load_split(args.target, data_dir(args.data_dir), build=False)
    verify_split(split.root)
    print(f"split {split.id} v{split.version} at {split.root}: ok (sha256 {split.sha256})")
    return EXIT_OK
