"""Two compiled parts of SemMorph3D's training step: the graph convolution's product ``A_hat X``
for a symmetric ``A_hat``, and ARAP's nearest rotations.

The GCNs of :mod:`.networks` multiply the normalised adjacency (``[V, V]``, about 7 entries a row
on a 2000-vertex scaffold) by ``[V, 128]`` features, and the flow by ``[V, 4 x 128]`` (four times
at once), five layers deep, forward and backward, every training step. torch's COO product
fills its output with zeros, then adds one scaled row at a time (4.0 ms at ``[2002, 512]`` on
two threads); :func:`csr_product_kernel` walks the rows once, each entry's row added in a
vectorised loop (0.7 ms, one thread). As ``A_hat`` is symmetric, the product's gradient in ``X``
is the same product of the incoming gradient (:func:`symmetric_product`).

The readable twin is ``torch.sparse.mm`` (and autograd through it); a test compares both,
values and gradients.

:func:`nearest_rotations` is ARAP's rotation per vertex, ``R = V diag(1, 1, det(V U^T)) U^T`` for
``C = U S V^T``: torch's batched SVD calls LAPACK once per 3 x 3 matrix (19.5 ms for the 8008 of
a training step at four states of 2002 vertices); :func:`rotations_kernel` takes a Jacobi
eigendecomposition of ``C^T C`` in float64 instead (4.8 ms), with LAPACK's SVD kept for the
matrices of rank below two (or nearly). Its twin is :func:`nearest_rotations_reference` (torch's SVD).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
import torch

__all__ = [
    "csr_product_kernel",
    "symmetric_product",
    "rotations_kernel",
    "nearest_rotations",
    "nearest_rotations_reference",
]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def csr_product_kernel(indptr, indices, values, x, out):  # pragma: no cover - compiled
    """``out = A x`` for ``A`` in CSR form (``indptr [V + 1]``, ``indices [nnz]``, ``values
    [nnz]``) and dense ``x [V, K]``, ``out [V, K]``: each row the sum of its entries' rows of ``x``
    in column order (the order torch's coalesced COO keeps them)."""
    n, k = out.shape
    for i in range(n):
        row = out[i]
        row[:] = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            w = values[p]
            src = x[indices[p]]
            for c in range(k):
                row[c] += w * src[c]


def _csr(adj: torch.Tensor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The CSR arrays of a coalesced COO matrix (its entries are already sorted by row, then column)."""
    idx = adj._indices()
    indptr = np.zeros(adj.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(idx[0].numpy(), minlength=adj.shape[0]), out=indptr[1:])
    return indptr, np.ascontiguousarray(idx[1].numpy()), np.ascontiguousarray(adj._values().numpy())


def _compiled_ok(adj: torch.Tensor, x: torch.Tensor) -> bool:
    return (
        adj.layout == torch.sparse_coo
        and adj.is_coalesced()
        and adj.device.type == "cpu"
        and x.device.type == "cpu"
        and x.dtype == adj.dtype
        and x.dtype in (torch.float32, torch.float64)
        and not adj.requires_grad
    )


class _SymmetricProduct(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, adj: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        csr = _csr(adj)
        ctx.csr = csr
        return _apply(csr, x)

    @staticmethod
    def backward(ctx: Any, g: torch.Tensor) -> tuple[None, torch.Tensor]:
        return None, _apply(ctx.csr, g)


def _apply(csr: tuple[np.ndarray, np.ndarray, np.ndarray], x: torch.Tensor) -> torch.Tensor:
    xc = x.detach().contiguous()
    out = torch.empty_like(xc)
    csr_product_kernel(*csr, xc.numpy(), out.numpy())
    return out


def symmetric_product(adj: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``adj @ x`` for a symmetric sparse ``adj [V, V]`` (no gradient) and ``x [V, K]``, with the
    gradient in ``x``: the compiled kernel on the CPU for a coalesced COO matrix of ``x``'s float
    dtype, ``torch.sparse.mm`` otherwise. The symmetry is the caller's promise (the gradient
    is ``adj @ g``, not ``adj.T @ g``); :func:`.networks.normalized_adjacency` makes such matrices.

    >>> from texmorph_methods.semmorph3d.networks import normalized_adjacency
    >>> adj = normalized_adjacency(np.array([[0, 1], [1, 2]]), 3)
    >>> x = torch.arange(6.0).reshape(3, 2)
    >>> torch.allclose(symmetric_product(adj, x), torch.sparse.mm(adj, x))
    True
    """
    if adj.ndim != 2 or adj.shape[0] != adj.shape[1] or x.ndim != 2 or x.shape[0] != adj.shape[1]:
        raise ValueError(f"symmetric_product: need adj [V, V] and x [V, K], got {list(adj.shape)} and {list(x.shape)}")
    if not _compiled_ok(adj, x):
        return torch.sparse.mm(adj, x)
    return _SymmetricProduct.apply(adj, x)


#: a matrix whose second singular value is below this share of its first goes to LAPACK's SVD (rank one
#: or zero, or nearly): ``u_2 = C v_2 / s_2`` from the eigenvectors of ``C^T C`` carries an error of about
#: ``eps (s_1 / s_2)^2``, 1e-10 at this ratio in float64
_RANK2 = 1e-3


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _symmetric_eigen3(a, v):  # pragma: no cover - compiled
    """Cyclic Jacobi on the symmetric 3 x 3 ``a`` (float64, overwritten: its diagonal ends as the
    eigenvalues), the eigenvectors into the columns of ``v``."""
    for r in range(3):
        for c in range(3):
            v[r, c] = 1.0 if r == c else 0.0
    for _ in range(60):
        off = a[0, 1] * a[0, 1] + a[0, 2] * a[0, 2] + a[1, 2] * a[1, 2]
        diag = a[0, 0] * a[0, 0] + a[1, 1] * a[1, 1] + a[2, 2] * a[2, 2]
        if off <= 1e-36 * diag or off == 0.0:
            return
        for p, q in ((0, 1), (0, 2), (1, 2)):
            apq = a[p, q]
            if apq == 0.0:
                continue
            theta = (a[q, q] - a[p, p]) / (2.0 * apq)
            if abs(theta) > 1e150:
                t = 0.5 / theta
            else:
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
            c = 1.0 / np.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):  # a J
                akp, akq = a[k, p], a[k, q]
                a[k, p] = c * akp - s * akq
                a[k, q] = s * akp + c * akq
            for k in range(3):  # J^T (a J)
                apk, aqk = a[p, k], a[q, k]
                a[p, k] = c * apk - s * aqk
                a[q, k] = s * apk + c * aqk
            for k in range(3):  # v J
                vkp, vkq = v[k, p], v[k, q]
                v[k, p] = c * vkp - s * vkq
                v[k, q] = s * vkp + c * vkq


@numba.njit(cache=True, nogil=True, error_model="numpy")
def rotations_kernel(cov, out):  # pragma: no cover - compiled
    """``out[n] = V diag(1, 1, det(V U^T)) U^T`` for ``cov[n] = U S V^T`` (``[N, 3, 3]`` each, any
    float dtype in, computed in float64): with ``v_1, v_2`` the eigenvectors of ``C^T C`` of its two
    largest eigenvalues ``s_k^2`` and ``u_k = C v_k / s_k``, the rotation is
    ``v_1 u_1^T + v_2 u_2^T + (v_1 x v_2)(u_1 x u_2)^T`` (the third pair's signs cancel); LAPACK's
    SVD where ``s_2 < 1e-3 s_1``."""
    n = cov.shape[0]
    c = np.empty((3, 3))
    a = np.empty((3, 3))
    v = np.empty((3, 3))
    for m in range(n):
        for r in range(3):
            for k in range(3):
                c[r, k] = cov[m, r, k]
        for r in range(3):
            for k in range(3):
                a[r, k] = c[0, r] * c[0, k] + c[1, r] * c[1, k] + c[2, r] * c[2, k]
        _symmetric_eigen3(a, v)
        i1, i2, i3 = 0, 1, 2  # the eigenvalues' order, largest first
        if a[i1, i1] < a[i2, i2]:
            i1, i2 = i2, i1
        if a[i2, i2] < a[i3, i3]:
            i2, i3 = i3, i2
        if a[i1, i1] < a[i2, i2]:
            i1, i2 = i2, i1
        s1 = np.sqrt(max(a[i1, i1], 0.0))
        s2 = np.sqrt(max(a[i2, i2], 0.0))
        if not s2 > _RANK2 * s1:
            U, _, Vt = np.linalg.svd(c)
            Vm = Vt.T.copy()
            if np.linalg.det(Vm @ U.T) < 0:
                Vm[:, 2] = -Vm[:, 2]
            R = Vm @ U.T
            for r in range(3):
                for k in range(3):
                    out[m, r, k] = R[r, k]
            continue
        v1x, v1y, v1z = v[0, i1], v[1, i1], v[2, i1]
        v2x, v2y, v2z = v[0, i2], v[1, i2], v[2, i2]
        u1x = (c[0, 0] * v1x + c[0, 1] * v1y + c[0, 2] * v1z) / s1
        u1y = (c[1, 0] * v1x + c[1, 1] * v1y + c[1, 2] * v1z) / s1
        u1z = (c[2, 0] * v1x + c[2, 1] * v1y + c[2, 2] * v1z) / s1
        u2x = (c[0, 0] * v2x + c[0, 1] * v2y + c[0, 2] * v2z) / s2
        u2y = (c[1, 0] * v2x + c[1, 1] * v2y + c[1, 2] * v2z) / s2
        u2z = (c[2, 0] * v2x + c[2, 1] * v2y + c[2, 2] * v2z) / s2
        v3x, v3y, v3z = v1y * v2z - v1z * v2y, v1z * v2x - v1x * v2z, v1x * v2y - v1y * v2x
        u3x, u3y, u3z = u1y * u2z - u1z * u2y, u1z * u2x - u1x * u2z, u1x * u2y - u1y * u2x
        out[m, 0, 0] = v1x * u1x + v2x * u2x + v3x * u3x
        out[m, 0, 1] = v1x * u1y + v2x * u2y + v3x * u3y
        out[m, 0, 2] = v1x * u1z + v2x * u2z + v3x * u3z
        out[m, 1, 0] = v1y * u1x + v2y * u2x + v3y * u3x
        out[m, 1, 1] = v1y * u1y + v2y * u2y + v3y * u3y
        out[m, 1, 2] = v1y * u1z + v2y * u2z + v3y * u3z
        out[m, 2, 0] = v1z * u1x + v2z * u2x + v3z * u3x
        out[m, 2, 1] = v1z * u1y + v2z * u2y + v3z * u3y
        out[m, 2, 2] = v1z * u1z + v2z * u2z + v3z * u3z


def nearest_rotations_reference(cov: torch.Tensor) -> torch.Tensor:
    """The twin of :func:`nearest_rotations`: torch's batched SVD."""
    U, _, Vh = torch.linalg.svd(cov)
    V = Vh.transpose(-1, -2)
    det = torch.det(V @ U.transpose(-1, -2))
    D = torch.ones(*det.shape, 3, dtype=cov.dtype, device=cov.device)
    D[..., 2] = torch.where(det < 0, -1.0, 1.0).to(cov.dtype)
    return (V * D[..., None, :]) @ U.transpose(-1, -2)


def nearest_rotations(cov: torch.Tensor) -> torch.Tensor:
    """``[..., 3, 3]`` rotations ``R`` maximising ``tr(R C)`` for each ``C = cov[...]`` (Kabsch:
    ``V diag(1, 1, det(V U^T)) U^T`` for ``C = U S V^T``), without a gradient: on the CPU the
    compiled kernel, elsewhere :func:`nearest_rotations_reference`.

    >>> c = torch.tensor([[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])  # C = R^T for R = Rz(90)
    >>> nearest_rotations(c).round().tolist()
    [[[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]]
    """
    if cov.ndim < 2 or tuple(cov.shape[-2:]) != (3, 3):
        raise ValueError(f"nearest_rotations: need [..., 3, 3] matrices, got {list(cov.shape)}")
    if cov.device.type != "cpu" or cov.dtype not in (torch.float32, torch.float64):
        return nearest_rotations_reference(cov)
    flat = cov.detach().reshape(-1, 3, 3).contiguous()
    out = torch.empty_like(flat)
    rotations_kernel(flat.numpy(), out.numpy())
    return out.reshape(cov.shape)
