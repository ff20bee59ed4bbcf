"""``texmorph morph`` and ``view``: your own objects morphed, a morph shown in 3D in the browser."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import TexmorphError
from .common import EXIT_OK, data_dir_arg, no_progress_arg, overrides, progress_bar, shows_progress

__all__ = ["add_morph", "cmd_morph", "add_view", "cmd_view"]


def add_morph(sub: Any) -> None:
    mo = sub.add_parser("morph", help="morph two objects of your own: orbit-and-morph MP4, frames, per-t PLYs")
    mo.add_argument("source", help="capture folder, mesh file, GSO folder, photo folder or procedural:CATEGORY[:SEED]")
    mo.add_argument("target", help="the same kinds as SOURCE")
    mo.add_argument("--out", required=True, help="folder to write (morph.mp4, frames/, geometry/, gaussians/)")
    mo.add_argument("--method", default="semmorph3d", help="a multiview method id (default: semmorph3d)")
    mo.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a method config field (repeatable)"
    )
    mo.add_argument("--frames", type=int, default=96, help="video frames: one orbit while t goes 0 -> 1 (default 96)")
    mo.add_argument("--size", type=int, default=256, help="video frame size in pixels (default 256)")
    mo.add_argument("--steps", type=int, default=11, help="times at which PLYs and the strip are written (default 11)")
    mo.add_argument("--fps", type=int, default=24)
    no_progress_arg(mo)
    data_dir_arg(mo)


def add_view(sub: Any) -> None:
    vw = sub.add_parser(
        "view",
        help="an interactive 3D view of a morph (Gaussians and mesh over t) in the browser; "
        "one HTML file, no server needed",
    )
    vw.add_argument(
        "folder", help="a run folder (OUT/<method>/<split>, or its predictions folder) or a `texmorph morph` folder"
    )
    vw.add_argument("--pair", help="for a run folder: the pair to show (default: the first with 3D output)")
    vw.add_argument("--out", help="the HTML file to write (default: FOLDER/viewer[-PAIR].html)")
    vw.add_argument(
        "--max-gaussians",
        type=int,
        help="most Gaussians per t (the most visible are kept; default: "
        "what fits 32 MB of page data, e.g. 128000 per t for 11 times)",
    )
    vw.add_argument("--no-open", action="store_true", help="write the page, do not open a browser")
    vw.add_argument(
        "--serve",
        type=int,
        metavar="PORT",
        help="also serve the page on http://127.0.0.1:PORT/ until Ctrl-C (for a remote machine: "
        "ssh -L PORT:127.0.0.1:PORT)",
    )


def cmd_morph(args: argparse.Namespace) -> int:
    from ..morph import resolve_captures, run_morph
    from ..registry import registry
    from ..splits import data_dir

    spec = registry.method(args.method)
    if spec.track != "multiview":  # before the inputs are rendered (minutes), not after
        raise TexmorphError(
            f"method {spec.id!r} is on the {spec.track} track: it needs ground-truth endpoint images "
            "at fixed cameras, which your own objects do not have; use a multiview method "
            f"({', '.join(s.id for s in registry.methods.all().values() if s.track == 'multiview')})"
        )
    config = spec.make_config(overrides(args.set))
    if args.frames < 2 or args.size < 8 or args.steps < 2:
        raise TexmorphError(
            f"need --frames >= 2, --size >= 8 and --steps >= 2, got {args.frames}, {args.size}, {args.steps}"
        )
    bar, cb = progress_bar("prepare inputs", shows_progress(args))
    try:
        a, b = resolve_captures(args.source, args.target, data_dir(args.data_dir), cb)
    finally:
        bar.close()
    doc = run_morph(
        spec,
        config,
        a,
        b,
        Path(args.out),
        frames=args.frames,
        size=args.size,
        steps=args.steps,
        fps=args.fps,
        show_progress=not args.no_progress,
        inputs_desc={"source": args.source, "target": args.target},
    )
    print(f"morph {args.source} -> {args.target} with {spec.id}: prepared in {doc['prepare_seconds']:.1f} s")
    for k, v in doc["written"].items():
        print(f"  {k}: {v}")
    print(f"  {Path(args.out) / 'morph.json'}")
    return EXIT_OK


def cmd_view(args: argparse.Namespace) -> int:
    from ..viewer import open_view

    page = open_view(
        Path(args.folder), pair=args.pair, out=Path(args.out) if args.out else None, max_gaussians=args.max_gaussians
    )
    print(f"view: {page} (one file: open it in a browser; it needs no server)")
    if args.serve:
        from ..viewer import serve

        print(f"serving {page.parent} on http://127.0.0.1:{args.serve}/{page.name} (Ctrl-C to stop)")
        serve(page, args.serve)
    elif not args.no_open:
        import webbrowser

        webbrowser.open(page.resolve().as_uri())
    return EXIT_OK
