"""Vertex normals for rendering: smooth across UV seams, sharp across real creases."""

from __future__ import annotations

import numpy as np

__all__ = ["smooth_vertex_normals"]


def smooth_vertex_normals(vertices: np.ndarray, faces: np.ndarray, crease_deg: float = 60.0) -> np.ndarray:
    """Area-weighted vertex normals ``[V, 3]``.

    Vertices at the same position (UV-seam duplicates, pole fans) share their normal when
    their own normals are within ``crease_deg`` of each other, so seams do not show as
    shading creases while a box's or a cylinder's edges (duplicated vertices whose faces
    meet at 90 degrees) stay sharp.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # length = 2 * area
    own = np.zeros_like(v)
    for k in range(3):
        np.add.at(own, f[:, k], fn)
    unit = own / np.maximum(np.linalg.norm(own, axis=1, keepdims=True), 1e-30)
    _, group = np.unique(np.round(v, 6), axis=0, return_inverse=True)
    group = group.reshape(-1)
    order = np.argsort(group, kind="stable")
    sizes = np.bincount(group)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    rep = sizes[group]  # each vertex meets every member of its position group
    vi = np.repeat(np.arange(len(v)), rep)
    offs = np.arange(rep.sum()) - np.repeat(np.cumsum(rep) - rep, rep)
    wi = order[starts[group[vi]] + offs]
    keep = (unit[vi] * unit[wi]).sum(axis=1) >= np.cos(np.radians(crease_deg))
    acc = np.zeros_like(v)
    np.add.at(acc, vi[keep], own[wi[keep]])
    norm = np.linalg.norm(acc, axis=1, keepdims=True)
    return np.where(norm > 0, acc / np.maximum(norm, 1e-30), np.array([0.0, 0.0, 1.0]))
