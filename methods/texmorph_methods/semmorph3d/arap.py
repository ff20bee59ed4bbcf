"""The as-rigid-as-possible energy (Sorkine and Alexa 2007) between two states of a mesh.

For a rest state ``X`` and a deformed state ``Y`` of the same vertices, with directed
edges (i, j) and weights w_ij::

    R_i    = argmin over rotations of  sum_j w_ij |(y_j - y_i) - R (x_j - x_i)|^2
           = V diag(1, 1, det(V U^T)) U^T   where  U S V^T = sum_j w_ij (x_j - x_i)(y_j - y_i)^T
    E(X,Y) = sum_ij w_ij |(y_j - y_i) - R_i (x_j - x_i)|^2  /  sum_ij w_ij |x_j - x_i|^2

The normalisation makes the energy free of the object's scale (0 for any rigid motion,
about the squared relative stretch otherwise). The rotations are computed without a
gradient: at the optimal R_i the energy's derivative with respect to R_i is zero, so the
gradient with respect to Y is the same (checked in the tests), and the SVD's backward,
unstable at repeated singular values, is never needed. They come from
:func:`.kernels.nearest_rotations` (compiled on the CPU; torch's SVD is its twin).

:func:`arap_energy` is vectorised over a batch of state pairs; :func:`arap_reference`
is its slow twin, one vertex at a time.
"""

from __future__ import annotations

import numpy as np
import torch

from texmorph.errors import TexmorphError

from .kernels import nearest_rotations

__all__ = [
    "directed_edges",
    "cotangent_weights",
    "arap_energy",
    "arap_reference",
    "best_rotations",
    "face_edges",
    "arap_energy_edges",
]


def directed_edges(faces: np.ndarray) -> np.ndarray:
    """Both directions of every mesh edge ``[2E, 2]``."""
    from texmorph_gaussians.geometry.mesh import unique_edges

    e = unique_edges(np.asarray(faces))
    return np.concatenate([e, e[:, ::-1]])


def cotangent_weights(vertices: np.ndarray, faces: np.ndarray, edges: np.ndarray, floor: float = 1e-4) -> np.ndarray:
    """Cotangent weights ``[len(edges)]`` (half the sum of the cotangents of the opposite
    angles), clamped below at ``floor``: decimated meshes give negative and huge ones."""
    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces)
    acc: dict[tuple[int, int], float] = {}
    for a, b, c in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        u = v[f[:, a]] - v[f[:, c]]
        w = v[f[:, b]] - v[f[:, c]]
        cot = (u * w).sum(1) / np.maximum(np.linalg.norm(np.cross(u, w), axis=1), 1e-12)
        for i, j, ct in zip(f[:, a].tolist(), f[:, b].tolist(), cot.tolist()):
            key = (min(i, j), max(i, j))
            acc[key] = acc.get(key, 0.0) + 0.5 * ct
    return np.array([max(floor, min(1e4, acc.get((min(i, j), max(i, j)), floor))) for i, j in edges.tolist()])


