"""The losses of SemMorph3D (paper Eqs. 5-9), each a plain function of tensors.

Where the paper writes a sum (a squared Frobenius norm), these take the mean over the
same terms, so that a weight does not depend on the mesh size; docs/semmorph3d.md lists
this with the other choices.
"""

from __future__ import annotations

import warnings
from typing import Any, Sequence

import torch

from texmorph.errors import TexmorphError

from .arap import arap_energy

__all__ = ["geodesic_distortion", "arap_path", "texture_smoothness", "alignment", "alignment_to", "SMOOTH_EPS"]

#: The constant of Eq. 7 ("a small constant 1e-5 to ensure numerical stability").
SMOOTH_EPS = 1e-5


def geodesic_distortion(
    pi: torch.Tensor,
    d_source: torch.Tensor,
    d_target: torch.Tensor,
    rows: torch.Tensor | None = None,
    symmetric: bool | None = None,
    topk: int = 0,
) -> torch.Tensor:
    """Eq. 5: ``mean((Pi D_T Pi^T - D_S)^2)`` over the ``rows x rows`` block (all rows if None).

    ``pi [n, m]``, ``d_source [n, n]``, ``d_target [m, m]``; ``rows [s]`` a subset of
    source vertices (the same subset of rows and columns: an unbiased estimate of the full
    mean at ``s^2 / n^2`` of its cost). ``symmetric``: whether ``d_target`` is symmetric (a
    geodesic matrix), which makes the backward one ``s x m x m`` product cheaper; None checks.
    ``topk``: with a symmetric ``d_target``, only the ``topk`` largest entries of each row of Pi
    enter the products (:class:`_TruncatedSandwich`; 0: every entry). A trained Pi of `mini`
    puts 99.97 % of a row's mass or more on average on its 64 largest of 2000 entries (the least
    row 99.5 %), and an entry's gradient through the softmax is proportional to it, so the rest
    changes the term by about that share.

    >>> pi = torch.softmax(20 * torch.eye(4), 1)
    >>> d = torch.tensor([[0.0, 1, 2, 1], [1, 0, 1, 2], [2, 1, 0, 1], [1, 2, 1, 0]])
    >>> full = geodesic_distortion(pi, d, d)
    >>> bool(torch.isclose(geodesic_distortion(pi, d, d, topk=2), full))
    True
    >>> float(geodesic_distortion(pi, d, d, topk=1))  # each row's argmax only: Pi the identity
    0.0
    """
    n, m = pi.shape
    if d_source.shape != (n, n) or d_target.shape != (m, m):
        raise TexmorphError(
            f"geodesic_distortion: Pi is {[n, m]}, so D_S must be {[n, n]} and D_T {[m, m]}; got "
            f"{list(d_source.shape)} and {list(d_target.shape)}"
        )
    if rows is not None:
        pi = pi[rows]
        d_source = d_source[rows][:, rows]
    if symmetric is None:
        symmetric = bool(torch.equal(d_target, d_target.T))
    if topk < 0:
        raise TexmorphError(f"geodesic_distortion: topk must be >= 0 (0: every entry of a row), got {topk}")
    if symmetric and not d_target.requires_grad and 0 < topk < m:
        g = _TruncatedSandwich.apply(pi, d_target, topk)
    elif symmetric and not d_target.requires_grad:
        g = _SymmetricSandwich.apply(pi, d_target)
    else:
        g = pi @ d_target @ pi.T
    return ((g - d_source) ** 2).mean()


