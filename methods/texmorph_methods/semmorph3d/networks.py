"""The two networks of SemMorph3D (paper Sec. 3.2): a 5-layer GCN for per-vertex features
(correspondence, Eq. 2) and the same GCN with time as an input for the morphing flow
(Eq. 3).

The graph convolution is Kipf and Welling's ``H' = relu(A_hat H W)`` with
``A_hat = D^-1/2 (A + I) D^-1/2`` over the mesh edges, with a residual connection around
each layer (five plain GCN layers over-smooth a 2000-vertex mesh; the residual keeps each
vertex's own signal).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from texmorph.errors import TexmorphError

from .kernels import symmetric_product

__all__ = [
    "normalized_adjacency",
    "GCN",
    "FeatureNet",
    "FlowNet",
    "soft_correspondence",
    "soft_correspondences",
    "row_softmax_products",
    "column_softmax_product",
]


def normalized_adjacency(edges: np.ndarray, n: int) -> torch.Tensor:
    """Sparse ``[n, n]`` ``D^-1/2 (A + I) D^-1/2`` from undirected edges ``[E, 2]``."""
    e = np.asarray(edges, dtype=np.int64)
    rows = np.concatenate([e[:, 0], e[:, 1], np.arange(n)])
    cols = np.concatenate([e[:, 1], e[:, 0], np.arange(n)])
    deg = np.bincount(rows, minlength=n).astype(np.float64)
    vals = 1.0 / np.sqrt(deg[rows] * deg[cols])
    return torch.sparse_coo_tensor(
        torch.as_tensor(np.stack([rows, cols])),
        torch.as_tensor(vals, dtype=torch.float32),
        (n, n),
        check_invariants=True,
    ).coalesce()


class GCN(nn.Module):
    """``layers`` residual graph convolutions between a linear lift and a linear read-out."""

    def __init__(self, in_dim: int, out_dim: int, hidden: int = 128, layers: int = 5):
        super().__init__()
        self.lift = nn.Linear(in_dim, hidden)
        self.convs = nn.ModuleList(nn.Linear(hidden, hidden) for _ in range(layers))
        self.out = nn.Linear(hidden, out_dim)

    def forward(self, x: torch.Tensor, adj: torch.Tensor) -> torch.Tensor:
        """``x [V, in_dim]`` or ``[V, B, in_dim]`` (a batch of B signals on the same graph, e.g. the
        flow at B times: one sparse product per layer for all of them), ``adj`` sparse ``[V, V]``
        and symmetric (:func:`normalized_adjacency`; the compiled product of :mod:`.kernels`
        relies on it) -> ``[V, out_dim]`` or ``[V, B, out_dim]``."""
        h = torch.relu(self.lift(x))
        for conv in self.convs:
            c = conv(h)
            h = h + torch.relu(symmetric_product(adj, c.reshape(c.shape[0], -1)).reshape(c.shape))
        return self.out(h)


class FeatureNet(nn.Module):
    """Per-vertex descriptors from (position, normal) and ``extra_inputs`` more channels (e.g.
    intrinsic descriptors), centred over the shape's vertices and L2-normalised (Eq. 2).
    Without the centring, ReLU features start nearly parallel (every cosine near 1), Pi starts
    almost uniform and stays soft for hundreds of steps."""

    def __init__(self, hidden: int = 128, layers: int = 5, dim: int = 128, extra_inputs: int = 0):
        super().__init__()
        self.extra_inputs = int(extra_inputs)
        self.gcn = GCN(6 + self.extra_inputs, dim, hidden, layers)

    def forward(
        self, vertices: torch.Tensor, normals: torch.Tensor, adj: torch.Tensor, extra: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``vertices``, ``normals`` ``[V, 3]``, ``extra`` ``[V, extra_inputs]`` -> unit ``[V, dim]``."""
        got = 0 if extra is None else int(extra.shape[1])
        if got != self.extra_inputs:
            raise TexmorphError(f"FeatureNet: built for {self.extra_inputs} extra input channels, got {got}")
        x = torch.cat([vertices, normals] + ([] if extra is None else [extra]), 1)
        f = self.gcn(x, adj)
        f = f - f.mean(0, keepdim=True)
        return f / f.norm(dim=1, keepdim=True).clamp_min(1e-8)


