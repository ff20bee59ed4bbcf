"""The initialisation of a fit: points and colours on the visual hull of the alpha masks,
carved by plane-sweep stereo (:mod:`.stereo`) and for photo-consistency, and the initial
Gaussians on them (or at random in the unit ball).

``hull_points`` runs the stages in order: ``visual_hull`` (the masks), ``stereo_carve``
(the free space that stereo depths prove), ``photo_carve`` (space carving, Kutulakos and
Seitz 2000); the fit (:mod:`.train`) places its first Gaussians on the points.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch

from texmorph.types import Camera

from ..errors import GaussianError
from ..model import Gaussians
from .views import prepare_views

__all__ = [
    "InitConfig",
    "visual_hull",
    "photo_carve",
    "stereo_carve",
    "hull_points",
    "surface_voxels",
    "initial_gaussians",
    "STEREO_MAX_SIDE",
]


@dataclass(frozen=True)
class InitConfig:
    """Where a fit starts (``FitConfig.init``)."""

    kind: str = "hull"  # "hull": points on the carved visual hull of the alpha masks; "random": in the unit ball
    points: int = 6000  # initial number of Gaussians
    opacity: float = 0.3  # initial opacity of every Gaussian
    hull_grid: int = 64  # voxels per side of the [-1, 1]^3 carving grid
    hull_volume: float = 0.0  # fraction of the initial points drawn inside the hull, not on its surface
    stereo_planes: int = 128  # plane-sweep stereo depths carve the hull's free space first (0: off)
    stereo_patch_in_mask: bool = False  # stereo keeps a depth only if its whole 5x5 patch is in the mask
    carve_tau: float = 0.05  # space-carve the hull: RMS colour deviation a surface voxel may have (0: off)

    def __post_init__(self) -> None:
        if self.kind not in ("hull", "random"):
            raise GaussianError(f"InitConfig.kind must be 'hull' or 'random', got {self.kind!r}")
        if self.points < 1:
            raise GaussianError(f"InitConfig.points must be >= 1, got {self.points}")


def surface_voxels(vox: np.ndarray) -> np.ndarray:
    """Occupied voxels with an empty 6-neighbour (outside the grid counts as empty)."""
    pad = np.pad(vox, 1)
    interior = vox.copy()
    for ax in range(3):
        for s in (-1, 1):
            interior &= np.roll(pad, s, axis=ax)[1:-1, 1:-1, 1:-1]
    return vox & ~interior


def visual_hull(cameras: Sequence[Camera], images: np.ndarray, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Voxel centres ``[grid**3, 3]`` of ``[-1, 1]^3`` and the occupancy ``[grid**3]`` of the
    visual hull: voxels in the unit ball that no view's (1-pixel dilated) alpha mask carves
    away (below 0.5 where the voxel centre projects; views that do not see it keep it)."""
    from scipy.ndimage import maximum_filter

    lin = (np.arange(grid) + 0.5) / grid * 2 - 1
    P = np.stack(np.meshgrid(lin, lin, lin, indexing="ij"), -1).reshape(-1, 3)
    occ = np.linalg.norm(P, axis=1) <= 1.0
    for cam, img in zip(cameras, images):
        a = maximum_filter(img[..., 3], size=3)
        x, y, z = cam.project_points(P)
        j, i = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
        inside = (z > 0) & (j >= 0) & (j < cam.width) & (i >= 0) & (i < cam.height)
        av = np.zeros(P.shape[0])
        av[inside] = a[i[inside], j[inside]]
        occ &= ~(inside & (av < 0.5))
    return P, occ


