"""Surface meshes from fitted Gaussians: three extractors, one output.

* ``"density"``: splat each Gaussian's density ``o exp(-d^T Sigma^-1 d / 2)`` (scales
  low-passed by half a voxel, so thin Gaussians still reach voxel centres) into a grid,
  threshold at ``level`` (SuGaR's 0.3), close, fill the inside, keep the largest
  component, blur by one voxel and run marching cubes at 0.5;
* ``"tsdf"``: render the fitted model's expected depth at the training views and fuse it
  into a truncated signed distance grid (free space also from outside the rendered
  silhouette), marching cubes at 0 (2DGS's recipe);
* ``"poisson"``: oriented surface samples back-projected from the same depth maps
  (normals from the depth maps, facing the camera), screened Poisson reconstruction with
  pymeshlab (the paper's choice, after SuGaR).

Every extractor returns one closed component, decimated to the requested size
(:func:`extract_mesh`). docs/semmorph3d.md has the measured chamfer distances.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch

from texmorph.types import Camera

from ..errors import GaussianError
from ..model import Gaussians, covariance_3d
from .mesh import Mesh, clean, decimate, largest_component

__all__ = [
    "occupancy",
    "EXTRACTORS",
    "Grid",
    "density_grid",
    "density_mesh",
    "tsdf_mesh",
    "poisson_mesh",
    "extract_mesh",
    "render_depths",
    "ExtractResult",
]

EXTRACTORS = ("density", "tsdf", "poisson")


@dataclass(frozen=True, eq=False)
class Grid:
    """A scalar field on voxel centres: ``values [R, R, R]`` (x, y, z index order), voxel
    ``i`` centred at ``origin + (i + 0.5) * voxel``."""

    values: np.ndarray  # [Rx, Ry, Rz]
    origin: np.ndarray  # [3]
    voxel: float

    def centres(self) -> np.ndarray:
        axes = [self.origin[d] + (np.arange(self.values.shape[d]) + 0.5) * self.voxel for d in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1)


def _bounds(g: Gaussians, resolution: int, pad_voxels: int = 3) -> tuple[np.ndarray, float, tuple[int, int, int]]:
    """A cubic-voxel box around the opaque Gaussians (clipped to [-1.2, 1.2]^3)."""
    mu = g.means.detach().double().numpy()
    op = g.opacities.detach().double().numpy()
    sel = mu[op > 0.05] if (op > 0.05).sum() >= 4 else mu
    lo = np.clip(sel.min(0), -1.2, 1.2)
    hi = np.clip(sel.max(0), -1.2, 1.2)
    voxel = float((hi - lo).max() / max(1, resolution - 2 * pad_voxels))
    dims = tuple(int(math.ceil((hi[d] - lo[d]) / voxel)) + 2 * pad_voxels for d in range(3))
    origin = lo - pad_voxels * voxel
    return origin, voxel, dims  # type: ignore[return-value]


@torch.no_grad()
def density_grid(g: Gaussians, resolution: int = 128, lowpass: float = 0.5, max_chunk: int = 4_000_000) -> Grid:
    """Sum of the Gaussians' densities on a grid whose longest side has ``resolution`` voxels.

    Each Gaussian's covariance is widened by ``(lowpass * voxel)^2 I`` and evaluated on the
    voxels within its 3-sigma box (grouped by box size, so that the work is that of the
    boxes, not of the grid).
    """
    origin, voxel, dims = _bounds(g, resolution)
    dt = torch.float32
    mu = g.means.detach().to(dt)
    cov = covariance_3d(g.quats.detach().to(dt), g.scales.detach().to(dt))
    cov = cov + (lowpass * voxel) ** 2 * torch.eye(3, dtype=dt)
    prec = torch.linalg.inv(cov)
    op = g.opacities.detach().to(dt)
    sig = torch.linalg.eigvalsh(cov)[:, -1].clamp_min(0).sqrt()
    radius = torch.ceil(3 * sig / voxel).long().clamp(1, max(dims))
    org = torch.as_tensor(origin, dtype=dt)
    centre = torch.floor((mu - org) / voxel).long()
    dims_t = torch.as_tensor(dims)
    out = torch.zeros(int(np.prod(dims)), dtype=dt)
    keep = op > 1e-3
    for r in torch.unique(radius[keep]).tolist():
        sel = torch.nonzero(keep & (radius == r)).squeeze(1)
        ar = torch.arange(-r, r + 1)
        off = torch.stack(torch.meshgrid(ar, ar, ar, indexing="ij"), -1).reshape(-1, 3)  # [M, 3]
        step = max(1, max_chunk // len(off))
        for s in range(0, len(sel), step):
            idx = sel[s : s + step]
            vox = centre[idx][:, None, :] + off[None]  # [n, M, 3]
            inside = ((vox >= 0) & (vox < dims_t)).all(-1)
            pos = org + (vox.to(dt) + 0.5) * voxel
            d = pos - mu[idx][:, None, :]
            q = torch.einsum("nmi,nij,nmj->nm", d, prec[idx], d)
            val = op[idx][:, None] * torch.exp(-0.5 * q)
            val = torch.where(inside & (q < 9.0), val, torch.zeros((), dtype=dt))
            flat = (vox[..., 0].clamp(0, dims[0] - 1) * dims[1] + vox[..., 1].clamp(0, dims[1] - 1)) * dims[2] + vox[
                ..., 2
            ].clamp(0, dims[2] - 1)
            out.index_add_(0, flat.reshape(-1), val.reshape(-1))
    return Grid(out.reshape(dims).numpy(), origin, voxel)


def _marching_cubes(
    values: np.ndarray, level: float, origin: np.ndarray, voxel: float, inside_high: bool = True
) -> Mesh:
    """The ``level`` surface of a field that is above it inside (occupancy) or below it
    inside (signed distance, ``inside_high=False``), closed at the grid's border."""
    from skimage.measure import marching_cubes

    if not (values.min() < level < values.max()):
        raise GaussianError(
            f"marching cubes: level {level} is outside the field's range "
            f"[{values.min():.3g}, {values.max():.3g}]: no surface"
        )
    outside = min(values.min(), level - 1) if inside_high else max(values.max(), level + 1)
    padded = np.pad(values, 1, constant_values=outside)  # closes the surface at the box
    v, f, _, _ = marching_cubes(padded, level=level)
    v = origin + (v - 1 + 0.5) * voxel
    return orient_outward(clean(Mesh(v, f)))


