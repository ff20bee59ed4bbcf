"""Masks that agree across views: a voted visual hull of the first masks, and each view's
mask refined against the hull's silhouette (docs/phone_captures.md, "Computed masks").

Per-view GrabCut has no reason to agree across views: one photo loses the jaw, another
keeps a piece of the stand. With the cameras known, the masks describe one 3D shape. A
voxel of the object's box is kept when it falls inside the mask in at least ``vote`` of
the views that see it (a part lost in a few views survives; a piece of background that a
few views keep does not), or when it holds a sparse object point; the largest connected
part is the object. Its silhouette in each view then seeds GrabCut again (sure foreground
well inside the silhouette, probable foreground inside it, probable background in a band
around it, sure background beyond), and the refined masks vote for the next round.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from texmorph.errors import TexmorphError

from .geometry import project_view
from .masks import grabcut_from_seeds
from .model import Reconstruction

__all__ = ["HullMasks", "hull_masks", "voted_hull", "hull_silhouette"]


class HullMasks(dict):
    """``{photo name: bool [H, W] mask}`` with ``stats`` (rounds, voxels, seconds)."""

    stats: dict[str, Any]


def _grid(points: np.ndarray, cells: int, margin: float) -> tuple[np.ndarray, float, tuple[int, int, int]]:
    """Voxel centres ``[N, 3]`` over the points' robust box grown by ``margin`` of its size,
    the voxel size and the grid shape (``cells`` along the longest side)."""
    lo, hi = np.percentile(points, 1, axis=0), np.percentile(points, 99, axis=0)
    ext = hi - lo
    lo, hi = lo - margin * ext.max(), hi + margin * ext.max()
    size = float((hi - lo).max() / cells)
    shape = tuple(int(np.ceil((hi[i] - lo[i]) / size)) for i in range(3))
    axes = [lo[i] + size * (np.arange(shape[i]) + 0.5) for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return centres, size, shape  # type: ignore[return-value]


def voted_hull(
    rec: Reconstruction,
    masks: Mapping[str, np.ndarray],
    object_points: np.ndarray,
    *,
    cells: int = 96,
    margin: float = 0.25,
    vote: float = 0.95,
    min_views: int = 3,
) -> tuple[np.ndarray, float]:
    """Centres ``[V, 3]`` of the voxels of the voted visual hull, and the voxel size.

    ``masks[name]`` bool ``[H, W]`` at the photo's size; ``object_points`` ``[P, 3]`` sparse
    points on the object (they bound the box and are kept as evidence)."""
    from scipy import ndimage

    if len(object_points) < 10:
        raise TexmorphError(
            f"voted_hull: {len(object_points)} object points; at least 10 are needed to place the "
            "object's box (was the capture reconstructed?)"
        )
    centres, size, shape = _grid(object_points, cells, margin)
    inside = np.zeros(len(centres), np.int32)
    seen = np.zeros(len(centres), np.int32)
    for v in rec.views:
        m = masks[v.name]
        xy, _, ok = project_view(v, centres)
        ij = np.floor(xy[ok]).astype(int)
        inside[ok] += m[ij[:, 1], ij[:, 0]]
        seen[ok] += 1
    occ = (seen >= min_views) & (inside >= vote * np.maximum(seen, 1))
    lo = centres.min(0) - size / 2
    idx = np.floor((object_points - lo) / size).astype(int)
    good = np.all((idx >= 0) & (idx < np.array(shape)), axis=1)
    flat = np.ravel_multi_index(idx[good].T, shape)
    occ[flat] = True  # a voxel that holds a sparse object point is object
    grid = occ.reshape(shape)
    lab, n = ndimage.label(grid)
    if n > 1:  # the largest connected part is the object; stray voxels of background go
        counts = np.bincount(lab.ravel())
        counts[0] = 0
        grid = lab == int(np.argmax(counts))
    grid = ndimage.binary_fill_holes(grid)
    return centres[grid.ravel()], size


def hull_silhouette(view: Any, centres: np.ndarray, size: float, scale: float) -> np.ndarray:
    """The hull's silhouette in ``view`` at ``scale`` of the photo's size: bool ``[h, w]``.
    Each voxel is drawn as a disc of its projected half-diagonal (the median over voxels)."""
    import cv2

    w, h = max(1, round(view.width * scale)), max(1, round(view.height * scale))
    sil = np.zeros((h, w), np.uint8)
    xy, depth, ok = project_view(view, centres)
    if not ok.any():
        return sil.astype(bool)
    f = float(view.K[0, 0]) * scale
    r = max(1, int(round(np.median(0.87 * size * f / depth[ok]))))
    ij = np.floor(xy[ok] * scale).astype(int)
    ij = np.clip(ij, 0, [w - 1, h - 1])
    sil[ij[:, 1], ij[:, 0]] = 1
    sil = cv2.dilate(sil, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    return sil.astype(bool)


def _refine(
    rgb: np.ndarray, sil: np.ndarray, seeds_xy: np.ndarray, scale: float, band: float, iterations: int
) -> np.ndarray:
    """GrabCut of one photo (at the silhouette's size) seeded by the hull's silhouette and the
    object points; bool ``[h, w]``."""
    import cv2

    h, w = sil.shape
    small = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA) if (w, h) != rgb.shape[1::-1] else rgb.copy()
    ys, xs = np.nonzero(sil)
    if len(xs) < 16:
        return np.zeros((h, w), bool)
    r = max(2, int(round(band * max(np.ptp(xs) + 1, np.ptp(ys) + 1))))
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    s8 = sil.astype(np.uint8)
    gc = np.full((h, w), cv2.GC_BGD, np.uint8)
    gc[cv2.dilate(s8, k) == 1] = cv2.GC_PR_BGD
    gc[s8 == 1] = cv2.GC_PR_FGD
    core = cv2.erode(s8, k) == 1
    gc[core] = cv2.GC_FGD
    pts = np.round(np.asarray(seeds_xy).reshape(-1, 2) * scale - 0.5).astype(int)
    pts = pts[(pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)]
    gc[pts[:, 1], pts[:, 0]] = cv2.GC_FGD
    # the component(s) that overlap the silhouette's core are the object
    return grabcut_from_seeds(small, gc, core if core.any() else s8 == 1, iterations) == 1


def hull_masks(
    rec: Reconstruction,
    images_dir: str | Path,
    masks: Mapping[str, np.ndarray],
    object_points: np.ndarray,
    seeds: Mapping[str, np.ndarray] | None = None,
    *,
    rounds: int = 2,
    cells: int = 96,
    vote: float = 0.95,
    band: float = 0.03,
    work_size: int = 640,
    iterations: int = 4,
    progress: Callable[[int, int, str], None] | None = None,
) -> HullMasks:
    """Masks of every view of ``rec`` made consistent with each other (module docstring).

    ``masks``: the first masks (e.g. GrabCut per view), bool ``[H, W]`` at the photos' size;
    ``object_points`` ``[P, 3]``: sparse points on the object; ``seeds[name]`` ``[N, 2]``:
    their pixels per photo (sure foreground). ``rounds`` hull-then-refine rounds; the hull
    has ``cells`` voxels along its longest side; GrabCut runs at ``work_size`` px on the
    long side with a probable band of ``band`` of the silhouette's size.
    """
    import cv2
    from PIL import Image

    if rounds < 1:
        raise TexmorphError(f"hull_masks: rounds must be >= 1, got {rounds}")
    missing = [v.name for v in rec.views if v.name not in masks]
    if missing:
        raise TexmorphError(
            f"hull_masks: no first mask for {len(missing)} views ({missing[:5]}); masks given for {len(masks)}"
        )
    t0 = time.perf_counter()
    photos = {}
    for v in rec.views:
        with Image.open(Path(images_dir) / v.name) as im:
            photos[v.name] = np.asarray(im.convert("RGB"))
    current = {v.name: np.asarray(masks[v.name], bool) for v in rec.views}
    stats: dict[str, Any] = {"rounds": rounds, "cells": cells, "vote": vote, "band": band, "voxels": []}
    total = rounds * len(rec.views)
    for rnd in range(rounds):
        centres, size = voted_hull(rec, current, object_points, cells=cells, vote=vote)
        stats["voxels"].append(int(len(centres)))
        nxt = {}
        for k, v in enumerate(rec.views):
            scale = min(1.0, work_size / max(v.width, v.height))
            sil = hull_silhouette(v, centres, size, scale)
            fg = _refine(photos[v.name], sil, (seeds or {}).get(v.name, np.zeros((0, 2))), scale, band, iterations)
            if scale < 1:
                fg = cv2.resize(fg.astype(np.float32), (v.width, v.height), interpolation=cv2.INTER_LINEAR) >= 0.5
            nxt[v.name] = fg
            if progress:
                progress(rnd * len(rec.views) + k + 1, total, f"consistent masks, round {rnd + 1}: {v.name}")
        current = nxt
    out = HullMasks(current)
    out.stats = {**stats, "seconds": round(time.perf_counter() - t0, 1)}
    return out
