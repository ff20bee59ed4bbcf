"""A base mesh of several pieces (``mesh_extractor="density-parts"``, ``semmorph3d-hybrid-graph``).

Every extractor of :mod:`texmorph_gaussians.geometry.extract` returns the largest closed component and
its decimation keeps the largest again: the hybrid graph's claim (paper Sec. 3.3, its k-NN edges
"bridge moderate topological gaps") cannot show on one piece. This extractor is the ``density``
one (the same density grid, free space from the rendered depths, closing and hole filling) with
every piece of at least ``min_share`` of the solid's voxels kept, each piece decimated to its share
of the vertex budget. :func:`bridge_components` in :mod:`texmorph_methods.semmorph3d.graph` joins what
the k-NN edges leave apart, so the geodesics stay finite.
"""

from __future__ import annotations

import time
from typing import Callable, Sequence

import numpy as np

from texmorph.errors import TexmorphError
from texmorph.types import Camera

from texmorph_gaussians.geometry.extract import ExtractResult, occupancy, orient_outward
from texmorph_gaussians.geometry.mesh import Mesh, clean, decimate, unique_edges
from texmorph_gaussians.model import Gaussians

__all__ = ["parts_mesh", "mesh_components"]


def mesh_components(mesh: Mesh) -> np.ndarray:
    """``[V]`` the connected component (through shared edges) of every vertex, 0 the one with most faces."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    e = unique_edges(mesh.faces)
    n = mesh.n_vertices
    _, lab = connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
    order = np.argsort(-np.bincount(lab[mesh.faces[:, 0]], minlength=lab.max() + 1), kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[lab]


def _pieces(occ: np.ndarray, min_share: float) -> np.ndarray:
    """Close one-voxel gaps, fill each piece's inside and keep the pieces of at least ``min_share`` of the voxels."""
    from scipy import ndimage

    occ = ndimage.binary_closing(np.pad(occ, 1), iterations=1)[1:-1, 1:-1, 1:-1]
    occ = ndimage.binary_fill_holes(occ)
    lab, n = ndimage.label(occ)
    if n == 0:
        raise TexmorphError("mesh extraction: the occupancy grid is empty (no Gaussian reaches the level)")
    sizes = ndimage.sum_labels(occ, lab, index=np.arange(1, n + 1))
    return np.isin(lab, 1 + np.nonzero(sizes >= min_share * sizes.sum())[0])


def parts_mesh(
    g: Gaussians,
    cameras: Sequence[Camera] | None,
    n_vertices: int = 2000,
    resolution: int = 128,
    level: float = 0.3,
    min_share: float = 0.01,
    progress: Callable[[str], None] | None = None,
) -> ExtractResult:
    """Every piece of the fitted Gaussians ``g`` of at least ``min_share`` of the solid (module docstring),
    each decimated to its share of about ``n_vertices`` vertices."""
    from scipy import ndimage
    from skimage.measure import marching_cubes

    report = progress or (lambda msg: None)
    t0 = time.perf_counter()
    grid, occ = occupancy(g, cameras, resolution, level, report)
    report("pieces and marching cubes")
    field = ndimage.gaussian_filter(_pieces(occ, min_share).astype(np.float32), 1.0)
    v, f, _, _ = marching_cubes(np.pad(field, 1), level=0.5)
    full = orient_outward(clean(Mesh(grid.origin + (v - 0.5) * grid.voxel, f)))
    lab = mesh_components(full)
    face_lab = lab[full.faces[:, 0]]
    counts = np.bincount(face_lab)
    parts = []
    for c in np.nonzero(counts >= min_share * len(full.faces))[0]:
        piece = clean(Mesh(full.vertices, full.faces[face_lab == c]))
        share = counts[c] / counts[counts >= min_share * len(full.faces)].sum()
        parts.append(decimate(piece, max(20, int(round(share * n_vertices)))))
    report(f"{len(parts)} piece(s), decimated to about {n_vertices} vertices")
    offsets = np.cumsum([0] + [p.n_vertices for p in parts])
    mesh = Mesh(
        np.concatenate([p.vertices for p in parts]), np.concatenate([p.faces + o for p, o in zip(parts, offsets)])
    )
    return ExtractResult(mesh, full, time.perf_counter() - t0, "density-parts")
