"""Geometry over t: how the shape a method exports deforms between t = 0 and t = 1.

The chamfer distances score the exported geometry at the two ends only; these read every
``geometry/<k>.ply``, k = 0 .. K-1, as one sequence in which vertex (or point) i of every file
is the same point of the object. That holds when:

- every file is a triangle mesh with the same faces (the same vertex count and the same
  ``[F, 3]`` index array): a mesh deformed over t with fixed connectivity (SemMorph3D's
  morphed mesh, a NeuroMorph sequence through ``mesh-sequence``). All four metrics apply;
- or every file is a point cloud (no faces) with the same number of points, written in the
  same order (Gaussian centres carried along a flow): ``tear_rate`` only.

Anything else (a file missing, counts that differ, meshes whose faces differ, a mesh at one t
and points at another) gives no value for the pair: there is no correspondence over t to
measure (docs/metrics.md, "Geometry over t"). With ``P_k`` ``[N, 3]`` the points at t_k and
``P_0`` the rest shape (t = 0):

- ``arap_energy``: mean over k >= 1 of ``E_k = sum_i min_{R_i} sum_{j in N(i)} |(p_i - p_j)_k -
  R_i (p_i - p_j)_0|^2 / sum_i sum_{j in N(i)} |(p_i - p_j)_0|^2``: N(i) the mesh neighbours of
  vertex i (uniform weights), R_i the best rotation (Sorkine and Alexa 2007); 0 for a rigid motion,
  ``(s - 1)^2`` for a uniform scaling by s;
- ``edge_stretch_p95``: the 95th percentile (NumPy's linear interpolation) over every edge and
  every k >= 1 of ``max(l_k / l_0, l_0 / l_k)``, edges of length 0 at t = 0 left out;
- ``flip_rate``: the share of the faces (of non-zero area at t = 0) whose normal at some k >= 1
  points against ``R_f n_0``, their t = 0 normal turned by the best rotation of their three
  vertices' neighbourhoods together (``R_f`` from the sum of the three vertices' ARAP covariances):
  a fold of the surface, where a rigid turn of a part (a leg, a yawed target) is no flip;
- ``tear_rate``: the share of the pairs (i, j) with j among the 8 nearest other points of i at
  t = 0 (unordered, each counted once, distance > 0) whose distance at some k >= 1 is more than
  twice its distance at t = 0.

Each has a slow, readable twin (``*_reference``) that a test compares with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from texmorph.errors import TexmorphError
from texmorph.metric import PairData

__all__ = [
    "deformation",
    "Sequence",
    "load_sequence",
    "edges_of",
    "arap_energies",
    "edge_stretch",
    "flips",
    "tear_rate",
    "arap_energies_reference",
    "edge_stretch_reference",
    "flips_reference",
    "tear_rate_reference",
    "NEIGHBOURS",
    "TEAR_FACTOR",
    "STRETCH_PERCENTILE",
]

#: Nearest neighbours of each point whose distances tear_rate follows.
NEIGHBOURS = 8
#: A neighbour pair is torn when its distance grows beyond this factor of its distance at t = 0.
TEAR_FACTOR = 2.0
#: edge_stretch_p95's percentile.
STRETCH_PERCENTILE = 95.0


@dataclass(frozen=True)
class Sequence:
    """The exported geometry over t with one vertex order: ``points`` ``[K, N, 3]`` float64; ``faces``
    ``[F, 3]`` int64, the same at every t, or None for point clouds."""

    points: np.ndarray
    faces: np.ndarray | None


def _read(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Vertices ``[N, 3]`` and faces ``[F, 3]`` (None: a point cloud) of a submitted PLY, in file order."""
    import trimesh

    try:
        m = trimesh.load(str(path), process=False)
    except Exception as e:  # a broken file fails this pair's geometry metrics with its name
        raise TexmorphError(f"{path}: cannot read the geometry ({type(e).__name__}: {e})") from e
    v = np.asarray(getattr(m, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise TexmorphError(f"{path}: vertices must be [N, 3], got {list(v.shape)}")
    if not np.isfinite(v).all():
        raise TexmorphError(f"{path}: the geometry has NaN or infinite coordinates")
    faces = getattr(m, "faces", None)
    return v, (np.asarray(faces, dtype=np.int64) if faces is not None and len(faces) else None)


def load_sequence(pair: PairData) -> Sequence | None:
    """The pair's geometry at every t as one :class:`Sequence`, or None when it is not one (module
    docstring): some ``geometry/<k>.ply`` missing, vertex counts that differ, faces that differ."""
    K = len(pair.times)
    if K < 2 or any(k not in pair.geometry for k in range(K)):
        return None
    points, faces = [], None
    for k in range(K):
        v, f = _read(pair.geometry[k])
        if k == 0:
            faces = f
        elif (
            len(v) != len(points[0])
            or (f is None) != (faces is None)
            or (f is not None and (f.shape != faces.shape or not np.array_equal(f, faces)))
        ):
            return None
        points.append(v)
    if len(points[0]) < 2:
        return None
    return Sequence(np.stack(points), faces)


def deformation(pair: PairData) -> dict[str, float]:
    """``arap_energy``, ``edge_stretch_p95``, ``flip_rate`` (mesh sequences) and ``tear_rate`` (mesh or
    point sequences) of the pair's exported geometry over t (module docstring); {} when it is not one
    sequence."""
    seq = load_sequence(pair)
    if seq is None:
        return {}
    out: dict[str, float] = {}
    tear = tear_rate(seq.points)
    if tear is not None:
        out["tear_rate"] = tear
    if seq.faces is not None:
        edges = edges_of(seq.faces)
        energies, flip = _mesh_over_t(seq.points, seq.faces, edges)
        if energies is not None:
            out["arap_energy"] = float(np.mean(energies))
        stretch = edge_stretch(seq.points, edges)
        if stretch is not None:
            out["edge_stretch_p95"] = stretch
        if flip is not None:
            out["flip_rate"] = flip
    return out


# ---------------------------------------------------------------------------- fast paths


def edges_of(faces: np.ndarray) -> np.ndarray:
    """The undirected edges ``[E, 2]`` (i < j, each once, sorted) of triangles ``[F, 3]``; self-loops of
    degenerate faces left out."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def _covariances(rest: np.ndarray, moved: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``S [N, 3, 3]``, ``S_i = sum_{j in N(i)} e_ij e'_ij^T`` with e the edge at rest, e' moved (an edge
    adds the same outer product to both its ends)."""
    i, j = edges[:, 0], edges[:, 1]
    outer = np.einsum("ea,eb->eab", rest[i] - rest[j], moved[i] - moved[j]).reshape(-1, 9)
    n = len(rest)
    ends = np.concatenate([i, j])
    s = np.stack(
        [np.bincount(ends, weights=np.concatenate([outer[:, c], outer[:, c]]), minlength=n) for c in range(9)], axis=1
    )
    return s.reshape(n, 3, 3)


def _rotations(s: np.ndarray) -> np.ndarray:
    """The rotations ``R [..., 3, 3]`` (det +1) maximising ``tr(R S)`` for covariances ``S [..., 3, 3]``:
    ``R = V U^T`` of ``S = U Sigma V^T``, the column of V of the smallest singular value negated where that
    would be a reflection."""
    u, _, vt = np.linalg.svd(s)
    v = np.swapaxes(vt, -1, -2)
    r = v @ np.swapaxes(u, -1, -2)
    bad = np.linalg.det(r) < 0
    if bad.any():
        v = v.copy()
        v[bad, :, -1] *= -1
        r = v @ np.swapaxes(u, -1, -2)
    return r


def _mesh_over_t(
    points: np.ndarray, faces: np.ndarray | None, edges: np.ndarray
) -> tuple[np.ndarray | None, float | None]:
    """``(E_k [K - 1] or None, flip_rate or None)`` in one pass over the steps (the covariances of a step
    serve both); ``faces`` None: the energies only."""
    rest = points[0]
    i, j = edges[:, 0], edges[:, 1]
    e0 = rest[i] - rest[j]
    denom = 2.0 * float((e0 * e0).sum())
    f = None if faces is None else np.asarray(faces, dtype=np.int64)
    live = flipped = n0 = None
    if f is not None:
        n0 = np.cross(rest[f[:, 1]] - rest[f[:, 0]], rest[f[:, 2]] - rest[f[:, 0]])
        live = np.linalg.norm(n0, axis=1) > 0
        flipped = np.zeros(len(f), dtype=bool)
    energies = []
    for moved in points[1:]:
        s = _covariances(rest, moved, edges)
        if denom > 0:
            r = _rotations(s)
            e1 = moved[i] - moved[j]
            res_i = e1 - np.einsum("eab,eb->ea", r[i], e0)
            res_j = e1 - np.einsum("eab,eb->ea", r[j], e0)
            energies.append(float((res_i * res_i).sum() + (res_j * res_j).sum()) / denom)
        if f is not None and live.any():
            rf = _rotations(s[f[:, 0]] + s[f[:, 1]] + s[f[:, 2]])
            nk = np.cross(moved[f[:, 1]] - moved[f[:, 0]], moved[f[:, 2]] - moved[f[:, 0]])
            flipped |= np.einsum("fa,fab,fb->f", nk, rf, n0) < 0
    flip = float(np.mean(flipped[live])) if f is not None and live.any() else None
    return (np.asarray(energies) if denom > 0 else None), flip


def arap_energies(points: np.ndarray, edges: np.ndarray) -> np.ndarray | None:
    """``E_k`` ``[K - 1]`` for k = 1 .. K-1 (module docstring) of ``points [K, N, 3]`` over mesh ``edges
    [E, 2]``; None when the rest edges all have length 0."""
    return _mesh_over_t(points, None, edges)[0]


def _stretch_values(l0: np.ndarray, lk: np.ndarray) -> np.ndarray:
    """``max(lk / l0, l0 / lk)``; an edge collapsed to length 0 counts as a stretch of 1e12."""
    with np.errstate(divide="ignore"):
        return np.minimum(np.maximum(lk / l0, np.where(lk > 0, l0 / np.where(lk > 0, lk, 1.0), np.inf)), 1e12)


def edge_stretch(points: np.ndarray, edges: np.ndarray) -> float | None:
    """``edge_stretch_p95`` of ``points [K, N, 3]`` over ``edges [E, 2]``; None without an edge of
    non-zero length at t = 0."""
    d = points[:, edges[:, 0]] - points[:, edges[:, 1]]
    lengths = np.linalg.norm(d, axis=-1)  # [K, E]
    keep = lengths[0] > 0
    if not keep.any():
        return None
    values = _stretch_values(lengths[0, keep][None], lengths[1:, keep])
    return float(np.percentile(values.ravel(), STRETCH_PERCENTILE))


def flips(points: np.ndarray, faces: np.ndarray, edges: np.ndarray) -> float | None:
    """``flip_rate`` of ``points [K, N, 3]`` with ``faces [F, 3]`` (``edges`` their edges); None without
    a face of non-zero area at t = 0."""
    return _mesh_over_t(points, faces, edges)[1]


def _neighbour_pairs(rest: np.ndarray, k: int) -> np.ndarray:
    """The unordered pairs ``[P, 2]`` (i < j, each once) with j among the ``k`` nearest other points of i
    (fewer when there are fewer points; ties broken by the k-d tree)."""
    from scipy.spatial import cKDTree

    n = len(rest)
    k = min(k, n - 1)
    _, idx = cKDTree(rest).query(rest, k=k + 1)
    idx = np.asarray(idx, dtype=np.int64).reshape(n, k + 1)
    others = idx != np.arange(n)[:, None]
    no_self = others.all(axis=1)  # more than k copies of the point: drop the farthest instead of itself
    others[no_self, -1] = False
    nb = idx[others].reshape(n, k)
    pairs = np.sort(np.stack([np.repeat(np.arange(n), k), nb.ravel()], 1), axis=1)
    return np.unique(pairs, axis=0)


def tear_rate(points: np.ndarray, k: int = NEIGHBOURS) -> float | None:
    """``tear_rate`` of ``points [K, N, 3]`` (module docstring); None without a neighbour pair of
    non-zero distance at t = 0."""
    pairs = _neighbour_pairs(points[0], k)
    d = np.linalg.norm(points[:, pairs[:, 0]] - points[:, pairs[:, 1]], axis=-1)  # [K, P]
    keep = d[0] > 0
    if not keep.any():
        return None
    torn = (d[1:, keep] > TEAR_FACTOR * d[0, keep][None]).any(axis=0)
    return float(np.mean(torn))


# ---------------------------------------------------------------------------- slow twins


def _neighbours_reference(faces: np.ndarray, n: int) -> list[set[int]]:
    nb: list[set[int]] = [set() for _ in range(n)]
    for a, b, c in np.asarray(faces).tolist():
        for x, y in ((a, b), (b, c), (c, a)):
            if x != y:
                nb[x].add(y)
                nb[y].add(x)
    return nb


def _best_rotation_reference(s: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(s)
    r = vt.T @ u.T
    if np.linalg.det(r) < 0:
        v = vt.T.copy()
        v[:, -1] *= -1
        r = v @ u.T
    return r


def _covariance_reference(rest: np.ndarray, moved: np.ndarray, nb: list[set[int]], i: int) -> np.ndarray:
    s = np.zeros((3, 3))
    for j in nb[i]:
        s += np.outer(rest[i] - rest[j], moved[i] - moved[j])
    return s


def arap_energies_reference(points: np.ndarray, faces: np.ndarray) -> np.ndarray | None:
    """The slow twin of :func:`arap_energies`: a loop over the vertices and their neighbours."""
    rest = points[0]
    nb = _neighbours_reference(faces, len(rest))
    denom = sum(float(np.sum((rest[i] - rest[j]) ** 2)) for i in range(len(rest)) for j in nb[i])
    if not denom > 0:
        return None
    out = []
    for moved in points[1:]:
        total = 0.0
        for i in range(len(rest)):
            r = _best_rotation_reference(_covariance_reference(rest, moved, nb, i))
            for j in nb[i]:
                res = (moved[i] - moved[j]) - r @ (rest[i] - rest[j])
                total += float(res @ res)
        out.append(total / denom)
    return np.asarray(out)


def edge_stretch_reference(points: np.ndarray, faces: np.ndarray) -> float | None:
    """The slow twin of :func:`edge_stretch`: edges collected from the faces one by one."""
    edges = sorted(
        {tuple(sorted((x, y))) for a, b, c in np.asarray(faces).tolist() for x, y in ((a, b), (b, c), (c, a)) if x != y}
    )
    values = []
    for a, b in edges:
        l0 = float(np.linalg.norm(points[0][a] - points[0][b]))
        if l0 == 0:
            continue
        for moved in points[1:]:
            lk = float(np.linalg.norm(moved[a] - moved[b]))
            values.append(min(1e12, lk / l0 if lk >= l0 else (l0 / lk if lk > 0 else np.inf)))
    return float(np.percentile(values, STRETCH_PERCENTILE)) if values else None


def flips_reference(points: np.ndarray, faces: np.ndarray) -> float | None:
    """The slow twin of :func:`flips`: a loop over the faces and steps."""
    rest = points[0]
    nb = _neighbours_reference(faces, len(rest))
    live = flipped = 0
    for a, b, c in np.asarray(faces).tolist():
        n0 = np.cross(rest[b] - rest[a], rest[c] - rest[a])
        if not np.linalg.norm(n0) > 0:
            continue
        live += 1
        for moved in points[1:]:
            s = sum(_covariance_reference(rest, moved, nb, v) for v in (a, b, c))
            nk = np.cross(moved[b] - moved[a], moved[c] - moved[a])
            if float(nk @ (_best_rotation_reference(s) @ n0)) < 0:
                flipped += 1
                break
    return flipped / live if live else None


def tear_rate_reference(points: np.ndarray, k: int = NEIGHBOURS) -> float | None:
    """The slow twin of :func:`tear_rate`: the neighbours by sorting every distance, pairs one by one."""
    rest = points[0]
    n = len(rest)
    pairs = set()
    for i in range(n):
        dist = [(float(np.linalg.norm(rest[i] - rest[j])), j) for j in range(n) if j != i]
        for _, j in sorted(dist)[: min(k, n - 1)]:
            pairs.add((min(i, j), max(i, j)))
    counted = torn = 0
    for i, j in sorted(pairs):
        d0 = float(np.linalg.norm(rest[i] - rest[j]))
        if d0 == 0:
            continue
        counted += 1
        torn += any(float(np.linalg.norm(p[i] - p[j])) > TEAR_FACTOR * d0 for p in points[1:])
    return torn / counted if counted else None
