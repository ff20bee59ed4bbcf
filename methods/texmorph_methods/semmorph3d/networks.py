"""The two networks of SemMorph3D (paper Sec. 3.2): a 5-layer GCN for per-vertex features
(correspondence, Eq. 2) and the same GCN with time as an input for the morphing flow
(Eq. 3).

The graph convolution is Kipf and Welling's ``H' = relu(A_hat H W)`` with
``A_hat = D^-1/2 (A + I) D^-1/2`` over the mesh edges, with a residual connection around
each layer (five plain GCN layers over-smooth a 2000-vertex mesh; the residual keeps each
vertex's own signal).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from texmorph.errors import TexmorphError

__all__ = ["normalized_adjacency", "GCN", "FeatureNet", "FlowNet", "soft_correspondence"]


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
        """``x [V, in_dim]``, ``adj`` sparse ``[V, V]`` -> ``[V, out_dim]``."""
        h = torch.relu(self.lift(x))
        for conv in self.convs:
            h = h + torch.relu(torch.sparse.mm(adj, conv(h)))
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


#: Logits more than this below a row's maximum are clamped there: exp(-60) = 9e-27 keeps every
#: entry of Pi, and every product of it in the losses' backward, a normal float32. Denormal
#: numbers make CPU arithmetic many times slower (softmax(100 cos) produces them in bulk, and
#: torch.set_flush_denormal reaches only threads created after it is called).
LOGIT_FLOOR = 60.0


def soft_correspondence(fa: torch.Tensor, fb: torch.Tensor, sigma: float) -> torch.Tensor:
    """``Pi [n, m] = softmax_j(sigma * <fa_i, fb_j>)`` for unit descriptors (Eq. 2); rows sum to 1.

    Entries below ``exp(-LOGIT_FLOOR)`` times the row's largest are raised to it (a change
    of less than 1e-23 per row, never a denormal)."""
    z = sigma * (fa @ fb.T)
    floor = z.detach().amax(dim=1, keepdim=True) - LOGIT_FLOOR
    return torch.softmax(torch.maximum(z, floor), dim=1)
