"""``texmorph fit CAPTURE_DIR --out splat.ply``: fit one capture, report held-out quality.

Wired into the core CLI as ``texmorph fit`` by :data:`texmorph_gaussians.commands.FIT` (the core calls
:func:`fit_command` lazily). The command is the engine's caller: it alone looks up the data folder
(``$TEXMORPH_HOME``), for the default cache folder it passes on.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from texmorph.errors import TexmorphError

from .errors import GaussianError

__all__ = ["fit_command", "side_by_side"]


def side_by_side(truth: np.ndarray, renders: np.ndarray, max_views: int = 4, gap: int = 2) -> np.ndarray:
    """One picture ``[rows * H, 2 W, 3]``: ground truth | render, one row per view."""
    rows = []
    for t, r in list(zip(truth, renders))[:max_views]:
        sep = np.ones((t.shape[0], gap, 3), np.float32)
        rows.append(np.concatenate([t, sep, r], 1))
        rows.append(np.ones((gap, rows[-1].shape[1], 3), np.float32))
    return np.concatenate(rows[:-1], 0)


def _parser() -> argparse.ArgumentParser:
    from .fitting.config import PRESETS

    p = argparse.ArgumentParser(
        prog="texmorph fit",
        description="Fit 3D Gaussians to a capture (NeRF-synthetic folder), print PSNR/SSIM on views never "
        "trained on, write a 3DGS PLY.",
    )
    p.add_argument("capture_dir", help="capture folder (transforms_train.json + RGBA images)")
    p.add_argument("--out", required=True, help="output PLY (standard 3DGS layout)")
    p.add_argument(
        "--preset",
        default="default",
        choices=sorted(PRESETS),
        help="fit preset (test: 64 px, < 1 min; default: 128 px, <= 10 min on 2 CPU cores; quality: for a GPU)",
    )
    p.add_argument("--seed", type=int, default=None, help="random seed (default: the preset's, 0)")
    p.add_argument("--iterations", type=int, default=None, help="override the preset's number of steps")
    p.add_argument(
        "--cache-dir",
        default=None,
        help="fit cache (default: $TEXMORPH_HOME/gaussians); a repeated fit is read from it",
    )
    p.add_argument("--no-cache", action="store_true", help="always fit afresh (no cache read or write)")
    p.add_argument(
        "--eval-capture", default=None, help="capture of evaluation views; without it every 8th input view is held out"
    )
    p.add_argument("--views-out", default=None, help="PNG: ground truth | render for a few held-out views")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def fit_command(argv: list[str]) -> int:
    """Entry point of ``texmorph fit``; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        return _run(args)
    except TexmorphError as e:
        print(f"texmorph fit: error: {e}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    import torch

    from texmorph.home import data_dir
    from texmorph.imageio import write_rgba
    from texmorph.types import Capture

    from .fitting.cache import cache_dir_in, ply_comments_for
    from .fitting.config import preset
    from .fitting.evaluation import fit_and_evaluate
    from .ply import write_ply

    cfg = preset(args.preset)
    changes = {}
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.iterations is not None:
        if args.iterations < 0:
            raise GaussianError(f"--iterations must be >= 0, got {args.iterations}")
        changes["iterations"] = args.iterations
    cfg = dataclasses.replace(cfg, **changes)
    capture = Capture.load(args.capture_dir)
    eval_views = Capture.load(args.eval_capture) if args.eval_capture else None
    if eval_views is None and len(capture) < 2:
        raise GaussianError(
            f"{args.capture_dir} has {len(capture)} view(s); holding out every 8th view needs "
            "at least 2 (or give --eval-capture)"
        )
    cache = None if args.no_cache else (Path(args.cache_dir) if args.cache_dir else cache_dir_in(data_dir()))
    device = "cuda (gsplat)" if cfg.backend in ("auto", "gsplat") and torch.cuda.is_available() else "cpu"
    print(f"fitting {capture.root} ({len(capture)} views) with preset {cfg.name!r}, seed {cfg.seed}, on {device}")
    rep = fit_and_evaluate(capture, cfg, eval_views=eval_views, progress=not args.no_progress, cache_dir=cache)
    out = write_ply(args.out, rep.gaussians, comments=ply_comments_for(cfg))
    when = f"{rep.seconds:.1f} s" if rep.seconds > 0 else "from the cache"
    print(f"{rep.gaussians.n} Gaussians ({when}) trained on {rep.n_train} views -> {out}")
    print("seconds per stage: " + ", ".join(f"{k} {v:.2f}" for k, v in rep.stage_seconds.items() if v > 0))
    if rep.eval is None:
        print("no held-out views: nothing to evaluate")
        return 0
    print(
        f"held-out PSNR {rep.eval.psnr:.2f} dB, SSIM {rep.eval.ssim:.4f} on {rep.n_eval} views "
        f"({rep.eval_source}, background {list(cfg.background)})"
    )
    for k, (p, s) in enumerate(rep.eval.per_view):
        print(f"  view {k}: PSNR {p:.2f} dB, SSIM {s:.4f}")
    if args.views_out:
        pic = side_by_side(rep.eval.truth, rep.eval.renders)
        write_rgba(Path(args.views_out), np.concatenate([pic, np.ones_like(pic[..., :1])], -1))
        print(f"ground truth | render -> {args.views_out}")
    return 0
