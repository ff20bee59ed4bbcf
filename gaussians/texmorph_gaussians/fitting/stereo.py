"""Plane-sweep stereo for the initialisation: depth maps from the training views, and the
free space they prove, carved out of the visual hull.

A visual hull closes every concavity (the inside of a bowl) with a lid at the height of its
rim, and colour-consistency carving cannot remove a lid whose colour agrees across views.
Stereo can: where a view has a reliable depth behind a hull voxel, the ray from the camera
to that depth passed through the voxel, so the voxel is empty.

``sweep_costs`` is the fast cost volume (box-filtered ZNCC, all planes at once);
``sweep_costs_reference`` is its slow twin (an explicit patch per pixel and plane), for tests.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numba
import numpy as np
import torch
import torch.nn.functional as F

from texmorph.imageops import over_background
from texmorph.types import Camera

__all__ = [
    "features",
    "neighbours",
    "sweep_costs",
    "sweep_costs_reference",
    "plane_sweep_depths",
    "consistent_depths",
    "free_space_carve",
]


def features(img: np.ndarray) -> np.ndarray:
    """The matched channels ``[3, H, W]`` of a straight-alpha RGBA image: its RGB composited
    over mid grey (colour, not grey: an isoluminant texture has no grey-level contrast)."""
    return np.moveaxis(over_background(img, (0.5, 0.5, 0.5)).astype(np.float32), -1, 0)


def neighbours(cameras: Sequence[Camera], ref: int, k: int) -> list[int]:
    """The ``k`` views whose direction from the origin is closest to view ``ref``'s."""
    pos = np.stack([np.asarray(c.position, dtype=np.float64) for c in cameras])
    d = pos / np.linalg.norm(pos, axis=1, keepdims=True)
    cos = d @ d[ref]
    cos[ref] = -np.inf
    return [int(i) for i in np.argsort(-cos, kind="stable")[:k]]


