"""The cache of fits: ``fit_cached`` stores a fit per capture content hash and config hash
(``<capture hash>-<config hash>.ply`` with a ``.json`` record beside it), one fitter per
entry across processes (an ``flock``), and resumes an interrupted fit from its checkpoint.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from pathlib import Path

import torch

from texmorph.types import Capture

from . import fitting
from .fitting import FIT_VERSION, FitConfig, capture_hash, config_hash
from .model import Gaussians
from .ply import read_ply, write_ply

__all__ = ["fit_cached", "cache_path", "default_cache_dir", "ply_comments_for"]


def default_cache_dir() -> Path:
    from texmorph.splits import data_dir

    return data_dir() / "gaussians"


def fit_cached(capture: Capture, config: FitConfig, cache_dir: str | os.PathLike | None = None,
               progress: bool = True) -> Gaussians:
    """``fit`` with a cache: ``cache_dir/<capture hash>-<config hash>.ply`` (default
    ``$TEXMORPH_HOME/gaussians``); an interrupted fit resumes from its checkpoint."""
    return _fit_cached(capture, config, cache_dir, progress)[0]


def cache_path(capture: Capture, config: FitConfig, cache_dir: str | os.PathLike | None = None) -> Path:
    """Where :func:`fit_cached` stores the fit of ``capture`` with ``config``."""
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return root / f"{capture_hash(capture)[:20]}-{config_hash(config)[:12]}.ply"


def ply_comments_for(config: FitConfig) -> list[str]:
    """PLY header comments that say how to render a fit: its rasterize mode, preset and version."""
    return [f"rasterize_mode {config.rasterize_mode}", f"fit preset {config.name}, FIT_VERSION {FIT_VERSION}"]


def _fit_cached(capture: Capture, config: FitConfig, cache_dir: str | os.PathLike | None,
                progress: bool) -> tuple[Gaussians, bool]:
    """The cached fit and whether it was a hit (fit_cached's work, with what fit_and_evaluate needs to know)."""
    ply = cache_path(capture, config, cache_dir)
    root, stem = ply.parent, ply.stem
    if ply.is_file():
        return read_ply(ply), True
    root.mkdir(parents=True, exist_ok=True)
    with _cache_lock(root / f"{stem}.lock"):  # one fitter per entry; others wait, then read its PLY
        if ply.is_file():
            return read_ply(ply), True
        return _fit_into_cache(capture, config, ply, progress), False


@contextlib.contextmanager
def _cache_lock(path: Path):
    """An exclusive ``flock`` on ``path`` (blocking; released by the kernel if the process dies):
    two processes fitting the same object, e.g. two pairs of a split on two Ray workers, fit it once."""
    import fcntl

    with open(path, "a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _fit_into_cache(capture: Capture, config: FitConfig, ply: Path, progress: bool) -> Gaussians:
    """Fit into the cache entry ``ply`` (under its lock): resumable checkpoints beside it while
    it runs, then its JSON record, the PLY last."""
    root, stem = ply.parent, ply.stem
    t0 = time.perf_counter()
    ckpt = root / f"{stem}.checkpoint"
    g = fitting.fit(capture, config, progress=progress, checkpoint_dir=ckpt)  # looked up now: a patched fit
    meta = {"capture": str(capture.root), "config": config.to_json(), "fit_version": FIT_VERSION,
            "seconds": round(time.perf_counter() - t0, 2), "n_gaussians": g.n, "torch": torch.__version__}
    (root / f"{stem}.json").write_text(json.dumps(meta, indent=2) + "\n")
    write_ply(ply, g, comments=ply_comments_for(config))  # last (atomic): a PLY in the cache is a finished fit
    for p in ckpt.glob("*"):
        p.unlink()
    ckpt.rmdir()
    return read_ply(ply)  # what a later cache hit returns (float32 PLY), bit for bit
