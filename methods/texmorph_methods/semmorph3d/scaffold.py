"""The per-object scaffold SemMorph3D deforms: a base mesh extracted from the fitted
Gaussians (or, for the no-mesh ablation, points sampled from the Gaussian centres), its
graph, the GCN adjacency and the geodesic matrix.

A scaffold depends only on the fit and on the scaffold fields of the config, so it is
cached beside the fits (``$TEXMORPH_HOME/semmorph3d/scaffolds``) and shared by every pair
that uses the object.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from texmorph.errors import TexmorphError
from texmorph.types import Camera
from texmorph_gaussians.geometry.extract import extract_mesh
from texmorph_gaussians.geometry.mesh import Mesh, vertex_normals
from texmorph_gaussians.model import Gaussians

from .graph import HybridGraph, bridged, bridging_edges, geodesics, hybrid_graph, mesh_graph
from .networks import normalized_adjacency

__all__ = ["Scaffold", "build_scaffold", "scaffold_key", "SCAFFOLD_VERSION", "farthest_points"]

#: Bumped when a change here changes a scaffold (part of the cache key).
SCAFFOLD_VERSION = "1"
_FIELDS = ("mesh_extractor", "mesh_resolution", "mesh_vertices", "anchor", "graph", "knn", "reject_shortcuts")


@dataclass(eq=False)
class Scaffold:
    """What the networks see of one object."""

    vertices: np.ndarray  # [V, 3] float64, normalised object frame
    faces: np.ndarray | None  # [F, 3] int64; None for a point scaffold
    normals: np.ndarray  # [V, 3] unit normals (outward)
    edges: np.ndarray  # [E, 2] undirected graph edges used by ARAP, L_smooth and the GCN
    geodesic: np.ndarray  # [V, V] float32, shortest paths on the (hybrid) graph, object units
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(len(self.vertices))

    @property
    def mesh(self) -> Mesh:
        if self.faces is None:
            raise TexmorphError("this scaffold is a point set (anchor='points'): it has no faces")
        return Mesh(self.vertices, self.faces)

    def adjacency(self) -> torch.Tensor:
        return normalized_adjacency(self.edges, self.n)

    def edge_geodesic(self) -> np.ndarray:
        """``[E]`` geodesic distance between the ends of each edge."""
        return self.geodesic[self.edges[:, 0], self.edges[:, 1]].astype(np.float32)

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        faces = self.faces if self.faces is not None else np.zeros((0, 3), np.int64)
        np.savez(
            tmp,
            vertices=self.vertices,
            faces=faces,
            normals=self.normals,
            edges=self.edges,
            geodesic=self.geodesic,
            stats=np.frombuffer(json.dumps(self.stats).encode(), dtype=np.uint8),
        )
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> "Scaffold":
        d = np.load(path)
        faces = d["faces"]
        return cls(
            d["vertices"],
            faces if len(faces) else None,
            d["normals"],
            d["edges"],
            d["geodesic"],
            json.loads(bytes(d["stats"]).decode()),
        )


def scaffold_key(fit_id: str, config: Any) -> str:
    """The cache key of a scaffold; ``anchor='vertex'`` deforms the same mesh as ``'mesh'`` and shares its scaffold."""
    doc = {"version": SCAFFOLD_VERSION, "fit": fit_id, **{k: getattr(config, k) for k in _FIELDS}}
    if doc["anchor"] == "vertex":
        doc["anchor"] = "mesh"
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:20]


def farthest_points(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """Indices of ``n`` farthest-point samples of ``points [N, 3]`` (deterministic for a seed)."""
    n = min(n, len(points))
    rng = np.random.default_rng(seed)
    idx = np.empty(n, dtype=np.int64)
    idx[0] = int(rng.integers(len(points)))
    d = np.linalg.norm(points - points[idx[0]], axis=1)
    for k in range(1, n):
        idx[k] = int(d.argmax())
        d = np.minimum(d, np.linalg.norm(points - points[idx[k]], axis=1))
    return idx


def _point_normals(p: np.ndarray, k: int = 12) -> np.ndarray:
    """PCA normals of ``p [V, 3]``, turned away from the centroid (the objects are star-like
    enough for this to orient most of them; a wrong sign only changes a GCN input)."""
    from scipy.spatial import cKDTree

    _, nn = cKDTree(p).query(p, k=min(k, len(p)))
    q = p[nn] - p[nn].mean(1, keepdims=True)
    cov = np.einsum("vki,vkj->vij", q, q)
    _, vecs = np.linalg.eigh(cov)
    n = vecs[:, :, 0]
    out = p - p.mean(0)
    return np.where(((n * out).sum(1) < 0)[:, None], -n, n)


def _knn_graph(p: np.ndarray, k: int) -> HybridGraph:
    from scipy.spatial import cKDTree

    _, nn = cKDTree(p).query(p, k=min(k + 1, len(p)))
    e = np.stack([np.repeat(np.arange(len(p)), nn.shape[1] - 1), nn[:, 1:].ravel()], 1)
    e = np.unique(np.sort(e, axis=1), axis=0)
    g = HybridGraph(len(p), e, np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1), 0, len(e), 0)
    extra = bridging_edges(p, g)
    if len(extra):  # join each smaller piece to the largest by its closest pair (floaters, thin gaps)
        e = np.concatenate([e, extra])
        g = HybridGraph(len(p), e, np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1), 0, len(e), 0)
    return g


def build_scaffold(
    g: Gaussians,
    cameras: Sequence[Camera],
    config: Any,
    cache_dir: Path | None = None,
    fit_id: str = "",
    progress: Callable[[str], None] = lambda msg: None,
) -> Scaffold:
    """The scaffold of one fitted object (cached under ``cache_dir`` by ``fit_id`` and the
    scaffold fields of ``config`` when both are given); ``progress(message)`` hears of each stage."""
    path = None
    if cache_dir is not None and fit_id:
        path = Path(cache_dir) / f"{scaffold_key(fit_id, config)}.npz"
        if path.is_file():
            sc = Scaffold.load(path)
            sc.stats["cached"] = True
            return sc
    stats: dict[str, Any] = {}
    t0 = time.perf_counter()
    if config.anchor in ("mesh", "vertex"):
        if config.mesh_extractor == "density-parts":
            from .parts import parts_mesh

            res = parts_mesh(g, cameras, config.mesh_vertices, config.mesh_resolution, progress=progress)
        else:
            res = extract_mesh(
                g, config.mesh_extractor, config.mesh_vertices, config.mesh_resolution, cameras, progress
            )
        mesh = res.mesh
        v, f = mesh.vertices, mesh.faces
        normals = vertex_normals(v, f)
        stats.update(
            mesh_seconds=round(res.seconds, 3),
            mesh_vertices=mesh.n_vertices,
            mesh_faces=mesh.n_faces,
            watertight=mesh.is_watertight(),
            euler=mesh.euler_number(),
            extractor=config.mesh_extractor,
            full_vertices=res.full.n_vertices,
        )
        t1 = time.perf_counter()
        if config.graph == "hybrid":
            graph = hybrid_graph(v, f, k=config.knn, reject_shortcuts=config.reject_shortcuts)
        elif config.graph == "mesh":
            graph = mesh_graph(v, f)
        else:
            raise TexmorphError(f"semmorph3d: graph must be 'hybrid' or 'mesh', got {config.graph!r}")
        if config.mesh_extractor == "density-parts":  # pieces the k-NN edges leave apart: joined by closest pairs
            from .parts import mesh_components

            graph, stats["bridges"] = bridged(v, graph)
            piece = mesh_components(mesh)
            stats["mesh_components"] = int(piece.max()) + 1
            stats["edges_between_pieces"] = int((piece[graph.edges[:, 0]] != piece[graph.edges[:, 1]]).sum())
        edges = mesh_graph(v, f).edges  # ARAP, L_smooth and the GCN use the mesh's own edges
    elif config.anchor == "points":
        mu = g.means.detach().double().numpy()
        op = g.opacities.detach().double().numpy()
        cand = np.nonzero(op > 0.2)[0] if (op > 0.2).sum() >= config.mesh_vertices else np.arange(len(mu))
        v = mu[cand[farthest_points(mu[cand], config.mesh_vertices)]]
        f = None
        normals = _point_normals(v)
        stats.update(mesh_seconds=round(time.perf_counter() - t0, 3), mesh_vertices=len(v))
        t1 = time.perf_counter()
        graph = _knn_graph(v, config.knn)
        edges = graph.edges
    else:
        raise TexmorphError(f"semmorph3d: anchor must be 'mesh', 'vertex' or 'points', got {config.anchor!r}")
    progress(f"geodesics between {len(v)} vertices")
    D = geodesics(graph)
    stats.update(
        geodesic_seconds=round(time.perf_counter() - t1, 3),
        graph_edges=int(len(graph.edges)),
        knn_added=graph.n_knn_added,
        knn_rejected=graph.n_knn_rejected,
    )
    sc = Scaffold(v, f, normals, edges, D, stats)
    if path is not None:
        sc.save(path)
    return sc
