"""Geodesic distances on the hybrid graph of SemMorph3D (mesh edges plus k-NN shortcuts).

The paper (Sec. 3.3, "Geometric Consistency") runs Dijkstra on the union of the mesh
adjacency graph and a k-NN graph, with Euclidean edge lengths: the k-NN edges shorten the
zig-zag of mesh paths and bridge small cracks of an extracted mesh. A k-NN edge can also
jump across a gap between parts (two legs, a handle and its cup); :func:`hybrid_graph`
rejects an edge whose two ends are far apart along the mesh (more than
``shortcut_ratio`` times their Euclidean distance, found by a Dijkstra search limited to
that length) and counts how many it rejected. :func:`bridging_edges` joins the pieces a graph
leaves apart (a mesh of several components, floaters of a k-NN graph) by their closest pairs.

:func:`geodesics` is scipy's all-pairs Dijkstra; :func:`dijkstra_reference` is its slow,
readable twin for the tests.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from texmorph.errors import TexmorphError
from texmorph_gaussians.geometry.mesh import unique_edges

__all__ = ["HybridGraph", "hybrid_graph", "geodesics", "dijkstra_reference", "mesh_graph", "bridging_edges", "bridged"]


@dataclass(frozen=True, eq=False)
class HybridGraph:
    """Undirected weighted edges ``[E, 2]`` (i < j) with lengths ``[E]``, and what was added."""

    n: int
    edges: np.ndarray  # [E, 2] int64
    lengths: np.ndarray  # [E] float64
    n_mesh_edges: int
    n_knn_added: int  # k-NN edges kept (not already mesh edges)
    n_knn_rejected: int  # k-NN edges rejected as shortcuts between parts (or too long)

    def csr(self):
        from scipy.sparse import coo_matrix

        e, w = self.edges, self.lengths
        return coo_matrix(
            (np.concatenate([w, w]), (np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]]))),
            shape=(self.n, self.n),
        ).tocsr()


def mesh_graph(vertices: np.ndarray, faces: np.ndarray) -> HybridGraph:
    """The mesh adjacency graph alone (NeuroMorph's geodesics)."""
    e = unique_edges(np.asarray(faces))
    w = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    return HybridGraph(len(vertices), e, w, len(e), 0, 0)


def hybrid_graph(
    vertices: np.ndarray,
    faces: np.ndarray,
    k: int = 8,
    max_edge_factor: float = 2.0,
    shortcut_ratio: float = 2.0,
    reject_shortcuts: bool = True,
) -> HybridGraph:
    """Mesh edges plus the ``k`` nearest neighbours of every vertex.

    A k-NN edge is dropped when it is longer than ``max_edge_factor`` times the median mesh
    edge, or (``reject_shortcuts``) when the mesh path between its ends is longer than
    ``shortcut_ratio`` times the edge: such an edge crosses empty space between two parts.
    """
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, dtype=np.float64)
    mg = mesh_graph(v, faces)
    if k <= 0:
        return mg
    _, nn = cKDTree(v).query(v, k=min(k + 1, len(v)))
    cand = np.stack([np.repeat(np.arange(len(v)), nn.shape[1] - 1), nn[:, 1:].ravel()], 1)
    cand = np.unique(np.sort(cand, axis=1), axis=0)
    mesh_set = set(map(tuple, mg.edges.tolist()))
    is_mesh = np.array([tuple(c) in mesh_set for c in cand.tolist()], dtype=bool) if len(cand) else np.zeros(0, bool)
    cand = cand[~is_mesh]
    length = np.linalg.norm(v[cand[:, 0]] - v[cand[:, 1]], axis=1)
    max_len = max_edge_factor * float(np.median(mg.lengths))
    ok = length <= max_len
    if reject_shortcuts and ok.any():
        limit = shortcut_ratio * max_len
        sources = np.unique(cand[ok, 0])
        d = dijkstra(mg.csr(), directed=False, indices=sources, limit=limit)
        row = {int(s): r for r, s in enumerate(sources)}
        sel = np.nonzero(ok)[0]
        path = d[[row[int(i)] for i in cand[sel, 0]], cand[sel, 1]]
        ok[sel] = path <= shortcut_ratio * length[sel]
    n_rej = int((~ok).sum())
    edges = np.concatenate([mg.edges, cand[ok]])
    lengths = np.concatenate([mg.lengths, length[ok]])
    return HybridGraph(len(v), edges, lengths, len(mg.edges), int(ok.sum()), n_rej)


def bridging_edges(points: np.ndarray, graph: HybridGraph) -> np.ndarray:
    """Edges ``[B, 2]`` (i < j) that join every connected component of ``graph`` but the largest to the
    largest, each by the closest pair of ``points [n, 3]`` between the two (none for a connected graph)."""
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    ncomp, lab = connected_components(graph.csr(), directed=False)
    if ncomp <= 1:
        return np.zeros((0, 2), dtype=np.int64)
    main = np.bincount(lab).argmax()
    tree = cKDTree(points[lab == main])
    main_idx = np.nonzero(lab == main)[0]
    extra = []
    for c in range(ncomp):
        if c == main:
            continue
        members = np.nonzero(lab == c)[0]
        d, j = tree.query(points[members], k=1)
        a = int(np.argmin(d))
        extra.append((min(members[a], main_idx[j[a]]), max(members[a], main_idx[j[a]])))
    return np.array(extra, dtype=np.int64)


def bridged(points: np.ndarray, graph: HybridGraph) -> tuple[HybridGraph, int]:
    """``graph`` with its :func:`bridging_edges` added (Euclidean lengths), and how many were added."""
    extra = bridging_edges(points, graph)
    if not len(extra):
        return graph, 0
    e = np.concatenate([graph.edges, extra])
    w = np.concatenate([graph.lengths, np.linalg.norm(points[extra[:, 0]] - points[extra[:, 1]], axis=1)])
    return HybridGraph(graph.n, e, w, graph.n_mesh_edges, graph.n_knn_added, graph.n_knn_rejected), len(extra)


def geodesics(graph: HybridGraph, dtype=np.float32) -> np.ndarray:
    """All-pairs shortest path lengths ``[n, n]`` (scipy Dijkstra). Raises if the graph is
    disconnected (an infinite distance would poison every loss that uses it)."""
    from scipy.sparse.csgraph import dijkstra

    d = dijkstra(graph.csr(), directed=False)
    if not np.isfinite(d).all():
        raise TexmorphError(
            f"geodesics: the graph of {graph.n} vertices is disconnected "
            f"({int((~np.isfinite(d[0])).sum())} vertices unreachable from vertex 0)"
        )
    return d.astype(dtype)


def dijkstra_reference(graph: HybridGraph, source: int) -> np.ndarray:
    """Single-source shortest paths with a binary heap: the slow twin of :func:`geodesics`."""
    adj: list[list[tuple[int, float]]] = [[] for _ in range(graph.n)]
    for (i, j), w in zip(graph.edges.tolist(), graph.lengths.tolist()):
        adj[i].append((j, w))
        adj[j].append((i, w))
    dist = np.full(graph.n, np.inf)
    dist[source] = 0.0
    heap = [(0.0, source)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        for nb, cost in adj[u]:
            nd = d + cost
            if nd < dist[nb]:
                dist[nb] = nd
                heapq.heappush(heap, (nd, nb))
    return dist
