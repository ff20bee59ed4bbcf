"""Mesh building blocks: revolved profiles, capsules, ellipsoids, part merging, normalisation.

Every part is a surface of revolution around its own axis, with texture coordinates
``u`` = angle / 2pi and ``v`` = normalised profile arclength (OBJ convention, ``v``
up), so each part owns a rectangular UV chart that a texture atlas can hold.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..textures import Atlas, to_uint8

__all__ = [
    "Part",
    "TexturedShape",
    "Solid",
    "chaikin",
    "resample",
    "revolve",
    "capsule",
    "ellipsoid",
    "tube",
    "box",
    "cylinder",
    "assemble",
    "normalise",
    "surface_points",
]


@dataclass
class Part:
    """One UV-charted part: vertices ``[V, 3]``, faces ``[F, 3]``, chart uv ``[V, 2]`` in [0, 1]."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray
    label: str
    face_labels: np.ndarray | None = None  # [F] label names' indices into `sub_labels`, if mixed
    sub_labels: tuple[str, ...] = ()

    def transformed(self, R: np.ndarray, t: np.ndarray) -> "Part":
        return Part(self.vertices @ R.T + t, self.faces, self.uv, self.label, self.face_labels, self.sub_labels)


@dataclass
class TexturedShape:
    """A generated object: a textured trimesh mesh and per-face part labels."""

    mesh: "object"  # trimesh.Trimesh with TextureVisuals (uv + PIL image)
    labels: tuple[str, ...]  # part names
    face_labels: np.ndarray  # [F] int index into `labels`
    category: str
    seed: int
    generator: str  # "module:function"
    generator_version: str
    meta: dict = field(default_factory=dict)

    def parts_json(self) -> dict:
        return {"labels": list(self.labels), "face_labels": [int(i) for i in self.face_labels]}


def chaikin(points: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Corner-cutting subdivision of an open polyline ``[N, 2]``; keeps both end points."""
    p = np.asarray(points, dtype=np.float64)
    for _ in range(iterations):
        q = 0.75 * p[:-1] + 0.25 * p[1:]
        r = 0.25 * p[:-1] + 0.75 * p[1:]
        mid = np.empty((2 * len(q), 2))
        mid[0::2], mid[1::2] = q, r
        p = np.vstack([p[:1], mid, p[-1:]])
    return p


def resample(points: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points evenly spaced by arclength along a polyline; returns (points, s in [0, 1])."""
    p = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    s /= s[-1]
    t = np.linspace(0.0, 1.0, n)
    out = np.stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])], axis=-1)
    return out, t


