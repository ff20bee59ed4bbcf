"""Colours over time (paper Sec. 3.2, "Consistent Gaussian Updates", and Eq. 7).

Each Gaussian g carries a colour path ``c_g(t) = (1 - t) c_g(0) + t c_g(1) + t (1 - t) delta_g``:
its own canonical colour at t = 0, the target colour at t = 1 (carried through Pi), and a
time-dependent degree-0 SH term ``delta_g`` that is zero at both ends. Vertex colours are
the averages of the bound Gaussians' colours (``C(t) = M c(t)``, M from the binding);
``delta`` is optimised on ``lambda_smooth L_smooth(C(t)) + colour_fidelity |c(t) - linear|^2``
at random t, i.e. pulled towards the linearly interpolated target colours and smoothed
along the mesh, more strongly between geodesically close vertices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from texmorph_gaussians.model import SH_C0, Gaussians

from .losses import texture_smoothness

__all__ = [
    "canonical_colours",
    "ColourPath",
    "vertex_weights_filled",
    "smooth_vertices",
    "local_correlation",
    "DetailPath",
    "smoothstep",
    "axis_matched",
]


def canonical_colours(g: Gaussians) -> torch.Tensor:
    """``[N, 3]`` view-independent colour of each Gaussian: its degree-0 SH (``SH0 C0 + 0.5``)."""
    return (g.sh[:, 0].detach().float() * SH_C0 + 0.5).clamp(0, 1)


def vertex_weights_filled(
    weights: torch.Tensor, vertices: np.ndarray, means: np.ndarray, candidates: np.ndarray | None = None
) -> torch.Tensor:
    """``weights`` (sparse ``[V, N]``, row-normalised) with each empty row given weight 1 on
    the Gaussian nearest to that vertex (among ``candidates``, indices into ``means``, if
    given), so that every vertex has a colour."""
    from scipy.spatial import cKDTree

    w = weights.coalesce()
    has = torch.zeros(w.shape[0]).index_add_(0, w.indices()[0], w.values().float()) > 0
    empty = torch.nonzero(~has).squeeze(1)
    if len(empty) == 0:
        return w
    cand = np.arange(len(means)) if candidates is None or len(candidates) == 0 else np.asarray(candidates)
    _, nn = cKDTree(means[cand]).query(vertices[empty.numpy()], k=1)
    nn = cand[nn]
    idx = torch.cat([w.indices(), torch.stack([empty, torch.as_tensor(nn, dtype=torch.int64)])], 1)
    vals = torch.cat([w.values(), torch.ones(len(empty))])
    return torch.sparse_coo_tensor(idx, vals, w.shape, check_invariants=True).coalesce()


@dataclass(eq=False)
class ColourPath:
    """Per-Gaussian colours ``[N, 3]`` at any t."""

    c0: torch.Tensor  # [N, 3] colour at t = 0
    c1: torch.Tensor  # [N, 3] colour at t = 1
    delta: torch.Tensor  # [N, 3] time-dependent term (colour units), zero at both ends

    @classmethod
    def linear(cls, c0: torch.Tensor, c1: torch.Tensor) -> "ColourPath":
        return cls(c0.float(), c1.float(), torch.zeros_like(c0, dtype=torch.float32))

    def at(self, t: float) -> torch.Tensor:
        return ((1 - t) * self.c0 + t * self.c1 + t * (1 - t) * self.delta).clamp(0, 1)

    def optimise(
        self,
        weights: torch.Tensor,
        edges: np.ndarray,
        edge_geodesic: np.ndarray,
        lambda_smooth: float,
        fidelity: float,
        iterations: int,
        seed: int = 0,
        lr: float = 0.05,
        batch_times: int = 4,
    ) -> list[float]:
        """Fit ``delta`` (module docstring); returns the loss per step. No-op if
        ``lambda_smooth`` is 0 (the colours stay linear)."""
        if lambda_smooth <= 0 or iterations <= 0:
            return []
        gen = torch.Generator().manual_seed(seed)
        e = torch.as_tensor(edges, dtype=torch.int64)
        dg = torch.as_tensor(edge_geodesic, dtype=torch.float32)
        delta = torch.zeros_like(self.c0, requires_grad=True)
        opt = torch.optim.Adam([delta], lr=lr)
        out = []
        for _ in range(iterations):
            ts = torch.rand(batch_times, generator=gen)
            tt = ts[:, None, None]
            lin = (1 - tt) * self.c0 + tt * self.c1  # [T, N, 3]
            c = lin + tt * (1 - tt) * delta
            C = torch.sparse.mm(weights, c.permute(1, 0, 2).reshape(c.shape[1], -1))  # [V, T*3]
            C = C.reshape(C.shape[0], batch_times, 3).permute(1, 0, 2)
            loss = lambda_smooth * texture_smoothness(C, e, dg) + fidelity * ((c - lin) ** 2).sum(-1).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            out.append(float(loss.detach()))
        self.delta = delta.detach()
        return out


def smooth_vertices(values: torch.Tensor, edges: np.ndarray, rounds: int, lam: float = 0.5) -> torch.Tensor:
    """``values [V, C]`` after ``rounds`` of ``x <- (1 - lam) x + lam mean(neighbours)``."""
    e = torch.as_tensor(edges, dtype=torch.int64)
    i = torch.cat([e[:, 0], e[:, 1]])
    j = torch.cat([e[:, 1], e[:, 0]])
    deg = torch.zeros(values.shape[0]).index_add_(0, i, torch.ones(len(i))).clamp_min(1)[:, None]
    x = values.float()
    for _ in range(rounds):
        x = (1 - lam) * x + lam * torch.zeros_like(x).index_add_(0, i, x[j]) / deg
    return x


def local_correlation(pos: torch.Tensor, x: torch.Tensor, y: torch.Tensor, k: int = 16) -> torch.Tensor:
    """``[N]`` in [0, 1]: the correlation of ``x`` and ``y`` (``[N, C]``, all channels together)
    over each point's ``k`` nearest neighbours in ``pos [N, 3]``, negative values clamped to 0."""
    from scipy.spatial import cKDTree

    _, nn = cKDTree(pos.double().numpy()).query(pos.double().numpy(), k=min(k, len(pos)))
    nn = torch.as_tensor(nn, dtype=torch.int64).reshape(len(pos), -1)
    xs, ys = x[nn], y[nn]  # [N, k, C]
    xs = xs - xs.mean(1, keepdim=True)
    ys = ys - ys.mean(1, keepdim=True)
    num = (xs * ys).sum((1, 2))
    den = (xs.pow(2).sum((1, 2)) * ys.pow(2).sum((1, 2))).sqrt().clamp_min(1e-12)
    return (num / den).clamp(0, 1)


