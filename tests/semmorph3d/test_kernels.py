"""The compiled kernels of SemMorph3D's training step (.kernels) against their twins: the graph
convolution's sparse product against torch.sparse.mm, ARAP's rotations against torch's SVD."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from texmorph_gaussians.geometry.mesh import unique_edges
from texmorph_methods.semmorph3d.kernels import nearest_rotations, nearest_rotations_reference, symmetric_product
from texmorph_methods.semmorph3d.networks import normalized_adjacency

from .helpers import icosphere


def test_compiled_graph_product_matches_torch_sparse_mm_and_its_gradient():
    """The GCN's compiled ``A_hat X`` (.kernels) against its twin, torch.sparse.mm with autograd."""
    m = icosphere(3, 0.6)
    order = np.random.default_rng(1).permutation(m.n_vertices)
    adj = normalized_adjacency(unique_edges(np.argsort(order)[m.faces]), m.n_vertices)
    gen = torch.Generator().manual_seed(3)
    for dtype, tol in ((torch.float32, 1e-6), (torch.float64, 1e-14)):
        a = adj.to(dtype)
        x = torch.randn(m.n_vertices, 37, generator=gen, dtype=dtype, requires_grad=True)
        g = torch.randn(m.n_vertices, 37, generator=gen, dtype=dtype)
        fast = symmetric_product(a, x)
        (grad_fast,) = torch.autograd.grad(fast, x, g)
        slow = torch.sparse.mm(a, x)
        (grad_slow,) = torch.autograd.grad(slow, x, g)
        assert fast.grad_fn is not None and fast.dtype == dtype
        assert float((fast - slow).detach().abs().max()) <= tol * float(slow.detach().abs().max())
        assert float((grad_fast - grad_slow).abs().max()) <= tol * float(grad_slow.abs().max())
    assert torch.equal(symmetric_product(adj, x.detach()[:, :0].float()), torch.zeros(m.n_vertices, 0))
    with pytest.raises(ValueError, match=r"adj \[V, V\] and x \[V, K\]"):
        symmetric_product(adj, torch.zeros(3, 2))


def _matrices(gen: torch.Generator) -> dict[str, torch.Tensor]:
    q, _ = torch.linalg.qr(torch.randn(400, 3, 3, generator=gen, dtype=torch.float64))
    planar = torch.randn(400, 3, 3, generator=gen, dtype=torch.float64)
    planar[:, :, 2] = 0  # rank 2, as the edges around a vertex of a flat region give
    return {
        "general": torch.randn(2000, 3, 3, generator=gen, dtype=torch.float64),
        "rank 2": planar,
        "reflection, distinct singular values": q @ torch.diag(torch.tensor([3.0, 2.0, -1.0], dtype=torch.float64)),
        "ill-conditioned": torch.randn(400, 3, 3, generator=gen, dtype=torch.float64)
        * torch.tensor([1.0, 1e-2, 1e-4], dtype=torch.float64)[None, :, None],
        "rank 1": torch.randn(100, 3, 1, generator=gen, dtype=torch.float64)
        @ torch.randn(100, 1, 3, generator=gen, dtype=torch.float64),
        "zero": torch.zeros(5, 3, 3, dtype=torch.float64),
    }


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_compiled_rotations_match_the_svd_twin(dtype):
    """Proper rotations, as good as the twin's for tr(R C) (the Kabsch objective) everywhere, and the
    twin's rotation itself wherever it is unique (distinct singular values, rank two or more)."""
    gen = torch.Generator().manual_seed(5)
    tol = 1e-5 if dtype == torch.float32 else 1e-10
    for name, c64 in _matrices(gen).items():
        c = c64.to(dtype)
        fast, slow = nearest_rotations(c), nearest_rotations_reference(c)
        assert fast.dtype == dtype and fast.shape == c.shape
        eye = torch.eye(3, dtype=torch.float64)
        assert float((fast.double() @ fast.double().mT - eye).abs().max()) < tol, name
        assert float((torch.det(fast.double()) - 1).abs().max()) < tol, name
        gain = ((fast.double() - slow.double()) * c64.mT).sum((1, 2))  # tr(R C) - tr(R_twin C)
        assert float(gain.min()) > -tol * max(1.0, float(c64.abs().max())), name
        if name not in ("rank 1", "zero"):
            assert float((fast - slow).abs().max()) < (1e-4 if dtype == torch.float32 else 1e-8), name
    assert torch.equal(nearest_rotations(torch.zeros(2, 3, 3)), torch.eye(3).expand(2, 3, 3))
    batch = torch.randn(2, 4, 3, 3, generator=gen)
    assert torch.equal(nearest_rotations(batch), nearest_rotations(batch.reshape(8, 3, 3)).reshape(2, 4, 3, 3))
    with pytest.raises(ValueError, match=r"\[\.\.\., 3, 3\]"):
        nearest_rotations(torch.zeros(4, 3))