def orient_outward(mesh: Mesh) -> Mesh:
    """Flip the winding if the signed volume is negative (faces counter-clockwise from outside)."""
    v, f = mesh.vertices, mesh.faces
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6.0
    return mesh if vol >= 0 else Mesh(v, f[:, ::-1])


def _solid(occ: np.ndarray, close_iterations: int = 1) -> np.ndarray:
    """Close small gaps, fill the inside and keep the largest 6-connected piece."""
    from scipy import ndimage

    if close_iterations > 0:
        occ = ndimage.binary_closing(np.pad(occ, close_iterations), iterations=close_iterations)
        occ = occ[(slice(close_iterations, -close_iterations),) * 3]
    occ = ndimage.binary_fill_holes(occ)
    lab, n = ndimage.label(occ)
    if n == 0:
        raise GaussianError("mesh extraction: the occupancy grid is empty (no Gaussian reaches the level)")
    if n > 1:
        sizes = ndimage.sum_labels(occ, lab, index=np.arange(1, n + 1))
        occ = lab == (1 + int(np.argmax(sizes)))
    return occ


def occupancy(
    g: Gaussians, cameras: Sequence[Camera] | None, resolution: int, level: float, report: Callable[[str], None]
) -> tuple[Grid, np.ndarray]:
    """The density grid of ``g`` and its occupied voxels (density above ``level``); with ``cameras`` also
    what no view sees as free space, less the voxels outside a rendered silhouette (:func:`free_space`)."""
    report(f"density grid of {g.n} Gaussians, {resolution} voxels a side")
    grid = density_grid(g, resolution)
    occ = grid.values > level
    if cameras:
        report(f"free space from {len(cameras)} depth renders")
        free, sil_free = free_space(g, cameras, grid)
        occ = (occ | ~free) & ~sil_free
    return grid, occ


