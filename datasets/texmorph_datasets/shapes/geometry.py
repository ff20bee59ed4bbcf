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

__all__ = ["Part", "TexturedShape", "chaikin", "resample", "revolve", "capsule", "ellipsoid",
           "assemble", "normalise"]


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


def revolve(profile: np.ndarray, segments: int, s: np.ndarray | None = None,
            radial: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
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

    idx = np.arange((n + 1) * m).reshape(n + 1, m)
    a, b = idx[:-1, :-1], idx[1:, :-1]  # (i, j), (i+1, j)
    c, d = idx[1:, 1:], idx[:-1, 1:]  # (i+1, j+1), (i, j+1)
    pole_lo = prof[:-1, 0] <= 0.0  # ring j collapsed: drop triangle (a, b, c)
    pole_hi = prof[1:, 0] <= 0.0  # ring j+1 collapsed: drop triangle (a, c, d)
    t1 = np.stack([a, b, c], -1)[:, ~pole_lo].reshape(-1, 3)
    t2 = np.stack([a, c, d], -1)[:, ~pole_hi].reshape(-1, 3)
    seg = np.broadcast_to(np.arange(m - 1)[None, :], (n, m - 1))
    faces = np.concatenate([t1, t2], axis=0)
    ring = np.concatenate([seg[:, ~pole_lo].reshape(-1), seg[:, ~pole_hi].reshape(-1)])
    return verts, faces.astype(np.int64), uv, ring


def _frame(axis: np.ndarray) -> np.ndarray:
    """A rotation taking +Z to ``axis`` (columns: x', y', axis)."""
    z = np.asarray(axis, dtype=np.float64)
    z = z / np.linalg.norm(z)
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def capsule(p0: Sequence[float], p1: Sequence[float], r0: float, r1: float, label: str,
            segments: int = 24, rings: int = 24) -> Part:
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


def ellipsoid(centre: Sequence[float], radii: Sequence[float], label: str, pole: str = "x",
              segments: int = 32, rings: int = 24) -> Part:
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


def normalise(vertices: np.ndarray, radius: float = 0.95) -> np.ndarray:
    """Centre the bounding box at the origin and scale so the farthest vertex is at ``radius``."""
    v = np.asarray(vertices, dtype=np.float64)
    v = v - 0.5 * (v.min(axis=0) + v.max(axis=0))
    return v * (radius / np.linalg.norm(v, axis=1).max())


def assemble(parts: Sequence[tuple[Part, np.ndarray, bool]], labels: Sequence[str], atlas: Atlas,
             category: str, seed: int, generator: str, version: str, meta: dict | None = None
             ) -> TexturedShape:
    """Merge parts into one normalised textured trimesh mesh.

    ``parts`` holds ``(part, tile, periodic_u)``: each part's chart texture ``tile``
    ``[h, w, 3]`` (float sRGB) goes into ``atlas`` and the part's uv are remapped into it.
    Face labels come from each part's ``label`` (or its per-face ``face_labels``).
    """
    import trimesh
    from PIL import Image

    label_index = {name: i for i, name in enumerate(labels)}
    verts, faces, uvs, flabels = [], [], [], []
    offset = 0
    for part, tile, periodic in parts:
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
    return TexturedShape(mesh, tuple(labels), np.concatenate(flabels), category, int(seed), generator,
                         version, dict(meta or {}))
