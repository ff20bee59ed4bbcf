"""Intrinsic per-vertex descriptors from the mesh Laplacian: the heat kernel signature (HKS,
Sun et al. 2009) and the wave kernel signature (WKS, Aubry et al. 2011).

Both depend only on the mesh's intrinsic geometry (edge lengths and angles), so a rotated
or translated copy of a mesh has the same descriptors: a correspondence built on them does
not need the two objects to be aligned.

    L phi_k = lambda_k M phi_k      (cotangent stiffness L, lumped mass M, phi_k^T M phi_k = 1)
    HKS(x, s) = sum_k exp(-lambda_k s) phi_k(x)^2
    WKS(x, e) = sum_k phi_k(x)^2 exp(-(e - log lambda_k)^2 / (2 sigma^2)) / sum_k exp(...)

:func:`spectral_descriptors` returns log(HKS) and log(WKS), each channel divided by its mean
over the vertices first (objects of different surface area then have comparable values).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from texmorph.errors import TexmorphError

__all__ = [
    "cotangent_laplacian",
    "laplacian_eigen",
    "heat_kernel_signature",
    "wave_kernel_signature",
    "spectral_descriptors",
    "Spectrum",
]


def cotangent_laplacian(vertices: np.ndarray, faces: np.ndarray):
    """(L, M): the cotangent stiffness matrix ``[V, V]`` (sparse CSR, positive semi-definite,
    rows sum to 0) and the lumped (barycentric) mass ``[V]`` (a third of each adjacent face's area)."""
    import scipy.sparse as sp

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise TexmorphError(
            f"cotangent_laplacian: need vertices [V, 3] and faces [F, 3], got {list(v.shape)} and {list(f.shape)}"
        )
    n = len(v)
    rows, cols, vals = [], [], []
    for a, b, c in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        u = v[f[:, a]] - v[f[:, c]]
        w = v[f[:, b]] - v[f[:, c]]
        cross = np.linalg.norm(np.cross(u, w), axis=1)
        cot = (u * w).sum(1) / np.maximum(cross, 1e-12)  # the angle at c, opposite edge (a, b)
        rows += [f[:, a], f[:, b]]
        cols += [f[:, b], f[:, a]]
        vals += [0.5 * cot, 0.5 * cot]
    W = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    L = sp.diags(np.asarray(W.sum(1)).ravel()) - W
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    mass = np.bincount(f.ravel(), weights=np.repeat(area / 3.0, 3), minlength=n)
    return L.tocsr(), np.maximum(mass, 1e-12)


@dataclass(frozen=True, eq=False)
class Spectrum:
    """The smallest eigenpairs of ``L phi = lambda M phi``."""

    evals: np.ndarray  # [k] ascending, the first ~0
    evecs: np.ndarray  # [V, k], M-orthonormal


def laplacian_eigen(vertices: np.ndarray, faces: np.ndarray, k: int = 64) -> Spectrum:
    """The ``k`` smallest eigenpairs (shift-invert Lanczos, scipy ``eigsh``, float64, a fixed
    start vector: the same mesh gives the same eigenvectors, up to their sign)."""
    from scipy.sparse.linalg import eigsh
    import scipy.sparse as sp

    L, m = cotangent_laplacian(vertices, faces)
    n = L.shape[0]
    k = int(min(k, n - 2))
    if k < 2:
        raise TexmorphError(f"laplacian_eigen: a mesh of {n} vertices has too few eigenpairs for k = {k}")
    M = sp.diags(m)
    evals, evecs = eigsh(L, k=k, M=M, sigma=-1e-8, which="LM", v0=np.ones(n))
    order = np.argsort(evals)
    return Spectrum(np.maximum(evals[order], 0.0), evecs[:, order])


def heat_kernel_signature(spec: Spectrum, n: int = 16) -> np.ndarray:
    """``[V, n]`` HKS at ``n`` times log-spaced over [4 ln 10 / lambda_max, 4 ln 10 / lambda_1]
    (Sun et al.'s range), the constant eigenvector left out."""
    lam, phi = spec.evals[1:], spec.evecs[:, 1:]
    lo, hi = 4 * np.log(10) / lam[-1], 4 * np.log(10) / max(lam[0], 1e-12)
    ts = np.geomspace(lo, hi, n)
    return (phi**2) @ np.exp(-np.outer(lam, ts))


def wave_kernel_signature(spec: Spectrum, n: int = 16, variance: float = 6.0) -> np.ndarray:
    """``[V, n]`` WKS at ``n`` log-energies spread over [log lambda_1, log lambda_max] with
    Aubry et al.'s band width sigma = variance x (the energies' spacing), the constant
    eigenvector left out."""
    lam, phi = spec.evals[1:], spec.evecs[:, 1:]
    log_l = np.log(np.maximum(lam, 1e-12))
    e = np.linspace(log_l[0], log_l[-1], n + 2)[1:-1]
    sigma = variance * (e[1] - e[0]) if n > 1 else 1.0
    g = np.exp(-((e[None, :] - log_l[:, None]) ** 2) / (2 * sigma**2))  # [k, n]
    return ((phi**2) @ g) / np.maximum(g.sum(0, keepdims=True), 1e-300)


def spectral_descriptors(
    vertices: np.ndarray, faces: np.ndarray, k: int = 64, n_hks: int = 8, n_wks: int = 16
) -> np.ndarray:
    """``[V, n_hks + n_wks]`` float64: log of each HKS and WKS channel divided by its mean over
    the vertices (module docstring); invariant to a rigid motion of the mesh."""
    spec = laplacian_eigen(vertices, faces, k)
    cols = []
    for d in (
        heat_kernel_signature(spec, n_hks) if n_hks else None,
        wave_kernel_signature(spec, n_wks) if n_wks else None,
    ):
        if d is not None:
            cols.append(np.log(np.maximum(d / np.maximum(d.mean(0, keepdims=True), 1e-300), 1e-12)))
    if not cols:
        raise TexmorphError("spectral_descriptors: need n_hks > 0 or n_wks > 0")
    return np.concatenate(cols, 1)