class FlowNet(nn.Module):
    """The morphing flow Psi (Eq. 3): ``V(t) = V + t * Psi(V, Pi V_T - V, t)``, so ``V(0) = V``
    exactly for any parameters, and the path is continuous in t."""

    def __init__(self, hidden: int = 128, layers: int = 5):
        super().__init__()
        self.gcn = GCN(7, 3, hidden, layers)

    def forward(
        self, vertices: torch.Tensor, displacement: torch.Tensor, t: float | torch.Tensor, adj: torch.Tensor
    ) -> torch.Tensor:
        """Vertices at time ``t`` ``[V, 3]`` from rest ``vertices`` and ``displacement = Pi V_T - V``."""
        tt = torch.as_tensor(t, dtype=vertices.dtype)
        if tt.ndim != 0:
            raise TexmorphError(f"FlowNet: t must be a scalar, got shape {list(tt.shape)}")
        x = torch.cat([vertices, displacement, tt.expand(vertices.shape[0], 1)], 1)
        return vertices + tt * self.gcn(x, adj)

    def states(
        self, vertices: torch.Tensor, displacement: torch.Tensor, times: list[float], adj: torch.Tensor
    ) -> torch.Tensor:
        """The vertices at each of ``times`` at once, ``[T, V, 3]``: the same values as ``forward``
        at each t (one batched pass through the GCN instead of T)."""
        n, k = vertices.shape[0], len(times)
        tt = torch.as_tensor(times, dtype=vertices.dtype)
        x = torch.cat(
            [
                vertices[:, None].expand(n, k, 3),
                displacement[:, None].expand(n, k, 3),
                tt[None, :, None].expand(n, k, 1),
            ],
            2,
        )
        return (vertices[:, None] + tt[None, :, None] * self.gcn(x, adj)).transpose(0, 1)


#: Logits more than this below a row's maximum are clamped there: exp(-60) = 9e-27 keeps every
#: entry of Pi, and every product of it in the losses' backward, a normal float32. Denormal
#: numbers make CPU arithmetic many times slower (softmax(100 cos) produces them in bulk, and
#: torch.set_flush_denormal reaches only threads created after it is called).
LOGIT_FLOOR = 60.0

#: Exponents are clamped at ``-EXP_FLOOR`` before ``exp`` in training's column softmax: ``exp(-87)``
#: = 1.6e-38 is still a normal float32, so no entry underflows. torch's vectorised ``exp`` takes a
#: slow path for arguments that underflow (a trained Pi's columns: 90 % of a 2002 x 2002 matrix,
#: 60 ms against 6 at two threads); a clamped entry is 1.6e-38 instead of 0, which a column sum
#: of at least 1 cannot see and whose products are denormals, flushed to 0 in training.
EXP_FLOOR = 87.0


def soft_correspondence(fa: torch.Tensor, fb: torch.Tensor, sigma: float) -> torch.Tensor:
    """``Pi [n, m] = softmax_j(sigma * <fa_i, fb_j>)`` for unit descriptors (Eq. 2); rows sum to 1.

    Entries below ``exp(-LOGIT_FLOOR)`` times the row's largest are raised to it (a change
    of less than 1e-23 per row, never a denormal)."""
    z = sigma * (fa @ fb.T)
    floor = z.detach().amax(dim=1, keepdim=True) - LOGIT_FLOOR
    return torch.softmax(torch.maximum(z, floor), dim=1)


