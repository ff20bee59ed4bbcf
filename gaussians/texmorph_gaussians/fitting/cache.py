"""The cache of fits: ``fit_cached`` stores a fit per capture content hash and config hash
(``<capture hash>-<config hash>.ply`` with a ``.json`` record beside it: config, versions,
count, seconds and ``stage_seconds``), one fitter per entry across processes (an ``flock``),
and resumes an interrupted fit from its checkpoint; ``fit_endpoints`` fits a pair's two
objects through it. The cache folder is the caller's (texmorph's methods pass
``$TEXMORPH_HOME/gaussians``): the engine looks up no data folder.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch

from texmorph.filelock import exclusive
from texmorph.types import Capture

from ..model import Gaussians
from ..ply import read_ply, write_ply
from ..rendering.frontend import resolve_backend
from ..threads import kernel_threads, serial_torch_ops
from . import train as training
from .config import FIT_VERSION, FitConfig, capture_hash, config_hash
from .train import Progress

__all__ = [
    "fit_cached",
    "cache_path",
    "cache_dir_in",
    "ply_comments_for",
    "fit_cached_with_hit",
    "fit_endpoints",
    "EndpointFits",
]


def cache_dir_in(data_dir: str | os.PathLike) -> Path:
    """The fit cache's folder inside a data folder (texmorph's ``$TEXMORPH_HOME``): ``<data_dir>/gaussians``."""
    return Path(data_dir) / "gaussians"


def fit_cached(
    capture: Capture, config: FitConfig, cache_dir: str | os.PathLike, progress: bool | Progress = True
) -> Gaussians:
    """``fit`` with a cache: ``cache_dir/<capture hash>-<config hash>.ply``; an interrupted fit
    resumes from its checkpoint. ``progress`` is ``fit``'s (a callable also hears of a cache hit,
    and of a wait for another process fitting the same object)."""
    return fit_cached_with_hit(capture, config, cache_dir, progress)[0]


def cache_path(capture: Capture, config: FitConfig, cache_dir: str | os.PathLike) -> Path:
    """Where :func:`fit_cached` stores the fit of ``capture`` with ``config`` (its stem is the fit's id)."""
    return Path(cache_dir) / f"{capture_hash(capture)[:20]}-{config_hash(config)[:12]}.ply"


def ply_comments_for(config: FitConfig) -> list[str]:
    """PLY header comments that say how to render a fit: its rasterize mode, preset and version."""
    return [f"rasterize_mode {config.rasterize_mode}", f"fit preset {config.name}, FIT_VERSION {FIT_VERSION}"]


def fit_cached_with_hit(
    capture: Capture,
    config: FitConfig,
    cache_dir: str | os.PathLike,
    progress: bool | Progress,
    stage_seconds: dict[str, float] | None = None,
) -> tuple[Gaussians, bool]:
    """The cached fit and whether it was a hit (fit_cached's work, with what fit_and_evaluate
    needs to know); ``stage_seconds`` gets ``cache_read`` on a hit, the fit's stages and
    ``cache_write`` otherwise."""
    times = stage_seconds if stage_seconds is not None else {}
    ply = cache_path(capture, config, cache_dir)
    root, stem = ply.parent, ply.stem
    tell = progress if callable(progress) else (lambda done, total, msg: None)
    if ply.is_file():
        tell(0, 0, f"reading the cached fit {ply.name}")
        return _read_entry(ply, times), True
    root.mkdir(parents=True, exist_ok=True)
    # one fitter per entry (two pairs of a split on two Ray workers fit an object once); others wait, then read its PLY
    with exclusive(root / f"{stem}.lock", lambda: tell(0, 0, "waiting for another process fitting this object")):
        if ply.is_file():
            tell(0, 0, f"reading the cached fit {ply.name}")
            return _read_entry(ply, times), True
        return _fit_into_cache(capture, config, ply, progress, times), False


def _read_entry(ply: Path, stage_seconds: dict[str, float]) -> Gaussians:
    """A cache hit, timed: reading a large fit is a cost too."""
    t0 = time.perf_counter()
    g = read_ply(ply)
    stage_seconds["cache_read"] = time.perf_counter() - t0
    return g


def _fit_into_cache(
    capture: Capture, config: FitConfig, ply: Path, progress: bool | Progress, stage_seconds: dict[str, float]
) -> Gaussians:
    """Fit into the cache entry ``ply`` (under its lock): resumable checkpoints beside it while
    it runs, then its JSON record, the PLY last; ``stage_seconds`` gets the fit's stages and
    ``cache_write`` (writing the PLY), as the record does."""
    root, stem = ply.parent, ply.stem
    t0 = time.perf_counter()
    ckpt = root / f"{stem}.checkpoint"
    # training.fit looked up now, not at import: a replaced fit is the one called
    g = training.fit(capture, config, progress=progress, checkpoint_dir=ckpt, stage_seconds=stage_seconds)
    t1 = time.perf_counter()
    partial = root / f"{stem}.ply.partial"  # the PLY under another name first: the record says what it cost
    write_ply(partial, g, comments=ply_comments_for(config))
    stage_seconds["cache_write"] = time.perf_counter() - t1
    meta = {
        "capture": str(capture.root),
        "config": config.to_json(),
        "fit_version": FIT_VERSION,
        "seconds": round(t1 - t0, 2),
        "n_gaussians": g.n,
        "torch": torch.__version__,
        "stage_seconds": {k: round(v, 3) for k, v in stage_seconds.items()},
    }
    (root / f"{stem}.json").write_text(json.dumps(meta, indent=2) + "\n")
    os.replace(partial, ply)  # last (atomic): a PLY in the cache is a finished fit
    for p in ckpt.glob("*"):
        p.unlink()
    ckpt.rmdir()
    return read_ply(ply)  # what a later cache hit returns (float32 PLY), bit for bit


@dataclass(frozen=True, eq=False)
class EndpointFits:
    """The fits of a pair's two objects, A's then B's."""

    gaussians: tuple[Gaussians, Gaussians]
    ids: tuple[str, str]  # their cache entries' stems (capture hash, config hash): what later caches key on
    seconds: tuple[float, float]  # wall time of each (a cache hit: the read); they overlap if fitted side by side


def fit_endpoints(
    source: Capture,
    target: Capture,
    config: FitConfig,
    cache_dir: str | os.PathLike,
    progress: Callable[[int, int, str], None],
) -> EndpointFits:
    """Fit both objects of a pair through the cache (a split's pairs that share an object fit it
    once), telling ``progress`` which one (``fit_a``, ``fit_b``) each message is about: the
    prologue of every method that starts from Gaussian fits of A and B.

    When neither is cached, the fits run on the CPU and the kernels have two threads or more
    (:func:`~texmorph_gaussians.threads.kernel_threads`), the two fits run side by side in two
    threads, each with torch and its kernels at one thread: most of a fit's step is one
    thread's work, so two fits fill two cores that one fit leaves half idle
    (benchmarks/logs/fit-speed-2026-12-21.md). A fit is the same bits either way (its result
    does not depend on the thread count)."""
    caps = (("fit_a", source), ("fit_b", target))

    def one(name: str, cap: Capture) -> tuple[Gaussians, str, float]:
        progress(0, 1, f"{name}: Gaussian fit ({config.name}, cached per object)")
        t0 = time.perf_counter()
        g = fit_cached(cap, config, cache_dir, lambda d, n, m: progress(d, n, f"{name}: {m}"))
        return g, cache_path(cap, config, cache_dir).stem, time.perf_counter() - t0

    paths = [cache_path(cap, config, cache_dir) for _, cap in caps]
    side_by_side = (
        resolve_backend(config.backend) == "cpu"
        and kernel_threads() >= 2
        and paths[0] != paths[1]
        and not any(p.is_file() for p in paths)
    )
    if side_by_side:
        from concurrent.futures import ThreadPoolExecutor

        def alone(name: str, cap: Capture) -> tuple[Gaussians, str, float]:
            with serial_torch_ops(kernels=1):
                return one(name, cap)

        with serial_torch_ops(), ThreadPoolExecutor(2, thread_name_prefix="texmorph-fit") as pool:
            futures = [pool.submit(alone, name, cap) for name, cap in caps]
            done = [f.result() for f in futures]
    else:
        done = [one(name, cap) for name, cap in caps]
    (ga, ida, sa), (gb, idb, sb) = done
    return EndpointFits((ga, gb), (ida, idb), (sa, sb))
