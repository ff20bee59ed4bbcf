"""Triangle-mesh helpers on plain arrays: normals, edges, components, decimation and closest
points (surface sampling and chamfer distances are the core's, :mod:`texmorph.surface`).

Meshes are ``(vertices [V, 3] float64, faces [F, 3] int64)`` pairs; nothing here keeps
state. trimesh and fast-simplification do the heavy lifting where they are good at it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import GaussianError

__all__ = [
    "Mesh",
    "face_normals",
    "vertex_normals",
    "unique_edges",
    "largest_component",
    "decimate",
    "closest_points",
    "closest_points_brute",
    "load_mesh",
    "clean",
]


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh: ``vertices [V, 3]`` float64, ``faces [F, 3]`` int64 (counter-clockwise
    seen from outside)."""

    vertices: np.ndarray  # [V, 3]
    faces: np.ndarray  # [F, 3]

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(self.vertices, dtype=np.float64)
        f = np.ascontiguousarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise GaussianError(f"Mesh: need vertices [V, 3] and faces [F, 3], got {list(v.shape)} and {list(f.shape)}")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise GaussianError(f"Mesh: face indices must lie in [0, {len(v)}), got [{f.min()}, {f.max()}]")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)

    @property
    def n_vertices(self) -> int:
        return int(len(self.vertices))

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))

    def trimesh(self):
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def is_watertight(self) -> bool:
        return bool(self.trimesh().is_watertight)

    def euler_number(self) -> int:
        return int(self.n_vertices - len(unique_edges(self.faces)) + self.n_faces)

    def save(self, path, vertex_colors: np.ndarray | None = None) -> None:
        """Write a PLY (binary), with per-vertex RGB in [0, 1] if given."""
        import trimesh

        m = trimesh.Trimesh(self.vertices, self.faces, process=False)
        if vertex_colors is not None:
            c = np.clip(np.asarray(vertex_colors, dtype=np.float64), 0, 1)
            m.visual = trimesh.visual.ColorVisuals(
                m, vertex_colors=np.concatenate([np.round(c * 255), np.full((len(c), 1), 255.0)], 1).astype(np.uint8)
            )
        from pathlib import Path

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        m.export(path)


def load_mesh(path) -> Mesh:
    """Read any mesh trimesh reads (OBJ, PLY, GLB; scenes are merged) into a :class:`Mesh`."""
    import trimesh

    m = trimesh.load(str(path), force="mesh", process=False)
    if not hasattr(m, "faces") or len(m.faces) == 0:
        raise GaussianError(f"{path}: no triangles found (got {type(m).__name__})")
    return Mesh(np.asarray(m.vertices), np.asarray(m.faces))


def face_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Unit face normals ``[F, 3]`` (zero for degenerate faces)."""
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


def vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals ``[V, 3]``."""
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # 2 x area x normal
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, f[:, k], n)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, norm, out=np.zeros_like(out), where=norm > 0)


def unique_edges(f: np.ndarray) -> np.ndarray:
    """Undirected edges ``[E, 2]`` (i < j), each once."""
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0)


def clean(mesh: Mesh) -> Mesh:
    """Drop faces that repeat a vertex, duplicate faces and unreferenced vertices (indices
    renumbered). Zero-area faces with three distinct vertices are kept: removing them would
    open a closed surface."""
    v, f = mesh.vertices, mesh.faces
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = f[ok]
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    f = f[np.sort(first)]
    used = np.unique(f)
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return Mesh(v[used], remap[f])