@dataclass(eq=False)
class DetailPath:
    """Colours of one object's Gaussians for ``appearance='detail'`` (SemMorph3D._setup_detail)."""

    lf0: torch.Tensor  # [N, 3] low-frequency colour at t = 0
    lf1: torch.Tensor  # [N, 3] ... at t = 1
    hf0: torch.Tensor  # [N, 3] detail at t = 0
    hf1: torch.Tensor  # [N, 3] ... at t = 1
    rho: torch.Tensor  # [N] how alike the two details are, in [0, 1]
    sh_rest_other: torch.Tensor  # [N, K - 1, 3] the partner's view-dependent SH (the other end's)

    def at(self, t: float) -> torch.Tensor:
        norm = torch.sqrt((1 - t) ** 2 + t**2 + 2 * t * (1 - t) * self.rho).clamp_min(1e-6)[:, None]
        return ((1 - t) * self.lf0 + t * self.lf1 + ((1 - t) * self.hf0 + t * self.hf1) / norm).clamp(0, 1)


def smoothstep(x: torch.Tensor) -> torch.Tensor:
    x = x.clamp(0, 1)
    return x * x * (3 - 2 * x)


def axis_matched(log_a: torch.Tensor, log_b: torch.Tensor) -> torch.Tensor:
    """B's log-scales assigned to A's axes by rank (A's flattest axis gets B's flattest scale)."""
    order = torch.argsort(log_a, dim=1)
    out = torch.empty_like(log_a)
    out.scatter_(1, order, torch.sort(log_b, dim=1).values)
    return out
