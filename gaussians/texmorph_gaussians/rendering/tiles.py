"""The compiled kernels of the CPU rasterizer: tile binning, compositing and its gradient.

Compiled with numba on first use (``cache=True``: later processes load the machine code
from ``__pycache__``) and run with the GIL released, one Python thread per slice of the
tiles, so the image is shared by :func:`~texmorph_gaussians.threads.kernel_threads` cores. Every kernel walks
the Gaussians in depth order and, inside each, the pixels of its footprint box that lie
in the tile: only (pixel, Gaussian) pairs of the box are ever tested, no pair list is
built and nothing is sorted. The semantics are those of :mod:`.rasterize` (and of the
dense twin, :mod:`.reference`); all arithmetic is float64 whatever the scene's dtype.

Determinism: a tile's pixels and a tile-list entry's gradient are written by one thread
only, and :func:`reduce_entries` sums the entries of each Gaussian in list order, so the
result does not depend on the number of threads.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = [
    "TILE",
    "BOX_SLACK",
    "footprint_boxes",
    "bin_tiles",
    "composite_tiles",
    "composite_grad_tiles",
    "reduce_entries",
]

TILE = 16  # pixels per tile side


BOX_SLACK = 1e-4  # px each side of a footprint box: a superset, the exact d^2 test decides


@numba.njit(cache=True, nogil=True, error_model="numpy")
def footprint_boxes(idx, means2d, cov2d, thr, W, H):  # pragma: no cover - compiled
    """The footprint boxes ``[R, 4]`` (x0, x1, y0, y1 of the pixels, inclusive, int64; empty
    where ``x1 < x0`` or ``y1 < y0``) of the Gaussians ``idx`` ``[R]``: the pixels whose
    centre lies within ``sqrt(thr cov)`` of the mean on each axis (the bounding box of the
    ellipse ``d^2 <= thr``), widened by ``BOX_SLACK``; and their pixel counts ``[R]``.
    Centres far outside the image are clamped for the box only (the box stays a superset)."""
    R = idx.shape[0]
    box = np.empty((R, 4), np.int64)
    counts = np.empty(R, np.int64)
    lim = 4.0 * max(W, H) + 16.0
    for r in range(R):
        n = idx[r]
        k = np.sqrt(thr[n])
        ex, ey = k * np.sqrt(cov2d[n, 0]) + BOX_SLACK, k * np.sqrt(cov2d[n, 2]) + BOX_SLACK
        mx, my = min(max(means2d[n, 0], -lim), lim), min(max(means2d[n, 1], -lim), lim)
        x0 = int(min(max(np.ceil(mx - ex - 0.5), 0.0), W))
        x1 = int(min(max(np.floor(mx + ex - 0.5), -1.0), W - 1.0))
        y0 = int(min(max(np.ceil(my - ey - 0.5), 0.0), H))
        y1 = int(min(max(np.floor(my + ey - 0.5), -1.0), H - 1.0))
        box[r, 0], box[r, 1], box[r, 2], box[r, 3] = x0, x1, y0, y1
        counts[r] = max(x1 - x0 + 1, 0) * max(y1 - y0 + 1, 0)
    return box, counts


@numba.njit(cache=True, nogil=True, error_model="numpy")
def bin_tiles(box, ntx, nty):  # pragma: no cover - compiled
    """Tile lists of the boxes ``box`` ``[R, 4]`` (x0, x1, y0, y1, int64, inclusive, in depth
    order; empty where ``x1 < x0`` or ``y1 < y0``): ``(start [T + 1], entries [L])`` with the
    Gaussians of tile ``t`` in ``entries[start[t]:start[t + 1]]``, still in depth order."""
    R = box.shape[0]
    start = np.zeros(ntx * nty + 1, np.int64)
    for r in range(R):
        if box[r, 1] < box[r, 0] or box[r, 3] < box[r, 2]:
            continue
        for ty in range(box[r, 2] // TILE, box[r, 3] // TILE + 1):
            for tx in range(box[r, 0] // TILE, box[r, 1] // TILE + 1):
                start[ty * ntx + tx + 1] += 1
    for t in range(ntx * nty):
        start[t + 1] += start[t]
    fill = start[:-1].copy()
    entries = np.empty(start[-1], np.int64)
    for r in range(R):
        if box[r, 1] < box[r, 0] or box[r, 3] < box[r, 2]:
            continue
        for ty in range(box[r, 2] // TILE, box[r, 3] // TILE + 1):
            for tx in range(box[r, 0] // TILE, box[r, 1] // TILE + 1):
                t = ty * ntx + tx
                entries[fill[t]] = r
                fill[t] += 1
    return start, entries


CHORD_SLACK = 1e-6  # px each side of a row's chord (float64): the exact d^2 test decides


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _chord(i, r, P, thr, box, tx0, tx1):  # pragma: no cover - compiled
    """Columns ``[j0, j1]`` of row ``i`` (in the tile's columns ``[tx0, tx1]``) where the
    ellipse ``d^2 <= thr`` of Gaussian ``r`` can hold, and ``dy`` of the row."""
    a, b, c, th = P[r, 2], P[r, 3], P[r, 4], thr[r]
    dy = i + 0.5 - P[r, 1]
    disc = (b * b - a * c) * dy * dy + a * th  # < 0: the row misses the ellipse
    if disc < 0.0:
        return 1, 0, dy
    half = np.sqrt(disc) / a + CHORD_SLACK
    cen = P[r, 0] - b * dy / a - 0.5
    j0 = max(max(box[r, 0], tx0), int(np.ceil(cen - half)))
    j1 = min(min(box[r, 1], tx1), int(np.floor(cen + half)))
    return j0, j1, dy


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _tile_bounds(t, ntx, W, H):  # pragma: no cover - compiled
    """Pixel columns ``[tx0, tx1]`` and rows ``[ty0, ty1]`` of tile ``t`` (the last row and
    column of tiles are cut at the image's edge)."""
    tx0, ty0 = (t % ntx) * TILE, (t // ntx) * TILE
    return tx0, min(tx0 + TILE, W) - 1, ty0, min(ty0 + TILE, H) - 1


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _d2(j, mx, a, b, c, dy):  # pragma: no cover - compiled
    """``(dx, d^2)`` of pixel column ``j`` (one expression for the forward and the backward,
    which must agree to the bit on which pairs are drawn)."""
    dx = j + 0.5 - mx
    return dx, a * dx * dx + 2.0 * b * dx * dy + c * dy * dy


@numba.njit(cache=True, nogil=True, error_model="numpy")
def composite_tiles(
    tiles, start, entries, P, Fe, thr, box, W, H, ntx, t_min, alpha_max, out, t_final, stop, drawn
):  # pragma: no cover - compiled
    """Front-to-back compositing of ``tiles`` (int64 ``[k]``). ``P`` ``[R, 6]`` (mean x, y,
    conic a, b, c, opacity) and ``Fe`` ``[R, F]`` in depth order, ``thr`` ``[R]`` (largest
    drawn d^2), ``box`` ``[R, 4]`` (x0, x1, y0, y1). Adds ``sum w f`` and ``sum w`` to
    ``out`` ``[H * W, F + 1]``; per pixel, ``t_final`` (T after the last pair) and ``stop``
    (the tile-list position of the pair that would have taken T below ``t_min``, or the
    list's end); ``drawn[t]``: the pairs drawn in tile ``t``."""
    F = Fe.shape[1]
    Tr = np.empty(TILE * TILE)
    stop_q = np.empty(TILE * TILE, np.int64)
    for ti in range(tiles.shape[0]):
        t = tiles[ti]
        tx0, tx1, ty0, ty1 = _tile_bounds(t, ntx, W, H)
        npix = (tx1 - tx0 + 1) * (ty1 - ty0 + 1)
        end = start[t + 1]
        for q in range(TILE * TILE):
            Tr[q] = 1.0
            stop_q[q] = end
        ndone = 0
        n = 0
        for k in range(start[t], end):
            if ndone == npix:
                break
            r = entries[k]
            mx, a, b, c, o, th = P[r, 0], P[r, 2], P[r, 3], P[r, 4], P[r, 5], thr[r]
            for i in range(max(box[r, 2], ty0), min(box[r, 3], ty1) + 1):
                j0, j1, dy = _chord(i, r, P, thr, box, tx0, tx1)
                for j in range(j0, j1 + 1):
                    q = (i - ty0) * TILE + (j - tx0)
                    if stop_q[q] < end:
                        continue
                    dx, d2 = _d2(j, mx, a, b, c, dy)
                    if not d2 <= th:
                        continue
                    al = min(o * np.exp(-0.5 * d2), alpha_max)
                    tn = Tr[q] * (1.0 - al)
                    if tn < t_min:  # this pair would take T below T_MIN: the pixel stops before it
                        stop_q[q] = k
                        ndone += 1
                        continue
                    w = al * Tr[q]
                    p = i * W + j
                    for f in range(F):
                        out[p, f] += w * Fe[r, f]
                    out[p, F] += w
                    Tr[q] = tn
                    n += 1
        for i in range(ty0, ty1 + 1):
            for j in range(tx0, tx1 + 1):
                q = (i - ty0) * TILE + (j - tx0)
                t_final[i * W + j] = Tr[q]
                stop[i * W + j] = stop_q[q]
        drawn[t] = n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def composite_grad_tiles(
    tiles, start, entries, P, Fe, thr, box, W, H, ntx, alpha_max, t_final, stop, G, grad
):  # pragma: no cover - compiled
    """The gradient of :func:`composite_tiles` for ``G`` ``[H * W, F + 1]`` (dL/d out), per
    tile-list entry: ``grad`` ``[L, 6 + F]`` gets dL/d P (6) and dL/d Fe (F) of the pairs
    of that entry. Walks each tile back to front from ``t_final`` and ``stop`` (the
    forward's), recovering T before each pair as T after it / (1 - alpha)."""
    F = Fe.shape[1]
    Tr = np.empty(TILE * TILE)
    stop_q = np.empty(TILE * TILE, np.int64)
    behind = np.empty(TILE * TILE)
    gf = np.empty(F)
    for ti in range(tiles.shape[0]):
        t = tiles[ti]
        tx0, tx1, ty0, ty1 = _tile_bounds(t, ntx, W, H)
        last = start[t] - 1
        for i in range(ty0, ty1 + 1):
            for j in range(tx0, tx1 + 1):
                q = (i - ty0) * TILE + (j - tx0)
                Tr[q] = t_final[i * W + j]
                stop_q[q] = stop[i * W + j]
                behind[q] = 0.0  # sum of w v over the later pairs of the pixel
                last = max(last, stop_q[q] - 1)
        last = min(last, start[t + 1] - 1)
        for k in range(last, start[t] - 1, -1):
            r = entries[k]
            mx, a, b, c, o, th = P[r, 0], P[r, 2], P[r, 3], P[r, 4], P[r, 5], thr[r]
            # the entry's sums in locals (registers), written once: the same additions in the same order
            g0 = g1 = g2 = g3 = g4 = g5 = 0.0
            for f in range(F):
                gf[f] = 0.0
            for i in range(max(box[r, 2], ty0), min(box[r, 3], ty1) + 1):
                j0, j1, dy = _chord(i, r, P, thr, box, tx0, tx1)
                for j in range(j0, j1 + 1):
                    q = (i - ty0) * TILE + (j - tx0)
                    if k >= stop_q[q]:
                        continue
                    dx, d2 = _d2(j, mx, a, b, c, dy)
                    if not d2 <= th:
                        continue
                    e = np.exp(-0.5 * d2)
                    g = o * e
                    al = min(g, alpha_max)
                    Ti = Tr[q] / (1.0 - al)  # T before this pair
                    Tr[q] = Ti
                    w = al * Ti
                    p = i * W + j
                    v = G[p, F]  # dL/dw of this pair
                    for f in range(F):
                        v += G[p, f] * Fe[r, f]
                        gf[f] += G[p, f] * w
                    d_alpha = Ti * v - behind[q] / (1.0 - al)
                    behind[q] += w * v
                    if g < alpha_max:
                        d_d2 = -0.5 * d_alpha * g
                        g0 += -2.0 * d_d2 * (a * dx + b * dy)
                        g1 += -2.0 * d_d2 * (b * dx + c * dy)
                        g2 += d_d2 * dx * dx
                        g3 += 2.0 * d_d2 * dx * dy
                        g4 += d_d2 * dy * dy
                        g5 += d_alpha * e
            grad[k, 0], grad[k, 1], grad[k, 2], grad[k, 3], grad[k, 4], grad[k, 5] = g0, g1, g2, g3, g4, g5
            for f in range(F):
                grad[k, 6 + f] = gf[f]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def reduce_entries(entries, grad, R):  # pragma: no cover - compiled
    """Sum the per-entry gradients ``grad`` ``[L, C]`` of each Gaussian: ``[R, C]``."""
    out = np.zeros((R, grad.shape[1]))
    for k in range(entries.shape[0]):
        r = entries[k]
        for c in range(grad.shape[1]):
            out[r, c] += grad[k, c]
    return out