class _VoxelViews:
    """The occupied voxels seen by each view: pixel, depth, in-mask flag and colour."""

    def __init__(self, cameras: Sequence[Camera], images: np.ndarray, pts: np.ndarray):
        self.cameras, self.views = list(cameras), []
        for cam, img in zip(cameras, images):
            x, y, z = cam.project_points(pts)
            j = np.clip(np.floor(x).astype(np.int64), 0, cam.width - 1)
            i = np.clip(np.floor(y).astype(np.int64), 0, cam.height - 1)
            ok = (z > 0) & (x >= 0) & (x < cam.width) & (y >= 0) & (y < cam.height) & (img[i, j, 3] > 0.5)
            self.views.append((i, j, z, ok, img[i, j, :3].astype(np.float64)))

    def visible_colours(self, sel: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
        """Colours ``[S, V, 3]`` and visibility ``[S, V]`` of the voxels ``sel`` (indices)
        among themselves: a voxel is visible in a view if it lies in the mask and within
        ``tol`` of the nearest selected voxel over its pixel's 3x3 neighbourhood."""
        from scipy.ndimage import grey_erosion

        cols = np.zeros((sel.size, len(self.views), 3))
        vis = np.zeros((sel.size, len(self.views)), bool)
        for v, (cam, (i, j, z, ok, c)) in enumerate(zip(self.cameras, self.views)):
            zb = np.full((cam.height, cam.width), np.inf)
            np.minimum.at(zb, (i[sel], j[sel]), z[sel])
            zb = grey_erosion(zb, size=3)  # voxels cover about 2 px: close the gaps between centres
            vis[:, v] = ok[sel] & (z[sel] <= zb[i[sel], j[sel]] + tol)
            cols[:, v] = c[sel]
        return cols, vis

    @staticmethod
    def mean_colour(cols: np.ndarray, vis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean colour ``[S, 3]`` over the visible views, and their count ``[S]``."""
        nv = vis.sum(1)
        return (cols * vis[..., None]).sum(1) / np.maximum(nv, 1)[:, None], nv

    @staticmethod
    def _cells(cam: Camera, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Index of the 2x2-pixel cell of pixels (``i``, ``j``): silhouettes are counted in cells."""
        return (i // 2) * (cam.width // 2 + 1) + j // 2

    def _cell_counts(self, cam: Camera, i: np.ndarray, j: np.ndarray, alive: np.ndarray) -> np.ndarray:
        """Number of voxels of ``alive`` (a mask) over each 2x2-pixel cell."""
        return np.bincount(self._cells(cam, i[alive], j[alive]), minlength=(cam.height // 2 + 1) * (cam.width // 2 + 1))

    def uncovered(self, alive: np.ndarray, cand: np.ndarray) -> np.ndarray:
        """Which of the voxels ``cand`` (indices) are, in some view where they lie in the
        mask, over a 2x2-pixel cell that no voxel of ``alive`` (a mask) covers."""
        out = np.zeros(cand.size, bool)
        for cam, (i, j, _z, ok, _c) in zip(self.cameras, self.views):
            cnt = self._cell_counts(cam, i, j, alive)
            out |= ok[cand] & (cnt[self._cells(cam, i[cand], j[cand])] == 0)
        return out

    def restore_deepest(self, alive: np.ndarray) -> np.ndarray:
        """``alive`` (a mask) with, per view, the deepest removed voxel back over each 2x2
        mask cell that no voxel of ``alive`` covers (views in order, each seeing the last's)."""
        alive = alive.copy()
        for cam, (i, j, z, ok, _c) in zip(self.cameras, self.views):
            cell = self._cells(cam, i, j)
            cand = np.flatnonzero(~alive & ok & (self._cell_counts(cam, i, j, alive)[cell] == 0))
            if cand.size:
                cand = cand[np.argsort(-z[cand], kind="stable")]
                _, first = np.unique(cell[cand], return_index=True)
                alive[cand[first]] = True
        return alive


def photo_carve(
    cameras: Sequence[Camera],
    images: np.ndarray,
    P: np.ndarray,
    occ: np.ndarray,
    grid: int,
    tau: float,
    max_iter: int = 100,
    progress: Callable[[str], None] | None = None,
) -> np.ndarray:
    """Space carving (Kutulakos and Seitz 2000) of the occupancy ``occ`` ``[grid**3]``.

    A visual hull cannot carve concavities: it closes a plate or a bowl with a lid at the
    height of its rim, and Gaussians started there stay as floaters. Each pass removes the
    surface voxels whose colour over the views that see them (z-buffered against the
    current surface) has an RMS deviation above ``tau``, except where that would uncover
    part of a silhouette (a hole through a thin plate). It stops when a pass removes nothing.
    ``progress(message)`` is called before each pass.
    """
    idx = np.flatnonzero(occ)
    vv = _VoxelViews(cameras, images, P[idx])
    alive = np.ones(idx.size, bool)
    full = np.zeros(grid**3, bool)
    for k in range(max_iter):
        if progress is not None:
            progress(f"photo carving, pass {k + 1}, {int(alive.sum())} voxels")
        full[:] = False
        full[idx[alive]] = True
        s_ix = np.flatnonzero(surface_voxels(full.reshape(grid, grid, grid)).reshape(-1)[idx] & alive)
        cols, vis = vv.visible_colours(s_ix, tol=2.0 / grid)
        mean, nv = vv.mean_colour(cols, vis)
        rms = np.sqrt(((((cols - mean[:, None]) ** 2) * vis[..., None]).sum(1) / np.maximum(nv, 1)[:, None]).mean(1))
        bad = (nv >= 2) & (rms > tau)
        if bad.any():
            trial = alive.copy()
            trial[s_ix[bad]] = False
            cand = np.flatnonzero(bad)
            bad[cand[vv.uncovered(trial, s_ix[cand])]] = False
        if not bad.any():
            break
        alive[s_ix[bad]] = False
    out = np.zeros(grid**3, bool)
    out[idx[alive]] = True
    return out


#: stereo runs on the training views downscaled to at most this many pixels on the longer side
STEREO_MAX_SIDE = 256


def stereo_carve(
    cameras: Sequence[Camera],
    images: np.ndarray,
    P: np.ndarray,
    occ: np.ndarray,
    grid: int,
    planes: int = 128,
    patch_in_mask: bool = False,
    progress: Callable[[str], None] | None = None,
) -> np.ndarray:
    """``occ`` without the free space that plane-sweep stereo proves (:mod:`.stereo`).

    Depth maps (``planes`` planes, ZNCC over 5x5 colour patches, the best 2 of the 4
    nearest views, textured pixels in the mask; with ``patch_in_mask`` only those whose
    whole patch is in it) are kept where another view's depth agrees within 0.6 voxel; a
    voxel more than 1.5 voxels in front of the kept depth in at least 2 views is removed,
    but a 2x2 cell of a mask left without voxels gets back the deepest voxel removed over
    it (a silhouette is never uncovered, as in :func:`photo_carve`). Runs on
    the views downscaled to at most ``STEREO_MAX_SIDE`` pixels. ``progress(message)`` is called
    before each view's sweep.
    """
    from .stereo import consistent_depths, free_space_carve, plane_sweep_depths

    side = max(max(c.width, c.height) for c in cameras)
    if side > STEREO_MAX_SIDE:
        cams, imgs = prepare_views(cameras, images, STEREO_MAX_SIDE)
    else:
        cams, imgs = list(cameras), images
    voxel = 2.0 / grid
    depths = plane_sweep_depths(
        cams,
        imgs,
        P,
        occ,
        grid,
        planes=planes,
        patch_in_mask=patch_in_mask,
        progress=None if progress is None else lambda k, n: progress(f"stereo, {planes} planes: view {k + 1}/{n}"),
    )
    depths = consistent_depths(cams, depths, tol=0.6 * voxel, min_views=1)
    carved = free_space_carve(cams, depths, P, occ, grid, margin=1.5 * voxel, min_votes=2)
    # as photo_carve: never uncover a silhouette (wrong depths at a rim would punch through a
    # wall); the deepest removed voxel over a cell is the one nearest the surface the ray reached
    idx = np.flatnonzero(occ)
    if carved[idx].all():
        return carved
    carved[idx[_VoxelViews(cams, imgs, P[idx]).restore_deepest(carved[idx])]] = True
    return carved


def hull_points(
    cameras: Sequence[Camera],
    images: np.ndarray,
    n_points: int,
    grid: int,
    gen: torch.Generator,
    volume: float = 0.0,
    carve_tau: float = 0.0,
    stereo_planes: int = 0,
    stereo_patch_in_mask: bool = False,
    stage_seconds: dict[str, float] | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Points ``[n, 3]`` and colours ``[n, 3]`` on the surface of the visual hull.

    Voxel centres in the unit ball are carved by every view whose (1-pixel dilated) alpha
    mask is below 0.5 where they project; points outside a view's image are kept. With
    ``stereo_planes > 0`` the free space that plane-sweep stereo proves is removed
    (:func:`stereo_carve`); with ``carve_tau > 0`` the rest is then space-carved for
    photo-consistency (:func:`photo_carve`). The surface voxels (an empty 6-neighbour) are sampled with a
    uniform jitter; a fraction ``volume`` of the points is drawn inside instead. A point's
    colour is the mean over the views that see its voxel (z-buffered against the surface).
    ``stage_seconds``, if given, gets the seconds of ``visual_hull``, ``stereo_carve`` and
    ``photo_carve`` (0 for a stage that does not run); ``progress(message)`` hears of each stage.
    """
    report = progress or (lambda msg: None)
    t0 = time.perf_counter()
    report(f"visual hull, {grid}^3 voxels")
    P, occ = visual_hull(cameras, images, grid)
    t1 = time.perf_counter()
    if stereo_planes > 0:
        occ = stereo_carve(cameras, images, P, occ, grid, stereo_planes, stereo_patch_in_mask, progress=report)
    t2 = time.perf_counter()
    if carve_tau > 0:
        occ = photo_carve(cameras, images, P, occ, grid, carve_tau, progress=report)
    if stage_seconds is not None:
        stage_seconds.update(visual_hull=t1 - t0, stereo_carve=t2 - t1, photo_carve=time.perf_counter() - t2)
    vox = occ.reshape(grid, grid, grid)
    surface = np.flatnonzero(surface_voxels(vox).reshape(-1))
    if surface.size == 0:
        raise GaussianError(
            "visual hull is empty: the alpha masks carve away the whole unit sphere "
            "(are the cameras and masks consistent? is the object inside the unit sphere?)"
        )
    n_vol = int(round(n_points * min(max(volume, 0.0), 1.0)))
    pick = torch.randint(0, surface.size, (n_points - n_vol,), generator=gen).numpy()
    idx = surface[pick]
    if n_vol:
        inside = np.flatnonzero(occ)
        idx = np.concatenate([idx, inside[torch.randint(0, inside.size, (n_vol,), generator=gen).numpy()]])
    jitter = (torch.rand(n_points, 3, generator=gen, dtype=torch.float64).numpy() - 0.5) * (2.0 / grid)
    pts = P[idx] + jitter
    # colours: the mean over the views that see each surface voxel (grey where none does, and inside)
    cols, vis = _VoxelViews(cameras, images, P[surface]).visible_colours(np.arange(surface.size), tol=2.0 / grid)
    mean, nv = _VoxelViews.mean_colour(cols, vis)
    grid_col = np.full((P.shape[0], 3), 0.5)
    grid_col[surface] = np.where(nv[:, None] > 0, mean, 0.5)
    colors = grid_col[idx]
    return pts, colors


def initial_gaussians(
    ic: InitConfig,
    max_scale: float,
    sh_degree: int,
    cameras: Sequence[Camera],
    images: np.ndarray,
    gen: torch.Generator,
    stage_seconds: dict[str, float] | None = None,
    progress: Callable[[str], None] | None = None,
) -> Gaussians:
    """The Gaussians a fit starts from: isotropic, at the hull points or at random in the unit
    ball, scaled by the distance to their 3 nearest neighbours (at most ``max_scale``), with SH of
    ``sh_degree`` (``stage_seconds``, ``progress``: as :func:`hull_points`)."""
    if ic.kind == "hull":
        pts, cols = hull_points(
            cameras,
            images,
            ic.points,
            ic.hull_grid,
            gen,
            ic.hull_volume,
            ic.carve_tau,
            ic.stereo_planes,
            ic.stereo_patch_in_mask,
            stage_seconds,
            progress,
        )
    else:
        d = torch.randn(ic.points, 3, generator=gen, dtype=torch.float64)
        r = torch.rand(ic.points, 1, generator=gen, dtype=torch.float64) ** (1 / 3)
        pts = (d / d.norm(dim=1, keepdim=True) * r).numpy()
        cols = torch.rand(ic.points, 3, generator=gen, dtype=torch.float64).numpy()
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(pts).query(pts, k=4)
    scale = np.sqrt(np.mean(dist[:, 1:] ** 2, axis=1))
    scale = np.clip(scale, 1e-4, max_scale)
    g = Gaussians.from_points(
        torch.as_tensor(pts, dtype=torch.float32),
        torch.as_tensor(cols, dtype=torch.float32),
        torch.as_tensor(scale, dtype=torch.float32),
        opacity=ic.opacity,
        sh_degree=sh_degree,
    )
    return g
