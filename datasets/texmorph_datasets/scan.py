"""Scanned and other textured meshes: Google Scanned Objects folders and any textured
OBJ / GLB / PLY that trimesh reads, normalised like the procedural objects.

Layouts found by :func:`find_mesh`:

* GSO: ``<folder>/meshes/model.obj`` + ``<folder>/materials/textures/texture.png``
* flat GSO (as in ``../shared/assets/gso_*``): ``<folder>/model.obj`` + ``<folder>/texture.png``
* any folder holding exactly one ``.obj`` / ``.glb`` / ``.gltf`` / ``.ply``, or a mesh file.

The texture is the material's image; when the material is missing (no ``.mtl``), a
``texture.png`` (or the only image) beside the mesh is used. A mesh without texture
coordinates or without an image is an error that names the file.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from texmorph.errors import TexmorphError

__all__ = [
    "ScannedObject",
    "find_mesh",
    "load_textured_mesh",
    "up_rotation",
    "source_attribution",
    "content_hash",
    "LOADER_VERSION",
]

LOADER_VERSION = "1"
MESH_SUFFIXES = (".obj", ".glb", ".gltf", ".ply")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


@dataclass
class ScannedObject:
    mesh: Any  # trimesh.Trimesh with TextureVisuals, normalised
    source: Path  # the mesh file
    texture: Path | None  # the texture file when it was found beside the mesh
    attribution: list[str] = field(default_factory=list)  # SOURCE.txt / LICENSE lines
    meta: dict = field(default_factory=dict)


def find_mesh(path: str | Path) -> Path:
    """The mesh file of a GSO folder, a flat folder, or ``path`` itself."""
    p = Path(path)
    if p.is_file():
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise TexmorphError(f"{p}: not a mesh file (expected one of {', '.join(MESH_SUFFIXES)})")
        return p
    if not p.is_dir():
        raise TexmorphError(f"{p}: no such file or folder")
    for cand in (p / "meshes" / "model.obj", p / "model.obj"):
        if cand.is_file():
            return cand
    found = sorted(q for q in p.iterdir() if q.suffix.lower() in MESH_SUFFIXES)
    if len(found) == 1:
        return found[0]
    raise TexmorphError(
        f"{p}: expected a GSO folder (meshes/model.obj or model.obj) or exactly one mesh file "
        f"({', '.join(MESH_SUFFIXES)}); found {[q.name for q in found] or 'none'}"
    )


def _find_texture(mesh_file: Path) -> Path | None:
    d = mesh_file.parent
    for cand in (
        d / "texture.png",
        d.parent / "materials" / "textures" / "texture.png",
        d / "materials" / "textures" / "texture.png",
    ):
        if cand.is_file():
            return cand
    imgs = sorted(q for q in d.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES)
    return imgs[0] if len(imgs) == 1 else None


def up_rotation(up: str) -> np.ndarray:
    """A rotation ``[3, 3]`` taking the ``up`` axis (``z``, ``y``, ``-y``, ``x``, ...) to +Z.

    >>> (up_rotation("y") @ [0, 1, 0]).round(6).tolist()
    [0.0, 0.0, 1.0]
    """
    u = up.strip().lower()
    u = u if u.startswith(("+", "-")) else "+" + u
    table = {
        "+z": np.eye(3),
        "-z": np.diag([1.0, -1.0, -1.0]),
        "+y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
        "-y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
        "+x": np.array([[0, 0, -1.0], [0, 1, 0], [1, 0, 0]]),
        "-x": np.array([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]]),
    }
    if u not in table:
        raise TexmorphError(f"up axis must be one of x, y, z, -x, -y, -z; got {up!r}")
    return table[u]


def _rot_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def source_attribution(folder: Path) -> list[str]:
    """The licence and attribution lines of ``SOURCE.txt`` (or LICENSE files) in ``folder``."""
    lines: list[str] = []
    for name in ("SOURCE.txt", "LICENSE.txt", "README.txt"):
        f = folder / name
        if f.is_file():
            for ln in f.read_text(errors="replace").splitlines():
                s = ln.strip()
                if s and any(k in s.lower() for k in ("asset", "licen", "attribution", "original", "cc", "by ")):
                    lines.append(s)
    return lines


def content_hash(*paths: Path) -> str:
    """sha256 over the bytes of ``paths`` (with the mesh's .mtl), for the render cache key."""
    h = hashlib.sha256()
    for p in paths:
        if p is not None and Path(p).is_file():
            h.update(Path(p).read_bytes())
    return h.hexdigest()


def load_textured_mesh(path: str | Path, up: str = "z", yaw_deg: float = 0.0, radius: float = 0.95) -> ScannedObject:
    """Load a textured mesh (GSO folder, flat folder or mesh file), rotate ``up`` to +Z, turn it
    by ``yaw_deg`` about +Z (e.g. to make an animal face +X), centre its bounding box and scale
    its farthest vertex to ``radius``."""
    import trimesh
    from PIL import Image, UnidentifiedImageError

    from .shapes.geometry import normalise

    mesh_file = find_mesh(path)
    try:
        loaded = trimesh.load(mesh_file, process=False)
    except Exception as e:  # trimesh raises many types on bad files
        raise TexmorphError(f"{mesh_file}: trimesh cannot read it ({type(e).__name__}: {e})") from e
    if isinstance(loaded, trimesh.Scene):
        geoms = list(loaded.geometry.values())
        if not geoms:
            raise TexmorphError(f"{mesh_file}: the file holds no mesh")
        if len(geoms) > 1:
            images = {id(getattr(getattr(g.visual, "material", None), "image", None)) for g in geoms}
            if len(images) > 1:
                raise TexmorphError(
                    f"{mesh_file}: {len(geoms)} meshes with different textures; merge them into one textured mesh first"
                )
            loaded = loaded.dump(concatenate=True)
        else:
            loaded = loaded.dump(concatenate=True) if loaded.graph.nodes_geometry else geoms[0]
    mesh = loaded
    if not hasattr(mesh, "faces") or len(mesh.faces) == 0:
        raise TexmorphError(f"{mesh_file}: no triangles")
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    bad = ~np.isfinite(verts).all(axis=1)
    if bad.any():
        first = np.flatnonzero(bad)[:5].tolist()
        raise TexmorphError(
            f"{mesh_file}: {int(bad.sum())} of {len(verts)} vertices are NaN or infinite (vertex "
            f"indices {first}{' ...' if bad.sum() > 5 else ''}); every vertex must be finite"
        )
    uv = getattr(mesh.visual, "uv", None)
    if uv is None or len(uv) != len(mesh.vertices):
        raise TexmorphError(
            f"{mesh_file}: untextured mesh (no per-vertex texture coordinates); texmorph needs a UV-mapped texture"
        )
    material = getattr(mesh.visual, "material", None)
    image = getattr(material, "image", None) or getattr(material, "baseColorTexture", None)
    texture = None
    if image is None:
        texture = _find_texture(mesh_file)
        if texture is None:
            raise TexmorphError(f"{mesh_file}: untextured mesh (no material image and no texture.png beside it)")
        try:
            image = Image.open(texture)
            image.load()
        except (OSError, UnidentifiedImageError) as e:
            raise TexmorphError(f"{texture}: unreadable texture image ({e})") from e
    else:
        texture = _find_texture(mesh_file)
    image = image.convert("RGB")
    v = np.asarray(mesh.vertices, dtype=np.float64) @ (_rot_z(yaw_deg) @ up_rotation(up)).T
    v = normalise(v, radius)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    out = trimesh.Trimesh(
        vertices=v,
        faces=faces,
        visual=trimesh.visual.TextureVisuals(uv=np.asarray(uv, dtype=np.float64), image=image),
        process=False,
    )
    folder = mesh_file.parent if mesh_file.parent.name != "meshes" else mesh_file.parent.parent
    return ScannedObject(
        out,
        mesh_file,
        texture,
        source_attribution(folder),
        {"up": up, "yaw_deg": float(yaw_deg), "faces": int(len(faces)), "source_file": mesh_file.name},
    )