def density_mesh(
    g: Gaussians,
    cameras: Sequence[Camera] | None = None,
    resolution: int = 128,
    level: float = 0.3,
    blur: float = 1.0,
    close_iterations: int = 1,
    progress: Callable[[str], None] | None = None,
) -> Mesh:
    """The ``"density"`` extractor (module docstring), before decimation.

    With ``cameras`` the inside is also taken from the rendered depth maps (what no view
    sees as free space), so that a shell of Gaussians with a gap still gives a solid, and
    voxels outside a rendered silhouette are removed. ``progress(message)`` hears of each stage.
    """
    from scipy import ndimage

    report = progress or (lambda msg: None)
    grid, occ = occupancy(g, cameras, resolution, level, report)
    report("solid and marching cubes")
    occ = _solid(occ, close_iterations)
    field = ndimage.gaussian_filter(occ.astype(np.float32), blur) if blur > 0 else occ.astype(np.float32)
    return _marching_cubes(field, 0.5, grid.origin, grid.voxel)


def _project_grid(cam: Camera, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(row, column, z, in image) of points [N, 3] seen by ``cam``."""
    w2c = cam.opencv_w2c()
    pc = pts @ w2c[:3, :3].T + w2c[:3, 3]
    z = pc[:, 2]
    front = z > 1e-6
    zz = np.where(front, z, 1.0)
    j = np.floor(cam.fx * pc[:, 0] / zz + cam.cx).astype(np.int64)
    i = np.floor(cam.fy * pc[:, 1] / zz + cam.cy).astype(np.int64)
    inimg = front & (i >= 0) & (i < cam.height) & (j >= 0) & (j < cam.width)
    return np.clip(i, 0, cam.height - 1), np.clip(j, 0, cam.width - 1), z, inimg


def free_space(
    g: Gaussians,
    cameras: Sequence[Camera],
    grid: Grid,
    alpha_min: float = 0.5,
    margin_voxels: float = 2.0,
    min_views: int = 2,
    depth_resolution: int = 128,
) -> tuple[np.ndarray, np.ndarray]:
    """Voxels the fitted model shows to be empty: (free, outside a silhouette), both [R, R, R].

    A voxel is outside a silhouette if it projects where the rendered alpha is below
    ``alpha_min`` in some view. It is free if that holds, or if it lies more than
    ``margin_voxels`` in front of the rendered depth (3x3 median, against stray deep
    pixels) in at least ``min_views`` views.
    """
    from scipy import ndimage

    cams, depths, alphas = render_depths(g, cameras, depth_resolution)
    pts = grid.centres().reshape(-1, 3)
    sil = np.zeros(len(pts), dtype=bool)
    front_count = np.zeros(len(pts), dtype=np.int32)
    delta = margin_voxels * grid.voxel
    for cam, depth, alpha in zip(cams, depths, alphas):
        depth = ndimage.median_filter(np.where(alpha >= alpha_min, depth, np.inf), size=3)
        i, j, z, inimg = _project_grid(cam, pts)
        a = np.where(inimg, alpha[i, j], 0.0)
        sil |= inimg & (a < alpha_min)
        front_count += (inimg & (a >= alpha_min) & (z < depth[i, j] - delta)).astype(np.int32)
    free = sil | (front_count >= min_views)
    return free.reshape(grid.values.shape), sil.reshape(grid.values.shape)


@torch.no_grad()
def render_depths(
    g: Gaussians, cameras: Sequence[Camera], resolution: int = 128, rasterize_mode: str = "antialiased"
) -> tuple[list[Camera], np.ndarray, np.ndarray]:
    """The fitted model's expected depth and alpha at ``cameras`` (downscaled so the longer
    side is ``resolution``): (cameras, depth [N, H, W], alpha [N, H, W])."""
    from ..rendering.frontend import render

    cams, depths, alphas = [], [], []
    for cam in cameras:
        s = min(1.0, resolution / max(cam.width, cam.height))
        w, h = max(1, round(cam.width * s)), max(1, round(cam.height * s))
        c = Camera(
            w,
            h,
            cam.fx * w / cam.width,
            cam.fy * h / cam.height,
            cam.cx * w / cam.width,
            cam.cy * h / cam.height,
            cam.c2w,
            cam.id,
        )
        out = render(g, c, background=(0.0, 0.0, 0.0), backend="cpu", rasterize_mode=rasterize_mode)
        cams.append(c)
        depths.append(out.depth.numpy())
        alphas.append(out.alpha.numpy())
    return cams, np.stack(depths), np.stack(alphas)


def tsdf_mesh(
    g: Gaussians,
    cameras: Sequence[Camera],
    resolution: int = 128,
    truncation_voxels: float = 4.0,
    alpha_min: float = 0.5,
    depth_resolution: int = 128,
) -> Mesh:
    """The ``"tsdf"`` extractor (module docstring), before decimation.

    Truncated signed distances to the rendered depth (3x3 median) are averaged over the
    views that see a voxel within the truncation band; a voxel that no view sees in front of
    a surface is inside unless :func:`free_space` shows it empty.
    """
    from scipy import ndimage

    cams, depths, alphas = render_depths(g, cameras, depth_resolution)
    origin, voxel, dims = _bounds(g, resolution)
    grid = Grid(np.zeros(dims, np.float32), origin, voxel)
    pts = grid.centres().reshape(-1, 3)
    tau = truncation_voxels * voxel
    acc = np.zeros(len(pts))
    wsum = np.zeros(len(pts))
    for cam, depth, alpha in zip(cams, depths, alphas):
        depth = ndimage.median_filter(np.where(alpha >= alpha_min, depth, np.inf), size=3)
        i, j, z, inimg = _project_grid(cam, pts)
        a = np.where(inimg, alpha[i, j], 0.0)
        sdf = depth[i, j] - z  # > 0 in front of the surface
        upd = inimg & (a >= alpha_min) & (np.abs(sdf) < tau)
        acc[upd] += sdf[upd] / tau
        wsum[upd] += 1
    free, _ = free_space(g, cameras, grid, alpha_min, depth_resolution=depth_resolution)
    free = free.reshape(-1)
    tsdf = np.where(wsum > 0, acc / np.maximum(wsum, 1), -1.0)  # never seen near a surface: inside...
    tsdf = np.where(free, np.where(wsum > 0, np.abs(tsdf), 1.0), tsdf)  # ...unless some view shows it empty
    # the sign from a cleaned occupancy (noisy expected depth leaves specks and tunnels), the
    # sub-voxel position from the distances
    occ = ndimage.binary_opening(_solid((tsdf < 0).reshape(dims), close_iterations=1))
    occ = _solid(occ, close_iterations=0)
    mag = np.maximum(np.abs(tsdf.reshape(dims)), 1e-3)
    field = np.where(occ, -mag, mag)
    return largest_component(_marching_cubes(field.astype(np.float32), 0.0, origin, voxel, inside_high=False))


def _depth_points(
    cams: Sequence[Camera], depths: np.ndarray, alphas: np.ndarray, alpha_min: float
) -> tuple[np.ndarray, np.ndarray]:
    """Back-projected pixels [N, 3] and their normals [N, 3] (from the depth map's gradient,
    turned towards the camera)."""
    pts_all, nrm_all = [], []
    for cam, depth, alpha in zip(cams, depths, alphas):
        H, W = depth.shape
        jj, ii = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
        x = (jj - cam.cx) / cam.fx * depth
        y = (ii - cam.cy) / cam.fy * depth
        pc = np.stack([x, y, depth], -1)  # OpenCV camera frame
        c2w = cam.opencv_c2w()
        pw = pc @ c2w[:3, :3].T + c2w[:3, 3]
        du = np.zeros_like(pw)
        dv = np.zeros_like(pw)
        du[:, 1:-1] = pw[:, 2:] - pw[:, :-2]
        dv[1:-1] = pw[2:] - pw[:-2]
        n = np.cross(du, dv)
        ok = alpha > alpha_min
        ok[:, 1:-1] &= (alpha[:, 2:] > alpha_min) & (alpha[:, :-2] > alpha_min)
        ok[1:-1] &= (alpha[2:] > alpha_min) & (alpha[:-2] > alpha_min)
        ok[[0, -1]] = False
        ok[:, [0, -1]] = False
        # discard depth discontinuities: neighbours much farther apart than a pixel's footprint
        foot = depth / cam.fx
        ok &= (np.linalg.norm(du, axis=-1) < 6 * foot) & (np.linalg.norm(dv, axis=-1) < 6 * foot)
        nn = np.linalg.norm(n, axis=-1, keepdims=True)
        ok &= nn[..., 0] > 0
        n = n / np.maximum(nn, 1e-12)
        towards = cam.position - pw
        n = np.where(((n * towards).sum(-1) < 0)[..., None], -n, n)
        pts_all.append(pw[ok])
        nrm_all.append(n[ok])
    return np.concatenate(pts_all), np.concatenate(nrm_all)


def poisson_mesh(
    g: Gaussians,
    cameras: Sequence[Camera],
    depth: int = 8,
    alpha_min: float = 0.9,
    depth_resolution: int = 128,
    max_points: int = 60_000,
    seed: int = 0,
) -> Mesh:
    """The ``"poisson"`` extractor (module docstring), before decimation."""
    import pymeshlab

    from scipy import ndimage

    cams, depths, alphas = render_depths(g, cameras, depth_resolution)
    pts, nrm = _depth_points(cams, depths, alphas, alpha_min)
    # the density's gradient is a steadier normal than the depth map's finite differences
    grid = density_grid(g, 128)
    grad = np.stack(np.gradient(ndimage.gaussian_filter(grid.values, 1.0)), 0)
    idx = ((pts - grid.origin) / grid.voxel - 0.5).T
    gn = -np.stack([ndimage.map_coordinates(grad[d], idx, order=1, mode="nearest") for d in range(3)], 1)
    gl = np.linalg.norm(gn, axis=1, keepdims=True)
    ok = (gl[:, 0] > 1e-6) & ((gn * nrm).sum(1) > 0)  # fall back to the depth normal where they disagree
    nrm = np.where(ok[:, None], gn / np.maximum(gl, 1e-12), nrm)
    if len(pts) < 100:
        raise GaussianError(f"poisson extraction: only {len(pts)} surface samples with alpha > {alpha_min}")
    if len(pts) > max_points:
        idx = np.random.default_rng(seed).choice(len(pts), max_points, replace=False)
        pts, nrm = pts[idx], nrm[idx]
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=pts, v_normals_matrix=nrm))
    ms.generate_surface_reconstruction_screened_poisson(depth=depth, preclean=True)
    m = ms.current_mesh()
    return orient_outward(largest_component(clean(Mesh(m.vertex_matrix(), m.face_matrix()))))


@dataclass(frozen=True, eq=False)
class ExtractResult:
    mesh: Mesh  # decimated, one component
    full: Mesh  # before decimation
    seconds: float
    method: str


def extract_mesh(
    g: Gaussians,
    method: str = "density",
    n_vertices: int = 2000,
    resolution: int = 128,
    cameras: Sequence[Camera] | None = None,
    progress: Callable[[str], None] | None = None,
) -> ExtractResult:
    """A closed one-component mesh of the fitted Gaussians ``g``, decimated to about
    ``n_vertices`` vertices. ``cameras`` (the training views) are needed by ``"tsdf"`` and
    ``"poisson"``. ``progress(message)`` hears of each stage."""
    if method not in EXTRACTORS:
        raise GaussianError(f"Unknown mesh extractor {method!r}. Available: {', '.join(EXTRACTORS)}")
    report = progress or (lambda msg: None)
    t0 = time.perf_counter()
    if method == "density":
        full = density_mesh(g, cameras, resolution, progress=report)
    else:
        if not cameras:
            raise GaussianError(f"mesh extractor {method!r} needs the training cameras")
        report(f"{method} mesh from {len(cameras)} depth renders")
        full = tsdf_mesh(g, cameras, resolution) if method == "tsdf" else poisson_mesh(g, cameras)
    full = largest_component(full)
    report(f"decimating {full.n_vertices} vertices to {n_vertices}")
    mesh = decimate(full, n_vertices)
    return ExtractResult(mesh, full, time.perf_counter() - t0, method)