def revolve(
    profile: np.ndarray,
    segments: int,
    s: np.ndarray | None = None,
    radial: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Revolve a profile ``[M, 2]`` of ``(r, z)`` around +Z.

    The profile must run so that the solid lies to its left in the (r, z) half-plane
    (e.g. bottom pole -> outside -> top pole), which makes every face normal point
    outward. Points with ``r == 0`` are poles: their degenerate triangles are dropped.
    ``radial(phi [N+1, 1], s [1, M]) -> [N+1, M]`` optionally scales the radius (lobes).
    Returns vertices ``[(N+1) M, 3]``, faces ``[F, 3]``, uv ``[(N+1) M, 2]`` and each
    face's profile segment ``[F]`` (for labelling); the seam column is duplicated so that
    ``u`` runs from 0 to 1.
    """
    prof = np.asarray(profile, dtype=np.float64)
    m = len(prof)
    if s is None:
        seg = np.linalg.norm(np.diff(prof, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)]) / max(seg.sum(), 1e-12)
    n = int(segments)
    phi = np.linspace(0.0, 2 * np.pi, n + 1)[:, None]  # [N+1, 1]
    r = np.broadcast_to(prof[None, :, 0], (n + 1, m)).copy()
    if radial is not None:
        r = r * radial(phi, np.asarray(s)[None, :])
    z = np.broadcast_to(prof[None, :, 1], (n + 1, m))
    verts = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1).reshape(-1, 3)
    verts[:, :2][np.abs(verts[:, :2]) < 1e-15] = 0.0
    uu = np.broadcast_to(np.linspace(0.0, 1.0, n + 1)[:, None], (n + 1, m))
    vv = np.broadcast_to(np.asarray(s)[None, :], (n + 1, m))
    uv = np.stack([uu, vv], axis=-1).reshape(-1, 2)

    faces, ring = _grid_faces(n, m, prof[:, 0] <= 0.0)
    return verts, faces, uv, ring


def _grid_faces(n: int, m: int, pole: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of an ``(n + 1) x m`` (angle x profile) vertex grid; ``pole [m]`` marks
    collapsed rings whose degenerate triangles are dropped. Returns faces and each face's
    profile segment."""
    idx = np.arange((n + 1) * m).reshape(n + 1, m)
    a, b = idx[:-1, :-1], idx[1:, :-1]  # (i, j), (i+1, j)
    c, d = idx[1:, 1:], idx[:-1, 1:]  # (i+1, j+1), (i, j+1)
    pole_lo, pole_hi = pole[:-1], pole[1:]  # ring j / j+1 collapsed: drop (a, b, c) / (a, c, d)
    t1 = np.stack([a, b, c], -1)[:, ~pole_lo].reshape(-1, 3)
    t2 = np.stack([a, c, d], -1)[:, ~pole_hi].reshape(-1, 3)
    seg = np.broadcast_to(np.arange(m - 1)[None, :], (n, m - 1))
    faces = np.concatenate([t1, t2], axis=0)
    ring = np.concatenate([seg[:, ~pole_lo].reshape(-1), seg[:, ~pole_hi].reshape(-1)])
    return faces.astype(np.int64), ring


def _frame(axis: np.ndarray) -> np.ndarray:
    """A rotation taking +Z to ``axis`` (columns: x', y', axis)."""
    z = np.asarray(axis, dtype=np.float64)
    z = z / np.linalg.norm(z)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def capsule(
    p0: Sequence[float], p1: Sequence[float], r0: float, r1: float, label: str, segments: int = 24, rings: int = 24
) -> Part:
    """A tapered capsule from ``p0`` (radius ``r0``) to ``p1`` (radius ``r1``)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    length = float(np.linalg.norm(p1 - p0))
    k = max(4, rings // 4)
    a0 = np.linspace(-np.pi / 2, 0, k)
    a1 = np.linspace(0, np.pi / 2, k)
    lo = np.stack([r0 * np.cos(a0), r0 * np.sin(a0)], -1)
    hi = np.stack([r1 * np.cos(a1), length + r1 * np.sin(a1)], -1)
    prof = np.vstack([lo, hi])
    prof, s = resample(prof, rings)
    prof[0, 0] = prof[-1, 0] = 0.0
    v, f, uv, _ = revolve(prof, segments, s)
    R = _frame(p1 - p0)
    return Part(v @ R.T + p0, f, uv, label)


def ellipsoid(
    centre: Sequence[float], radii: Sequence[float], label: str, pole: str = "x", segments: int = 32, rings: int = 24
) -> Part:
    """An axis-aligned ellipsoid with world radii ``(rx, ry, rz)``; its UV poles lie on the
    ``pole`` axis (``"x"`` for bodies and heads, so the seams sit at the front and back)."""
    th = np.linspace(0.0, np.pi, rings)
    prof = np.stack([np.sin(th), -np.cos(th)], -1)
    prof[0, 0] = prof[-1, 0] = 0.0
    v, f, uv, _ = revolve(prof, segments, th / np.pi)
    perm = {"x": (1, 2, 0), "y": (2, 0, 1), "z": (0, 1, 2)}[pole]  # local x, y, z -> world axes
    R = np.zeros((3, 3))
    for local, world in enumerate(perm):
        R[world, local] = 1.0
    rx = np.asarray(radii, float)
    return Part((v @ R.T) * rx + np.asarray(centre, float), f, uv, label)


def tube(
    path: Sequence[Sequence[float]],
    radii: Sequence[float] | float,
    label: str,
    segments: int = 20,
    samples: int = 40,
    cap_rings: int = 5,
    squash: float = 1.0,
    ridges: int = 0,
    ridge_amp: float = 0.0,
) -> Part:
    """A closed tube swept along a polyline ``path [M, 3]`` with per-point ``radii [M]``,
    rounded (hemispherical) at both ends; ``squash`` scales the cross-section along the
    frame's second axis (flattened tubes: bananas' ridges are done by the caller).

    Frames are parallel-transported along the path; ``u`` runs around, ``v`` along the
    arclength, so the part owns one rectangular chart like a revolved part.
    """
    pts = np.asarray(path, dtype=np.float64)
    r = np.broadcast_to(np.asarray(radii, dtype=np.float64), (len(pts),)).astype(np.float64)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)]) / max(seg.sum(), 1e-12)
    t = np.linspace(0.0, 1.0, samples)
    c = np.stack([np.interp(t, s, pts[:, k]) for k in range(3)], -1)
    rr = np.interp(t, s, r)
    tan = np.gradient(c, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    n1 = np.zeros_like(c)
    h = np.array([0.0, 0.0, 1.0]) if abs(tan[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    n1[0] = np.cross(h, tan[0])
    n1[0] /= np.linalg.norm(n1[0])
    for k in range(1, len(c)):  # parallel transport: remove the new tangent's component
        v = n1[k - 1] - np.dot(n1[k - 1], tan[k]) * tan[k]
        n1[k] = v / np.linalg.norm(v)
    n2 = np.cross(tan, n1)
    # end caps: rings shrinking to a pole beyond each end
    a = np.linspace(0.0, np.pi / 2, cap_rings + 1)[1:]
    lo_c = c[0] - (rr[0] * np.sin(a))[::-1, None] * tan[0]
    hi_c = c[-1] + (rr[-1] * np.sin(a))[:, None] * tan[-1]
    centres = np.vstack([lo_c, c, hi_c])
    radius = np.concatenate([(rr[0] * np.cos(a))[::-1], rr, rr[-1] * np.cos(a)])
    radius[0] = radius[-1] = 0.0
    f1 = np.vstack([np.repeat(n1[:1], cap_rings, 0), n1, np.repeat(n1[-1:], cap_rings, 0)])
    f2 = np.vstack([np.repeat(n2[:1], cap_rings, 0), n2, np.repeat(n2[-1:], cap_rings, 0)])
    m = len(centres)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(centres, axis=0), axis=1))])
    vv = arc / arc[-1]
    phi = np.linspace(0.0, 2 * np.pi, segments + 1)[:, None, None]  # [N+1, 1, 1]
    rad = radius[None, :, None] * (1.0 + ridge_amp * np.cos(ridges * phi))  # ridges: banana-like facets
    verts = centres[None] + rad * (np.cos(phi) * f1[None] + squash * np.sin(phi) * f2[None])
    uu = np.broadcast_to(np.linspace(0.0, 1.0, segments + 1)[:, None], (segments + 1, m))
    uv = np.stack([uu, np.broadcast_to(vv[None], (segments + 1, m))], -1).reshape(-1, 2)
    faces, _ = _grid_faces(segments, m, radius <= 0.0)
    return Part(verts.reshape(-1, 3), faces, uv, label)


def box(centre: Sequence[float], half: Sequence[float], label: str, divisions: int = 6) -> Part:
    """An axis-aligned box with half-extents ``half``; each side is a ``divisions^2`` grid
    and owns one cell of a 3 x 2 layout of the chart (so side textures do not stretch)."""
    c, hx = np.asarray(centre, float), np.asarray(half, float)
    d = int(divisions)
    g = np.linspace(-1.0, 1.0, d + 1)
    A, B = np.meshgrid(g, g, indexing="ij")
    verts, uvs, faces = [], [], []
    off = 0
    cell = 0
    for k in range(3):
        for sign in (1.0, -1.0):
            e = np.eye(3)
            a_ax, b_ax = e[(k + 1) % 3], e[(k + 2) % 3]
            if sign < 0:
                a_ax, b_ax = b_ax, a_ax
            p = sign * e[k][None, None] + A[..., None] * a_ax + B[..., None] * b_ax  # on the cube [-1, 1]^3
            verts.append((p * hx + c).reshape(-1, 3))
            cu, cv = cell % 3, cell // 3
            u = (cu + 0.04 + 0.92 * (A + 1) / 2) / 3.0
            v = (cv + 0.04 + 0.92 * (B + 1) / 2) / 2.0
            uvs.append(np.stack([u, v], -1).reshape(-1, 2))
            idx = np.arange((d + 1) ** 2).reshape(d + 1, d + 1) + off
            q0, q1, q2, q3 = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
            faces.append(
                np.concatenate([np.stack([q0, q1, q2], -1).reshape(-1, 3), np.stack([q0, q2, q3], -1).reshape(-1, 3)])
            )
            off += (d + 1) ** 2
            cell += 1
    return Part(np.concatenate(verts), np.concatenate(faces).astype(np.int64), np.concatenate(uvs), label)


def cylinder(
    p0: Sequence[float],
    p1: Sequence[float],
    radius: float,
    label: str,
    segments: int = 24,
    rings: int = 12,
    radius1: float | None = None,
) -> Part:
    """A closed (flat-capped) cylinder or truncated cone from ``p0`` to ``p1``."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    length = float(np.linalg.norm(p1 - p0))
    r1 = radius if radius1 is None else radius1
    prof = np.array([[0.0, 0.0], [radius, 0.0], [r1, length], [0.0, length]])
    dense = [prof[0]]
    for a, b, k in ((prof[0], prof[1], 3), (prof[1], prof[2], rings), (prof[2], prof[3], 3)):
        for t in np.linspace(0, 1, k + 1)[1:]:
            dense.append(a + t * (b - a))
    dense = np.array(dense)
    dense = np.insert(dense, [4, 4 + rings], [prof[1], prof[2]], axis=0)  # duplicate the rim: sharp edges
    v, f, uv, _ = revolve(dense, segments)
    keep = np.linalg.norm(v[f[:, 1]] - v[f[:, 0]], axis=1) * np.linalg.norm(v[f[:, 2]] - v[f[:, 0]], axis=1) > 0
    area = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    f = f[keep & (area > 1e-14)]
    R = _frame(p1 - p0)
    return Part(v @ R.T + p0, f, uv, label)


