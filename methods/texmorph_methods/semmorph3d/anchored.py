"""One object's Gaussians bound to its scaffold (Eq. 1): to its faces, or each to its nearest vertex or
scaffold point with its offset; the morph moves them with the scaffold's vertices."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from texmorph_gaussians.model import Gaussians

from .appearance import vertex_weights_filled
from .binding import Binding, bind, face_frames, quat_multiply, rotmat_to_quat
from .scaffold import Scaffold

__all__ = ["Anchored"]


@dataclass(eq=False)
class Anchored:
    """One object's Gaussians bound to its scaffold."""

    g: Gaussians
    scaffold: Scaffold
    binding: Binding | None  # mesh anchor
    node: torch.Tensor | None  # [N] nearest scaffold point (point and vertex anchors)
    node_offset: torch.Tensor | None  # [N, 3]
    weights: torch.Tensor  # sparse [V, N]: Gaussians -> vertex colours

    @classmethod
    def of(
        cls,
        g: Gaussians,
        sc: Scaffold,
        binding: Binding | None = None,
        nearest_vertex: bool = False,
        mode: str = "projection",
    ) -> "Anchored":
        """Bind ``g`` to ``sc`` (or take ``binding``, e.g. a refined one, which reproduces ``g``):
        to its faces (Eq. 1; ``mode`` that of :func:`~.binding.bind`), or, for a point scaffold or
        with ``nearest_vertex``, each Gaussian to its nearest vertex with its offset from it.
        Vertex colours average the bound Gaussians weighted by opacity: a faint Gaussian inside
        the object (its colour is whatever the fit left there) must not set the colour of the
        surface around it."""
        mu = g.means.detach().double().numpy()
        op = g.opacities.detach().float()
        if sc.faces is not None and not nearest_vertex:
            b = bind(sc.mesh, mu, mode) if binding is None else binding
            w = vertex_weights_filled(b.vertex_weights(sc.n, op), sc.vertices, mu, np.nonzero(op.numpy() > 0.5)[0])
            return cls(g, sc, b, None, None, w)
        from scipy.spatial import cKDTree

        _, nn = cKDTree(sc.vertices).query(mu, k=1)
        node = torch.as_tensor(nn, dtype=torch.int64)
        off = torch.as_tensor(mu - sc.vertices[nn], dtype=torch.float32)
        tot = torch.zeros(sc.n).index_add_(0, node, op)
        w = torch.sparse_coo_tensor(
            torch.stack([node, torch.arange(len(nn))]),
            op / tot[node].clamp_min(1e-12),
            (sc.n, len(nn)),
            check_invariants=True,
        )
        return cls(
            g,
            sc,
            None,
            node,
            off,
            vertex_weights_filled(w.coalesce(), sc.vertices, mu, np.nonzero(op.numpy() > 0.5)[0]),
        )

    def means(self, vertices: torch.Tensor) -> torch.Tensor:
        if self.binding is not None:
            return self.binding.positions(vertices)
        return vertices[self.node] + self.node_offset

    def rotations(self, vertices: torch.Tensor, rest: torch.Tensor) -> torch.Tensor:
        """Quaternions with each Gaussian's rotation carried by its face's rotation from ``rest``."""
        if self.binding is None:
            return self.g.quats
        fr = face_frames(vertices, self.binding.faces)[self.binding.face]
        f0 = face_frames(rest, self.binding.faces)[self.binding.face]
        q = rotmat_to_quat(fr @ f0.transpose(-1, -2))
        return quat_multiply(q, self.g.quats / self.g.quats.norm(dim=1, keepdim=True))

    def vertex_colours(self, colours: torch.Tensor) -> torch.Tensor:
        return torch.sparse.mm(self.weights, colours)

    @property
    def mean_edge(self) -> float:
        e = self.scaffold.edges
        v = self.scaffold.vertices
        return float(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1).mean())

    def near_surface(self, opacity_min: float = 0.5, offset_edges: float = 2.0) -> np.ndarray:
        """Indices of the opaque Gaussians near the surface: opacity above ``opacity_min`` and (mesh
        anchor) within ``offset_edges`` mean edge lengths of their face (all of them if none is)."""
        keep = self.g.opacities.detach() > opacity_min
        if self.binding is not None:
            keep &= self.binding.offset.abs() <= offset_edges * self.mean_edge
        idx = torch.nonzero(keep).squeeze(1).numpy()
        return idx if len(idx) else np.arange(self.g.n)