def _box(x: torch.Tensor, r: int) -> torch.Tensor:
    """Mean over the ``(2r + 1)^2`` window clipped at the border of ``x`` ``[..., h, w]``
    (``avg_pool2d(count_include_pad=False)``); OpenCV's running-sum box filter, 128
    channels at a time, is about 3x faster than ``avg_pool2d`` on the planes' volumes."""
    import cv2

    shape = x.shape
    h, w = shape[-2:]
    a = x.detach().reshape(-1, h, w).permute(1, 2, 0).contiguous().numpy()  # [h, w, n]
    k = (2 * r + 1, 2 * r + 1)
    sums = np.concatenate(
        [
            cv2.boxFilter(a[:, :, c : c + 128], -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT).reshape(
                h, w, -1
            )
            for c in range(0, a.shape[2], 128)
        ],
        2,
    )
    counts = cv2.boxFilter(np.ones((h, w), np.float32), -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
    return torch.from_numpy(sums / counts[:, :, None]).permute(2, 0, 1).reshape(shape)


def _backproject(cam: Camera, depth: torch.Tensor, rows: slice, cols: slice) -> torch.Tensor:
    """World points ``[..., h, w, 3]`` at z-depth ``depth`` (``[D, 1, 1]`` or ``[h, w]``) of the pixel
    centres in ``rows`` x ``cols``."""
    jj, ii = np.meshgrid(np.arange(cam.width)[cols] + 0.5, np.arange(cam.height)[rows] + 0.5)
    rays = torch.as_tensor(
        np.stack([(jj - cam.cx) / cam.fx, (ii - cam.cy) / cam.fy, np.ones_like(jj)], -1), dtype=torch.float32
    )
    c2w = torch.as_tensor(cam.opencv_c2w(), dtype=torch.float32)
    return (rays * depth[..., None]) @ c2w[:3, :3].T + c2w[:3, 3]


def _sample(cam: Camera, maps: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """Bilinear samples ``[C, *X.shape[:-1]]`` of ``maps`` ``[C, H, W]`` (zero outside) where the
    world points ``X`` project in ``cam``."""
    w2c = torch.as_tensor(cam.opencv_w2c(), dtype=torch.float32)
    pc = X @ w2c[:3, :3].T + w2c[:3, 3]
    z = pc[..., 2]
    zs = torch.where(z > 1e-6, z, torch.ones_like(z))
    x = cam.fx * pc[..., 0] / zs + cam.cx
    y = cam.fy * pc[..., 1] / zs + cam.cy
    g = torch.stack([x / cam.width * 2 - 1, y / cam.height * 2 - 1], -1)
    g = torch.where((z > 1e-6)[..., None], g, torch.full_like(g, -9.0))
    shape = X.shape[:-1]
    s = F.grid_sample(
        maps[None], g.reshape(1, -1, shape[-1], 2), mode="bilinear", padding_mode="zeros", align_corners=False
    )[0]
    return s.reshape(maps.shape[0], *shape)


def sweep_costs(
    cameras: Sequence[Camera],
    feats: torch.Tensor,
    alphas: torch.Tensor,
    ref: int,
    nbrs: Sequence[int],
    depths: torch.Tensor,
    window: int = 2,
    rows: slice = slice(None),
    cols: slice = slice(None),
    valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """ZNCC ``[K, D, h, w]`` of view ``ref``'s ``(2 window + 1)^2`` patches (``feats``
    ``[V, C, H, W]``: each channel's patch mean removed, the C patches as one vector) with
    each neighbour's, warped through the fronto-parallel planes at z-depths ``depths``
    ``[D]`` of the reference camera (pixels ``rows`` x ``cols``; a patch is clipped at their
    border). -1 where the plane's point falls outside the neighbour's mask (alpha < 0.5 there);
    -2 where ``valid`` (``[D, h, w]`` bool, default all) is False: those are not computed.

    A compiled pass per neighbour and plane (:func:`_zncc_planes`, float64): bilinear samples
    of the neighbour (zero outside it, as ``grid_sample``) where a valid pixel's patch needs
    them, then the patch moments from summed-area tables; the neighbours run in
    :func:`~texmorph_gaussians.threads.kernel_threads` threads.
    """
    cam = cameras[ref]
    H, W = cam.height, cam.width
    r0, r1, _ = rows.indices(H)
    c0, c1, _ = cols.indices(W)
    Iref = np.ascontiguousarray(feats[ref][:, r0:r1, c0:c1].numpy(), dtype=np.float64)
    jj, ii = np.meshgrid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5)
    rays = np.stack([(jj - cam.cx) / cam.fx, (ii - cam.cy) / cam.fy, np.ones_like(jj)], -1)  # [h, w, 3]
    c2w = cam.opencv_c2w()
    d = np.ascontiguousarray(depths.detach().double().numpy().reshape(-1))
    out = np.empty((len(nbrs), d.size, r1 - r0, c1 - c0), np.float32)
    ok = (
        np.ones(out.shape[1:], np.bool_)
        if valid is None
        else np.ascontiguousarray(valid.numpy().reshape(out.shape[1:]), dtype=np.bool_)
    )
    from scipy.ndimage import maximum_filter1d

    need = ok.view(np.uint8)  # the patches of valid pixels: ok dilated by the window, per plane
    for axis in (1, 2):
        need = maximum_filter1d(need, 2 * window + 1, axis=axis, mode="constant", cval=0)
    need = need.view(np.bool_)
    jobs = []
    for k, n in enumerate(nbrs):
        cn = cameras[n]
        w2c = cn.opencv_w2c()
        a = np.ascontiguousarray(rays @ (w2c[:3, :3] @ c2w[:3, :3]).T)  # camera-n coordinates: d * a + b
        b = w2c[:3, :3] @ c2w[:3, 3] + w2c[:3, 3]
        maps = np.ascontiguousarray(torch.cat([feats[n], alphas[n][None]]).numpy(), dtype=np.float64)
        jobs.append(
            (Iref, a, b, float(cn.fx), float(cn.fy), float(cn.cx), float(cn.cy), maps, d, int(window), ok, need, out[k])
        )
    from ..rendering.rasterize import run_jobs

    run_jobs(_zncc_planes, jobs)
    return torch.from_numpy(out)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _sat(x: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """Summed-area table ``out`` ``[h + 1, w + 1]`` of ``x`` ``[h, w]``."""
    h, w = x.shape
    for i in range(h + 1):
        out[i, 0] = 0.0
    for j in range(w + 1):
        out[0, j] = 0.0
    for i in range(h):
        row = 0.0
        for j in range(w):
            row += x[i, j]
            out[i + 1, j + 1] = out[i, j + 1] + row


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _zncc_planes(Iref, a, b, fx, fy, cx, cy, maps, depths, r, ok, need, out):  # pragma: no cover - compiled
    """``out[D, h, w]``: the ZNCC of ``Iref`` ``[C, h, w]`` with ``maps[:C]`` (``[C + 1, Hn, Wn]``,
    alpha last) sampled where pixel (i, j) at depth ``depths[k]`` lands in the neighbour,
    ``d * a[i, j] + b`` in its camera coordinates; -1 where the sampled alpha is <= 0.5, -2
    where ``ok[k]`` is False; samples are taken only where ``need[k]`` (``ok`` dilated by
    the patch) says a patch uses them."""
    C, h, w = Iref.shape
    cnt, mu_i, var_i = _reference_patches(Iref, r)
    Wp = np.empty((C, h, w))
    ap = np.empty((h, w))
    sw = np.empty((C, h + 1, w + 1))
    sww = np.empty((C, h + 1, w + 1))
    swi = np.empty((C, h + 1, w + 1))
    prod = np.empty((h, w))
    for k in range(depths.size):
        _warp_plane(depths[k], a, b, fx, fy, cx, cy, maps, need[k], Wp, ap)
        _warped_sums(Wp, Iref, sw, sww, swi, prod)
        _plane_zncc(sw, sww, swi, mu_i, var_i, cnt, ap, ok[k], r, out[k])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _reference_patches(Iref, r):  # pragma: no cover - compiled
    """The reference's patches (``(2r + 1)^2``, cut at the border): their pixel counts ``[h, w]``,
    each channel's mean ``[C, h, w]`` and the variance summed over the channels ``[h, w]``."""
    C, h, w = Iref.shape
    cnt = np.empty((h, w))
    for i in range(h):
        for j in range(w):
            cnt[i, j] = (min(i + r, h - 1) - max(i - r, 0) + 1) * (min(j + r, w - 1) - max(j - r, 0) + 1)
    mu_i = np.empty((C, h, w))
    var_i = np.zeros((h, w))
    t1 = np.empty((h + 1, w + 1))
    t2 = np.empty((h + 1, w + 1))
    for c in range(C):
        _sat(Iref[c], t1)
        _sat(Iref[c] * Iref[c], t2)
        for i in range(h):
            i0, i1 = max(i - r, 0), min(i + r, h - 1) + 1
            for j in range(w):
                j0, j1 = max(j - r, 0), min(j + r, w - 1) + 1
                m = (t1[i1, j1] - t1[i0, j1] - t1[i1, j0] + t1[i0, j0]) / cnt[i, j]
                e = (t2[i1, j1] - t2[i0, j1] - t2[i1, j0] + t2[i0, j0]) / cnt[i, j]
                mu_i[c, i, j] = m
                var_i[i, j] += max(e - m * m, 0.0)
    return cnt, mu_i, var_i


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _warp_plane(dk, a, b, fx, fy, cx, cy, maps, need, Wp, ap):  # pragma: no cover - compiled
    """The neighbour's colours ``Wp`` ``[C, h, w]`` and alpha ``ap`` ``[h, w]`` sampled bilinearly
    (as ``grid_sample`` with zero padding) where each reference pixel at depth ``dk`` lands; 0
    behind the camera, outside the image and where ``need`` is False."""
    C, h, w = Wp.shape
    Hn, Wn = maps.shape[1], maps.shape[2]
    for i in range(h):
        for j in range(w):
            z = dk * a[i, j, 2] + b[2]
            for c in range(C):
                Wp[c, i, j] = 0.0
            ap[i, j] = 0.0
            if z <= 1e-6 or not need[i, j]:
                continue
            x = fx * (dk * a[i, j, 0] + b[0]) / z + cx - 0.5  # grid_sample, align_corners=False
            y = fy * (dk * a[i, j, 1] + b[1]) / z + cy - 0.5
            if not (x > -1.0 and y > -1.0 and x < Wn and y < Hn):
                continue
            x0, y0 = int(np.floor(x)), int(np.floor(y))
            fx1, fy1 = x - x0, y - y0
            for dy in range(2):
                yy = y0 + dy
                if yy < 0 or yy >= Hn:
                    continue
                wy = fy1 if dy else 1.0 - fy1
                for dx in range(2):
                    xx = x0 + dx
                    if xx < 0 or xx >= Wn:
                        continue
                    wgt = wy * (fx1 if dx else 1.0 - fx1)
                    for c in range(C):
                        Wp[c, i, j] += wgt * maps[c, yy, xx]
                    ap[i, j] += wgt * maps[C, yy, xx]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _warped_sums(Wp, Iref, sw, sww, swi, prod):  # pragma: no cover - compiled
    """Summed-area tables, per channel, of the warped colours, their squares and their products
    with the reference (``prod`` ``[h, w]``: scratch)."""
    C, h, w = Wp.shape
    for c in range(C):
        _sat(Wp[c], sw[c])
        for i in range(h):
            for j in range(w):
                prod[i, j] = Wp[c, i, j] * Wp[c, i, j]
        _sat(prod, sww[c])
        for i in range(h):
            for j in range(w):
                prod[i, j] = Wp[c, i, j] * Iref[c, i, j]
        _sat(prod, swi[c])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _plane_zncc(sw, sww, swi, mu_i, var_i, cnt, ap, ok, r, out):  # pragma: no cover - compiled
    """``out`` ``[h, w]``: each patch's ZNCC at one plane from the sums (-2 where not ``ok``, -1
    where the sampled alpha is <= 0.5)."""
    C, h, w = mu_i.shape
    for i in range(h):
        i0, i1 = max(i - r, 0), min(i + r, h - 1) + 1
        for j in range(w):
            if not ok[i, j]:
                out[i, j] = -2.0
                continue
            if ap[i, j] <= 0.5:
                out[i, j] = -1.0
                continue
            j0, j1 = max(j - r, 0), min(j + r, w - 1) + 1
            n = cnt[i, j]
            var_w = 0.0
            cov = 0.0
            for c in range(C):
                m = (sw[c, i1, j1] - sw[c, i0, j1] - sw[c, i1, j0] + sw[c, i0, j0]) / n
                e = (sww[c, i1, j1] - sww[c, i0, j1] - sww[c, i1, j0] + sww[c, i0, j0]) / n
                x = (swi[c, i1, j1] - swi[c, i0, j1] - swi[c, i1, j0] + swi[c, i0, j0]) / n
                var_w += max(e - m * m, 0.0)
                cov += x - m * mu_i[c, i, j]
            out[i, j] = cov / np.sqrt(var_w * var_i[i, j] + 1e-8)


def sweep_costs_reference(
    cameras: Sequence[Camera],
    feats: torch.Tensor,
    alphas: torch.Tensor,
    ref: int,
    nbrs: Sequence[int],
    depths: torch.Tensor,
    window: int = 2,
) -> torch.Tensor:
    """Slow twin of :func:`sweep_costs` over the whole image: one explicit patch (clipped at
    the image border) per pixel, plane and neighbour, ZNCC by its definition."""
    cam = cameras[ref]
    H, W = cam.height, cam.width
    out = torch.full((len(nbrs), depths.numel(), H, W), -1.0, dtype=torch.float64)
    for k, n in enumerate(nbrs):
        for d, z in enumerate(depths.tolist()):
            X = _backproject(cam, torch.full((H, W), float(z)), slice(None), slice(None))
            s = _sample(cameras[n], torch.cat([feats[n], alphas[n][None]]), X).double()
            C = feats.shape[1]
            for i in range(H):
                for j in range(W):
                    if s[C, i, j] <= 0.5:
                        continue
                    r0, r1 = max(0, i - window), min(H, i + window + 1)
                    c0, c1 = max(0, j - window), min(W, j + window + 1)
                    a = feats[ref][:, r0:r1, c0:c1].double().reshape(C, -1)
                    b = s[:C, r0:r1, c0:c1].reshape(C, -1)
                    a, b = a - a.mean(1, keepdim=True), b - b.mean(1, keepdim=True)
                    va, vb = (a * a).mean(1).sum(), (b * b).mean(1).sum()
                    out[k, d, i, j] = (a * b).mean(1).sum() / torch.sqrt(va * vb + 1e-8)
    return out


def plane_sweep_depths(
    cameras: Sequence[Camera],
    images: np.ndarray,
    P: np.ndarray,
    occ: np.ndarray,
    grid: int,
    planes: int = 64,
    n_neighbours: int = 4,
    best: int = 2,
    window: int = 2,
    min_std: float = 0.02,
    min_ncc: float = 0.6,
    patch_in_mask: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> list[np.ndarray]:
    """A z-depth map ``[H, W]`` per view (0 where no reliable depth) by plane sweep.

    The planes span the depths of the occupied voxels ``P[occ]`` in that view; a plane's
    point must lie in an occupied voxel (the surface is inside the visual hull). The score
    of a depth is the mean ZNCC of the ``best`` of the ``n_neighbours`` nearest views
    (occlusion-robust); the argmax is refined by a parabola through its neighbours. A depth
    is kept where the score exceeds ``min_ncc``, the patch's colour std (RMS over the
    channels) exceeds ``min_std`` (textureless patches match anywhere) and, with
    ``patch_in_mask``, the whole patch is in the mask (a patch across the silhouette
    partly matches the background; without the test the depths reach the mask's edge).
    ``progress(done, views)`` is called before each view's sweep.
    """
    from scipy.ndimage import binary_erosion

    feats = torch.as_tensor(np.stack([features(i) for i in images]), dtype=torch.float32)
    alphas = torch.as_tensor(np.asarray(images)[..., 3], dtype=torch.float32)
    occ_t = torch.as_tensor(occ.reshape(grid, grid, grid))
    pocc = P[occ]
    out = [np.zeros((cam.height, cam.width), np.float32) for cam in cameras]
    if len(cameras) < 2 or pocc.size == 0:  # no neighbour to match, or no hull to sweep
        return out
    for r, cam in enumerate(cameras):
        if progress is not None:
            progress(r, len(cameras))
        depth = out[r]
        m = np.asarray(images[r])[..., 3] > 0.5
        if not m.any():
            continue
        ii, jj = np.nonzero(m)
        pad = window + 1
        rows = slice(max(0, ii.min() - pad), min(cam.height, ii.max() + pad + 1))
        cols = slice(max(0, jj.min() - pad), min(cam.width, jj.max() + pad + 1))
        w2c = cam.opencv_w2c()
        zv = pocc @ w2c[2, :3] + w2c[2, 3]
        zmin, zmax = max(float(zv.min()) - 2.0 / grid, 1e-3), float(zv.max()) + 2.0 / grid
        ds = torch.linspace(zmin, zmax, planes, dtype=torch.float32)
        X = _backproject(cam, ds[:, None, None], rows, cols)
        vi = torch.floor((X + 1) / 2 * grid).long()
        inside = ((vi >= 0) & (vi < grid)).all(-1)
        vi = vi.clamp(0, grid - 1)
        valid = inside & occ_t[vi[..., 0], vi[..., 1], vi[..., 2]]  # [D, h, w] the plane's point is in the hull
        C = sweep_costs(cameras, feats, alphas, r, neighbours(cameras, r, n_neighbours), ds, window, rows, cols, valid)
        C = torch.topk(C, min(best, C.shape[0]), dim=0).values.mean(0)  # [D, h, w]
        score, k = C.max(0)
        km, kp = (k - 1).clamp_min(0), (k + 1).clamp_max(planes - 1)
        cm, cp = C.gather(0, km[None])[0], C.gather(0, kp[None])[0]
        den = cm - 2 * score + cp
        ok_fit = (k > 0) & (k < planes - 1) & (cm > -1.5) & (cp > -1.5) & (den < 0)
        off = torch.where(ok_fit, 0.5 * (cm - cp) / den.clamp(max=-1e-6), torch.zeros_like(score)).clamp(-0.5, 0.5)
        step = float(ds[1] - ds[0]) if planes > 1 else 0.0
        d = ds[k] + off * step
        f = feats[r][:, rows, cols][None]
        std = (_box(f * f, window) - _box(f, window) ** 2).clamp_min(0).mean(1).sqrt()[0]
        keep = (score > min_ncc) & (std > min_std)
        if patch_in_mask:  # the whole window in the mask: a window across the silhouette matches the background
            keep &= torch.as_tensor(binary_erosion(m, np.ones((2 * window + 1,) * 2, bool))[rows, cols])
        else:
            keep &= torch.as_tensor(m[rows, cols])
        depth[rows, cols] = torch.where(keep, d, torch.zeros_like(d)).numpy()
    return out


def _pixels(cam: Camera, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pixel row, column (0 outside), camera depth and in-image flag of world points ``pts``."""
    x, y, z = cam.project_points(pts)
    j, i = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    inside = (z > 1e-6) & (j >= 0) & (j < cam.width) & (i >= 0) & (i < cam.height)
    return np.where(inside, i, 0), np.where(inside, j, 0), z, inside


def consistent_depths(
    cameras: Sequence[Camera], depths: Sequence[np.ndarray], tol: float, min_views: int = 1
) -> list[np.ndarray]:
    """``depths`` with each depth kept only where at least ``min_views`` other views' depth
    maps agree within ``tol`` (world units) at the pixel where its point projects."""
    out = []
    for r, cam in enumerate(cameras):
        d = depths[r]
        i, j = np.nonzero(d > 0)
        z = d[i, j].astype(np.float64)
        pc = np.stack([(j + 0.5 - cam.cx) / cam.fx * z, (i + 0.5 - cam.cy) / cam.fy * z, z], 1)
        c2w = cam.opencv_c2w()
        pw = pc @ c2w[:3, :3].T + c2w[:3, 3]
        votes = np.zeros(z.size, np.int64)
        for n, cn in enumerate(cameras):
            if n == r:
                continue
            ii, jj, zz, inside = _pixels(cn, pw)
            dn = np.where(inside, depths[n][ii, jj], 0.0)
            votes += (dn > 0) & (np.abs(dn - zz) < tol)
        keep = votes >= min_views
        dd = np.zeros_like(d)
        dd[i[keep], j[keep]] = d[i[keep], j[keep]]
        out.append(dd)
    return out


def free_space_carve(
    cameras: Sequence[Camera],
    depths: Sequence[np.ndarray],
    P: np.ndarray,
    occ: np.ndarray,
    grid: int,
    margin: float,
    min_votes: int = 2,
) -> np.ndarray:
    """``occ`` without the voxels that at least ``min_votes`` views see more than ``margin``
    (world units) in front of their depth (the ray to the surface passed through them)."""
    idx = np.flatnonzero(occ)
    votes = np.zeros(idx.size, np.int64)
    for cam, d in zip(cameras, depths):
        i, j, z, inside = _pixels(cam, P[idx])
        dv = np.where(inside, d[i, j], 0.0)
        votes += (dv > 0) & (z < dv - margin)
    out = occ.copy()
    out[idx[votes >= min_votes]] = False
    return out