def surface_points(part: Part, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """The 3D point ``[h, w, 3]`` and unit normal ``[h, w, 3]`` of every pixel centre of the
    part's chart, so that a solid (3D) texture can be baked into the part's UV bitmap.

    The part's triangles are rasterised in uv space (barycentric interpolation of vertex
    positions and normals); pixels no triangle covers take their nearest covered pixel.
    """
    from scipy.ndimage import distance_transform_edt

    from ..render.normals import smooth_vertex_normals

    uv = np.asarray(part.uv, float)
    vals = np.concatenate([part.vertices, smooth_vertex_normals(part.vertices, part.faces)], axis=1)
    # pixel coordinates: x = u * w - 0.5, y (row from the top) = (1 - v) * h - 0.5
    px = np.stack([uv[:, 0] * w - 0.5, (1.0 - uv[:, 1]) * h - 0.5], -1)
    tri = px[part.faces]  # [F, 3, 2]
    lo = np.clip(np.floor(tri.min(1)).astype(np.int64), 0, [w - 1, h - 1])
    hi = np.clip(np.ceil(tri.max(1)).astype(np.int64), 0, [w - 1, h - 1])
    nx, ny = hi[:, 0] - lo[:, 0] + 1, hi[:, 1] - lo[:, 1] + 1
    cnt = nx * ny
    fi = np.repeat(np.arange(len(tri)), cnt)
    k = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    x = lo[fi, 0] + k % nx[fi]
    y = lo[fi, 1] + k // nx[fi]
    a, b, c = tri[fi, 0], tri[fi, 1], tri[fi, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    l1 = ((x - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (y - a[:, 1])) / det
    l2 = ((b[:, 0] - a[:, 0]) * (y - a[:, 1]) - (x - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
    l0 = 1.0 - l1 - l2
    eps = -1e-6
    inside = ok & (l0 >= eps) & (l1 >= eps) & (l2 >= eps)
    f = part.faces[fi[inside]]
    val = l0[inside, None] * vals[f[:, 0]] + l1[inside, None] * vals[f[:, 1]] + l2[inside, None] * vals[f[:, 2]]
    out = np.zeros((h, w, 6))
    covered = np.zeros((h, w), bool)
    out[y[inside], x[inside]] = val  # shared edges: the later triangle wins (same value up to rounding)
    covered[y[inside], x[inside]] = True
    if not covered.all():
        if not covered.any():
            raise ValueError(f"part {part.label!r}: no triangle covers its {w}x{h} chart")
        _, (iy, ix) = distance_transform_edt(~covered, return_indices=True)
        out = out[iy, ix]
    P = out[..., :3]
    N = out[..., 3:]
    N = N / np.maximum(np.linalg.norm(N, axis=-1, keepdims=True), 1e-12)
    return P, N


@dataclass(frozen=True)
class Solid:
    """A part's texture given as a solid (3D) texture: ``fn(P, N) -> rgb`` with ``P``, ``N``
    ``[h, w, 3]`` the surface point and normal of each chart pixel, baked at ``h x w``."""

    h: int
    w: int
    fn: Callable[[np.ndarray, np.ndarray], np.ndarray]


def normalise(vertices: np.ndarray, radius: float = 0.95) -> np.ndarray:
    """Centre the bounding box at the origin and scale so the farthest vertex is at ``radius``."""
    v = np.asarray(vertices, dtype=np.float64)
    v = v - 0.5 * (v.min(axis=0) + v.max(axis=0))
    return v * (radius / np.linalg.norm(v, axis=1).max())


def assemble(
    parts: Sequence[tuple[Part, "np.ndarray | Solid", bool]],
    labels: Sequence[str],
    atlas: Atlas,
    category: str,
    seed: int,
    generator: str,
    version: str,
    meta: dict | None = None,
) -> TexturedShape:
    """Merge parts into one normalised textured trimesh mesh.

    ``parts`` holds ``(part, tile, periodic_u)``: each part's chart texture ``tile``
    ``[h, w, 3]`` (float sRGB, or a :class:`Solid` baked from the part's surface) goes into ``atlas`` and the
    part's uv are remapped into it.
    Face labels come from each part's ``label`` (or its per-face ``face_labels``).
    """
    import trimesh
    from PIL import Image

    label_index = {name: i for i, name in enumerate(labels)}
    verts, faces, uvs, flabels = [], [], [], []
    offset = 0
    for part, tile, periodic in parts:
        if isinstance(tile, Solid):
            P, N = surface_points(part, tile.h, tile.w)
            tile = np.clip(tile.fn(P, N), 0.0, 1.0)
        chart = atlas.add(tile, periodic_u=periodic)
        verts.append(part.vertices)
        faces.append(part.faces + offset)
        uvs.append(atlas.to_atlas_uv(chart, part.uv))
        if part.face_labels is not None:
            flabels.append(np.array([label_index[part.sub_labels[i]] for i in part.face_labels], np.int64))
        else:
            flabels.append(np.full(len(part.faces), label_index[part.label], np.int64))
        offset += len(part.vertices)
    v = normalise(np.concatenate(verts))
    image = Image.fromarray(to_uint8(atlas.image), mode="RGB")
    visual = trimesh.visual.TextureVisuals(uv=np.concatenate(uvs), image=image)
    mesh = trimesh.Trimesh(vertices=v, faces=np.concatenate(faces), visual=visual, process=False)
    return TexturedShape(
        mesh, tuple(labels), np.concatenate(flabels), category, int(seed), generator, version, dict(meta or {})
    )