def largest_component(mesh: Mesh) -> Mesh:
    """The connected component (through shared vertices) with the most faces."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if mesh.n_faces == 0:
        raise GaussianError("largest_component: the mesh has no faces")
    e = unique_edges(mesh.faces)
    n = mesh.n_vertices
    adj = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, lab = connected_components(adj, directed=False)
    face_lab = lab[mesh.faces[:, 0]]
    keep = face_lab == np.bincount(face_lab).argmax()
    return clean(Mesh(mesh.vertices, mesh.faces[keep]))


def decimate(mesh: Mesh, n_vertices: int) -> Mesh:
    """Quadric edge-collapse decimation to about ``n_vertices`` vertices (a closed mesh has
    about twice as many faces), then :func:`largest_component`.

    fast-simplification is tried first (about 10x faster); when its result is no longer
    closed while the input was (it happens on marching-cubes meshes of noisy fields),
    pymeshlab's topology-preserving collapse is used instead.
    """
    import fast_simplification

    target_faces = int(2 * n_vertices)
    if mesh.n_faces <= target_faces:
        return largest_component(mesh)
    v, f = fast_simplification.simplify(mesh.vertices, mesh.faces.astype(np.int32), target_count=target_faces)
    out = largest_component(Mesh(v, f))
    if out.is_watertight() or not mesh.is_watertight():
        return out
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(mesh.vertices, mesh.faces.astype(np.int32)))
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=target_faces, preservetopology=True, preservenormal=True, planarquadric=True, qualitythr=0.3
    )
    m = ms.current_mesh()
    return largest_component(Mesh(m.vertex_matrix(), m.face_matrix()))


def _closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest points ``[..., 3]`` on triangles (a, b, c) to points p (Ericson, Real-Time
    Collision Detection 5.1.5), vectorised over any leading shape."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp = p - b
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    cp = p - c
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = va + vb + vc
    with np.errstate(divide="ignore", invalid="ignore"):
        v_ = np.where(denom != 0, vb / denom, 0.0)
        w_ = np.where(denom != 0, vc / denom, 0.0)
        out = a + ab * v_[..., None] + ac * w_[..., None]  # inside the face
        # edge regions
        t_ab = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        t_ac = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        t_bc = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
    m_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    out = np.where(m_bc[..., None], b + (c - b) * t_bc[..., None], out)
    m_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    out = np.where(m_ac[..., None], a + ac * t_ac[..., None], out)
    m_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    out = np.where(m_ab[..., None], a + ab * t_ab[..., None], out)
    # vertex regions
    out = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, out)
    return out


def closest_points(
    mesh: Mesh, points: np.ndarray, candidates: int = 24, chunk: int = 8192
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest point on ``mesh`` to each of ``points [N, 3]``: (points [N, 3], distances [N],
    face ids [N]).

    Each point is tested against the ``candidates`` faces with the nearest centroids plus
    the faces around its nearest vertex; exact for meshes whose faces are small against
    the distances involved (decimated meshes), and checked against
    :func:`closest_points_brute` in the tests.
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    v, f = mesh.vertices, mesh.faces
    cent = v[f].mean(1)
    k = min(candidates, len(f))
    tree = cKDTree(cent)
    vtree = cKDTree(v)
    # faces incident to each vertex, padded: the faces around the nearest vertex are always tested
    order = np.argsort(f.ravel(), kind="stable")
    vid = f.ravel()[order]
    counts = np.bincount(vid, minlength=len(v))
    width = int(counts.max()) if len(counts) else 1
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ring = np.full((len(v), width), -1, dtype=np.int64)
    rank = np.arange(len(vid)) - starts[vid]
    ring[vid, rank] = order // 3
    out_p = np.empty_like(pts)
    out_d = np.empty(len(pts))
    out_f = np.empty(len(pts), dtype=np.int64)
    for s in range(0, len(pts), chunk):
        p = pts[s : s + chunk]
        _, cand = tree.query(p, k=k)
        cand = cand.reshape(len(p), -1)
        _, nv = vtree.query(p, k=1)
        r = ring[nv]
        cand = np.concatenate([cand, np.where(r >= 0, r, cand[:, :1])], 1)
        tri = v[f[cand]]  # [n, c, 3, 3]
        q = _closest_on_triangles(p[:, None, :], tri[:, :, 0], tri[:, :, 1], tri[:, :, 2])
        d = np.linalg.norm(q - p[:, None, :], axis=-1)
        j = d.argmin(1)
        idx = np.arange(len(p))
        out_p[s : s + chunk] = q[idx, j]
        out_d[s : s + chunk] = d[idx, j]
        out_f[s : s + chunk] = cand[idx, j]
    return out_p, out_d, out_f


def closest_points_brute(mesh: Mesh, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The slow twin of :func:`closest_points`: every point against every face."""
    pts = np.asarray(points, dtype=np.float64)
    tri = mesh.vertices[mesh.faces]
    out_p, out_d, out_f = [], [], []
    for p in pts:
        q = _closest_on_triangles(p[None], tri[:, 0], tri[:, 1], tri[:, 2])
        d = np.linalg.norm(q - p, axis=1)
        j = int(d.argmin())
        out_p.append(q[j])
        out_d.append(d[j])
        out_f.append(j)
    return np.array(out_p), np.array(out_d), np.array(out_f)