class _SymmetricSandwich(torch.autograd.Function):
    """``P D P^T`` for a constant symmetric ``D`` (a geodesic matrix). Its gradient with respect to P
    is ``G P D^T + G^T P D = (G + G^T) Q`` with the forward's ``Q = P D``: autograd would form
    ``(G P) D`` anew, one more ``s x m x m`` product, the largest of the training step."""

    @staticmethod
    def forward(ctx: Any, p: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        q = p @ d
        ctx.save_for_backward(q)
        return q @ p.T

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        (q,) = ctx.saved_tensors
        return (grad + grad.T) @ q, None


class _TruncatedSandwich(torch.autograd.Function):
    """``P_k D P_k^T`` for a constant symmetric ``D [m, m]``, ``P_k`` the ``k`` largest entries of each
    row of ``P [s, m]`` (the rest zero), as a sparse CSR matrix: ``Q = P_k D`` (``s k m`` products
    instead of ``s m m``), ``P_k Q^T``, and the gradient ``(G + G^T) Q`` only at ``P_k``'s entries
    (``torch.sparse.sampled_addmm``); the other entries get none. The dense twin is
    :class:`_SymmetricSandwich` of ``P_k`` (a test compares values and gradients)."""

    @staticmethod
    def forward(ctx: Any, p: torch.Tensor, d: torch.Tensor, k: int) -> torch.Tensor:
        vals, idx = p.detach().topk(k, 1)
        idx, order = idx.sort(1)  # CSR: columns in order within a row
        pk = _csr_rows(idx, vals.gather(1, order), p.shape[1])
        q = torch.sparse.mm(pk, d)  # [s, m]
        ctx.save_for_backward(q, pk, idx)
        return torch.sparse.mm(pk, q.T.contiguous())  # P_k Q^T = P_k D P_k^T, D symmetric

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, None, None]:
        q, pk, idx = ctx.saved_tensors
        dk = torch.sparse.sampled_addmm(pk, grad + grad.T, q, beta=0.0)  # ((G + G^T) Q) at P_k's entries
        return torch.zeros_like(q).scatter_(1, idx, dk.values().reshape(idx.shape)), None, None


def _csr_rows(idx: torch.Tensor, vals: torch.Tensor, m: int) -> torch.Tensor:
    """The ``[s, m]`` CSR matrix with ``vals[i, j]`` at column ``idx[i, j]`` of row ``i`` (``[s, k]`` each,
    columns sorted within a row)."""
    s, k = idx.shape
    crow = torch.arange(0, s * k + 1, k, dtype=torch.int64, device=idx.device)
    with warnings.catch_warnings():  # "CSR support is in beta state"
        warnings.simplefilter("ignore", UserWarning)
        return torch.sparse_csr_tensor(crow, idx.reshape(-1), vals.reshape(-1).contiguous(), (s, m))


def arap_path(
    states: Sequence[torch.Tensor], times: Sequence[float], edges: torch.Tensor, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Eq. 6 as a path energy: ``sum_k E_arap(X(t_k), X(t_k+1)) / (t_k+1 - t_k)`` over the
    sampled times ``0 = t_0 < ... < t_T = 1``.

    Dividing each step by its length makes the sum a discretisation of
    ``integral |dX/dt|^2_arap dt``: the same value for any number of samples along a
    uniform path, so adding time samples later in training does not change the loss' scale.
    """
    if len(states) != len(times) or len(states) < 2:
        raise TexmorphError(f"arap_path: need as many states as times (at least 2), got {len(states)} and {len(times)}")
    x = torch.stack(list(states[:-1]))
    y = torch.stack(list(states[1:]))
    dt = torch.as_tensor([b - a for a, b in zip(times[:-1], times[1:])], dtype=x.dtype)
    if (dt <= 0).any():
        raise TexmorphError(f"arap_path: times must increase, got {list(times)}")
    return (arap_energy(x, y, edges, weights) / dt).sum()


def texture_smoothness(colours: torch.Tensor, edges: torch.Tensor, geodesic: torch.Tensor) -> torch.Tensor:
    """Eq. 7: ``mean over mesh edges (i, j) of |C_i - C_j|^2 / (D_g(i, j) + 1e-5)``.

    ``colours [..., V, 3]``, ``edges [E, 2]``, ``geodesic [E]`` (the geodesic distance of
    each edge's ends, in object units).
    """
    diff = colours[..., edges[:, 0], :] - colours[..., edges[:, 1], :]
    return ((diff**2).sum(-1) / (geodesic + SMOOTH_EPS)).mean()


def alignment(v_end: torch.Tensor, pi: torch.Tensor, v_target: torch.Tensor) -> torch.Tensor:
    """Eq. 8: ``mean_i |V_S(1)_i - (Pi V_T)_i|^2``."""
    return alignment_to(v_end, pi @ v_target)


def alignment_to(v_end: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. 8 for a ``target = Pi V_T`` already computed (training shares it with the flow's input)."""
    return ((v_end - target) ** 2).sum(-1).mean()