def soft_correspondences(fa: torch.Tensor, fb: torch.Tensor, sigma: float) -> tuple[torch.Tensor, torch.Tensor]:
    """``(soft_correspondence(fa, fb), soft_correspondence(fb, fa))`` from one similarity matrix:
    the reverse map ``[m, n]`` is the column softmax of the same ``sigma <fa_i, fb_j>`` (returned
    as a transposed view), so the ``n x m`` product is computed once."""
    z = (sigma * fa) @ fb.T  # sigma on the n x d factor, not on the n x m product
    zd = z.detach()
    row_floor = zd.amax(dim=1, keepdim=True) - LOGIT_FLOOR
    col_floor = zd.amax(dim=0, keepdim=True) - LOGIT_FLOOR
    pi = torch.softmax(torch.maximum(z, row_floor), dim=1)
    pi_rev = torch.softmax(torch.maximum(z, col_floor), dim=0).T
    return pi, pi_rev


def row_softmax_products(
    z: torch.Tensor, v: torch.Tensor, rows: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(softmax(z, 1) @ v, softmax(z, 1)[rows])`` for logits ``z [n, m]`` and a constant ``v
    [m, k]``, ``rows`` distinct row indices (None: none), without the ``LOGIT_FLOOR`` clamp (for
    training, where denormals are flushed). The same values and gradient as autograd's, whose
    softmax, product, gather and the sums of their gradients take about six passes over the
    ``n x m`` matrices in the backward; this one takes two (:class:`_RowSoftmaxProducts`)."""
    r = torch.zeros(0, dtype=torch.int64) if rows is None else rows
    return _RowSoftmaxProducts.apply(z, v, r)


def column_softmax_product(z: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``softmax(z, 0).T @ x`` ``[m, k]`` for logits ``z [n, m]`` and ``x [n, k]`` (both with a
    gradient): the reverse correspondence of the same similarities applied to ``x``, without the
    floor (as :func:`row_softmax_products`)."""
    return _ColumnSoftmaxProduct.apply(z, x)


class _RowSoftmaxProducts(torch.autograd.Function):
    """With ``P = softmax(z, 1)`` and ``out = P v``: ``dz = P * (g v^T - rowsum(g * out))`` (the
    softmax's backward through the product, in one ``addmm`` and one in-place product), plus the
    softmax's backward of the gathered rows added at those rows."""

    @staticmethod
    def forward(ctx: Any, z: torch.Tensor, v: torch.Tensor, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        p = torch.softmax(z, 1)
        out = p @ v
        p_rows = p[rows]
        ctx.save_for_backward(p, v, out, rows, p_rows)
        return out, p_rows

    @staticmethod
    def backward(ctx: Any, g_out: torch.Tensor | None, g_rows: torch.Tensor | None) -> tuple[Any, None, None]:
        p, v, out, rows, p_rows = ctx.saved_tensors
        if g_out is None:
            dz = torch.zeros_like(p)
        else:
            dz = (g_out @ v.T).sub_((g_out * out).sum(1, keepdim=True)).mul_(p)  # addmm's broadcast bias: 3x slower
        if g_rows is not None and rows.numel():
            dz.index_add_(0, rows, p_rows * (g_rows - (g_rows * p_rows).sum(1, keepdim=True)))
        return dz, None, None


class _ColumnSoftmaxProduct(torch.autograd.Function):
    """With ``Q = softmax(z, 0)`` and ``out = Q^T x``: ``dx = Q g`` and
    ``dz = Q * (x g^T - colsum(g * out))``."""

    @staticmethod
    def forward(ctx: Any, z: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        # softmax(z, 0): torch's takes 9.5 ms down the columns of a 2002 x 2002 matrix (2 threads), these passes
        # 5.3; the clamp keeps exp from underflowing, which is its slow path (60 ms once most entries underflow)
        q = (z - z.amax(0, keepdim=True)).clamp_min_(-EXP_FLOOR).exp_()
        q = q.div_(q.sum(0, keepdim=True))
        out = (x.T @ q).T  # Q^T x: as [n, m]^T @ [n, k] MKL took 8.9 ms at 2002 x 2002 x 3 (2 threads), this 1.2
        ctx.save_for_backward(q, x, out)
        return out

    @staticmethod
    def backward(ctx: Any, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        q, x, out = ctx.saved_tensors
        dz = (x @ g.T).sub_((g * out).sum(1)[None, :]).mul_(q)
        return dz, q @ g