@torch.no_grad()
def best_rotations(x: torch.Tensor, y: torch.Tensor, edges: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Per-vertex optimal rotations ``[..., V, 3, 3]`` from rest ``x`` to deformed ``y``
    (``[..., V, 3]``), edges ``[E, 2]``, weights ``[E]``."""
    i, j = edges[:, 0], edges[:, 1]
    ex = x[..., j, :] - x[..., i, :]
    ey = y[..., j, :] - y[..., i, :]
    outer = weights[:, None, None] * ex[..., :, None] * ey[..., None, :]  # [..., E, 3, 3]
    cov = torch.zeros(*x.shape[:-1], 3, 3, dtype=x.dtype, device=x.device)
    cov.index_add_(cov.ndim - 3, i, outer)
    return nearest_rotations(cov)


def arap_energy(
    x: torch.Tensor, y: torch.Tensor, edges: torch.Tensor, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Normalised ARAP energy of deforming ``x`` into ``y`` (module docstring).

    ``x``, ``y``: ``[..., V, 3]`` (a leading batch of state pairs is allowed); ``edges``
    ``[E, 2]`` directed (both directions, :func:`directed_edges`); ``weights`` ``[E]``
    (default uniform). Returns ``[...]``. The rotations are constant for autograd.
    """
    if x.shape != y.shape or x.shape[-1] != 3:
        raise TexmorphError(f"arap_energy: x and y must both be [..., V, 3], got {list(x.shape)} and {list(y.shape)}")
    if edges.ndim != 2 or edges.shape[1] != 2:
        raise TexmorphError(f"arap_energy: edges must be [E, 2], got {list(edges.shape)}")
    w = torch.ones(edges.shape[0], dtype=x.dtype, device=x.device) if weights is None else weights.to(x.dtype)
    R = best_rotations(x.detach(), y.detach(), edges, w)
    i, j = edges[:, 0], edges[:, 1]
    ex = x[..., j, :] - x[..., i, :]
    ey = y[..., j, :] - y[..., i, :]
    rx = (R[..., i, :, :] @ ex[..., :, None])[..., 0]
    num = (w * ((ey - rx) ** 2).sum(-1)).sum(-1)
    den = (w * (ex**2).sum(-1)).sum(-1).clamp_min(1e-20)
    return num / den


def arap_reference(x: np.ndarray, y: np.ndarray, edges: np.ndarray, weights: np.ndarray | None = None) -> float:
    """The slow twin of :func:`arap_energy` for one state pair (numpy, vertex by vertex)."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    w = np.ones(len(edges)) if weights is None else np.asarray(weights, dtype=np.float64)
    nbrs: dict[int, list[tuple[int, float]]] = {}
    for (i, j), wij in zip(edges.tolist(), w.tolist()):
        nbrs.setdefault(i, []).append((j, wij))
    num = den = 0.0
    for i, lst in nbrs.items():
        S = np.zeros((3, 3))
        for j, wij in lst:
            S += wij * np.outer(x[j] - x[i], y[j] - y[i])
        U, _, Vt = np.linalg.svd(S)
        R = Vt.T @ U.T
        if np.linalg.det(R) < 0:
            Vt[2] *= -1
            R = Vt.T @ U.T
        for j, wij in lst:
            r = (y[j] - y[i]) - R @ (x[j] - x[i])
            num += wij * float(r @ r)
            den += wij * float((x[j] - x[i]) @ (x[j] - x[i]))
    return num / max(den, 1e-20)


def face_edges(faces: np.ndarray) -> np.ndarray:
    """The edges of every face, listed once per face ``[3F, 2]`` (an interior edge twice): the
    neighbourhood NeuroMorph's ARAP sums over (``triv[:, [0, 1]], [0, 2], [1, 2]``)."""
    f = np.asarray(faces, dtype=np.int64)
    return np.concatenate([f[:, [0, 1]], f[:, [0, 2]], f[:, [1, 2]]])


def arap_energy_edges(x: torch.Tensor, y: torch.Tensor, edges: torch.Tensor, reg: float = 1e-6) -> torch.Tensor:
    """NeuroMorph's ARAP energy of deforming ``x`` into ``y`` (``[V, 3]`` each), unnormalised:

        S_v  = sum over edges (i, j) at v of (y_i - y_j)(x_i - x_j)^T,   R_v = the rotation nearest S_v
        E    = sum_(i, j) |(y_i - y_j) - (R_i + R_j) / 2 (x_i - x_j)|^2 + reg |y - x|^2

    over ``edges [E, 2]`` (undirected, as :func:`face_edges` lists them). The rotations are
    constant for autograd (NeuroMorph differentiates through its SVD)."""
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise TexmorphError(f"arap_energy_edges: x and y must both be [V, 3], got {list(x.shape)} and {list(y.shape)}")
    i, j = edges[:, 0], edges[:, 1]
    ex = x[i] - x[j]
    ey = y[i] - y[j]
    with torch.no_grad():
        outer = ey.detach()[:, :, None] * ex.detach()[:, None, :]  # [E, 3, 3]
        S = torch.zeros(x.shape[0], 3, 3, dtype=x.dtype)
        S.index_add_(0, i, outer)
        S.index_add_(0, j, outer)
        R = nearest_rotations(S.transpose(1, 2))  # maps x-differences onto y-differences
        Re = 0.5 * (R[i] + R[j])
    r = ey - (Re @ ex[:, :, None])[..., 0]
    return (r**2).sum() + reg * ((y - x) ** 2).sum()
