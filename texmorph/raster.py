"""Meshes on screen: pyrender (OpenGL, headless through EGL) at texmorph's cameras.

``render_mesh(mesh, camera)`` returns what the splits and every method return: ``[H, W, 4]``
float32 straight-alpha sRGB, alpha the pixel's coverage. The camera is texmorph's own
(OpenGL camera-to-world, pinhole intrinsics with pixel centres at ``j + 0.5``), which is
also pyrender's convention, so the pose goes in unchanged. Antialiasing is a box filter:
the mesh is drawn at ``supersample`` times the resolution and each block of pixels is
averaged on premultiplied colour, as Mitsuba's box reconstruction filter averages its
samples. Lighting is *flat*: each pixel shows the surface's own colour (its vertex colour
or texture), unlit: what a texture-free mesh morph is, and, on convex surfaces, what
Mitsuba renders under the ``ambient`` lighting (a constant environment of radiance 1);
tests/core/test_raster.py measures the two against each other.

The OpenGL context is created once per thread and resolution and reused (creating one
costs about a tenth of a second with Mesa's software rasteriser).
"""

from __future__ import annotations

import os
import threading
from typing import Any

import numpy as np

from texmorph.errors import TexmorphError
from texmorph.types import Camera

__all__ = ["render_mesh", "as_trimesh"]

_LOCAL = threading.local()


def _pyrender() -> Any:
    # headless: EGL unless the user chose another platform (osmesa) before importing OpenGL
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    try:
        import pyrender
    except Exception as e:  # ImportError, or OpenGL failing to find EGL
        raise TexmorphError(
            f"the mesh renderer needs pyrender with a headless OpenGL (EGL: Debian packages libegl1 and "
            f"libgl1-mesa-dri; or PYOPENGL_PLATFORM=osmesa): {type(e).__name__}: {e}"
        ) from e
    return pyrender


def _renderer(width: int, height: int) -> Any:
    cache = getattr(_LOCAL, "renderers", None)
    if cache is None:
        cache = _LOCAL.renderers = {}
    if (width, height) not in cache:
        pyrender = _pyrender()
        try:
            cache[(width, height)] = pyrender.OffscreenRenderer(width, height)
        except Exception as e:
            raise TexmorphError(
                f"pyrender could not create a {width}x{height} offscreen OpenGL context "
                f"(PYOPENGL_PLATFORM={os.environ.get('PYOPENGL_PLATFORM')!r}): "
                f"{type(e).__name__}: {e}"
            ) from e
    return cache[(width, height)]


def as_trimesh(mesh: Any, vertex_colors: np.ndarray | None = None) -> Any:
    """A ``trimesh.Trimesh`` from a trimesh mesh, a ``geometry.Mesh`` or a path (PLY, OBJ,
    GLB: vertex colours or a texture), with ``vertex_colors`` ``[V, 3 or 4]`` in [0, 1] if given."""
    import trimesh

    if isinstance(mesh, (str, os.PathLike)):
        loaded: Any = trimesh.load(os.fspath(mesh), process=False)
        if isinstance(loaded, trimesh.Scene):
            # the scene flattened into one mesh (Scene.to_geometry; dump(concatenate=True) in older trimesh)
            flat = getattr(loaded, "to_geometry", None) or (lambda: loaded.dump(concatenate=True))
            loaded = flat() if loaded.geometry else None
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise TexmorphError(f"{os.fspath(mesh)}: not a triangle mesh (got {type(loaded).__name__})")
        mesh = loaded
    elif not isinstance(mesh, trimesh.Trimesh):
        mesh = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
    if not np.isfinite(np.asarray(mesh.vertices)).all():
        raise TexmorphError("mesh has NaN or infinite vertices; nothing can be rendered from it")
    if vertex_colors is not None:
        c = np.asarray(vertex_colors, dtype=np.float64)
        if c.ndim != 2 or c.shape[0] != len(mesh.vertices) or c.shape[1] not in (3, 4):
            raise TexmorphError(
                f"vertex_colors must have shape [V, 3] or [V, 4] with V = {len(mesh.vertices)}, got {list(c.shape)}"
            )
        u8 = np.round(np.clip(c, 0.0, 1.0) * 255).astype(np.uint8)
        if u8.shape[1] == 3:
            u8 = np.concatenate([u8, np.full((len(u8), 1), 255, np.uint8)], 1)
        mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, vertex_colors=u8, process=False)
    return mesh


def _texture_image(tm: Any) -> np.ndarray | None:
    """The 8-bit RGB texture ``[h, w, 3]`` of a textured trimesh mesh, or None."""
    visual = getattr(tm, "visual", None)
    if getattr(visual, "kind", None) != "texture" or getattr(visual, "uv", None) is None:
        return None
    material = getattr(visual, "material", None)
    image = getattr(material, "image", None) or getattr(material, "baseColorTexture", None)
    return None if image is None else np.array(image.convert("RGB"), dtype=np.uint8)


def render_mesh(mesh: Any, camera: Camera, vertex_colors: np.ndarray | None = None, supersample: int = 4) -> np.ndarray:
    """Render ``mesh`` (see :func:`as_trimesh`) at ``camera``: ``[H, W, 4]`` float32,
    straight-alpha sRGB in [0, 1], flat (unlit) colours, box-filtered coverage.

    >>> import trimesh
    >>> cam = Camera.look_at([3.0, 0.0, 0.0], width=32, height=32, fov_x_deg=40)
    >>> img = render_mesh(trimesh.creation.icosphere(radius=0.5), cam)
    >>> img.shape, float(img[16, 16, 3])
    ((32, 32, 4), 1.0)
    """
    if int(supersample) < 1:
        raise TexmorphError(f"render_mesh: supersample must be >= 1, got {supersample}")
    s = int(supersample)
    tm = as_trimesh(mesh, vertex_colors)
    pyrender = _pyrender()
    material = None
    image = _texture_image(tm)
    if image is not None:
        # the texture alone, as the Mitsuba renders use it (an OBJ's Kd would darken it)
        material = pyrender.MetallicRoughnessMaterial(
            baseColorTexture=pyrender.Texture(source=image, source_channels="RGB"),
            baseColorFactor=[1.0, 1.0, 1.0, 1.0],
            metallicFactor=0.0,
            doubleSided=True,
        )
    pm = pyrender.Mesh.from_trimesh(tm, material=material, smooth=False)
    for prim in pm.primitives:  # open meshes (scans, morph scaffolds) show their inside too
        if prim.material is not None:
            prim.material.doubleSided = True
    scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=[1.0, 1.0, 1.0])
    scene.add(pm)
    W, H = camera.width * s, camera.height * s
    cam = pyrender.IntrinsicsCamera(camera.fx * s, camera.fy * s, camera.cx * s, camera.cy * s, znear=1e-3, zfar=1e4)
    scene.add(cam, pose=np.asarray(camera.c2w, dtype=np.float64))
    flags = pyrender.RenderFlags.RGBA | pyrender.RenderFlags.FLAT
    colour, _ = _renderer(W, H).render(scene, flags=flags)
    img = np.asarray(colour, dtype=np.float64) / 255.0  # [H s, W s, 4], straight alpha 0 or 1 per sample
    a = img[..., 3:4]
    prem = np.concatenate([img[..., :3] * a, a], -1)
    prem = prem.reshape(camera.height, s, camera.width, s, 4).mean(axis=(1, 3))
    alpha = prem[..., 3:4]
    rgb = np.divide(prem[..., :3], alpha, out=np.zeros_like(prem[..., :3]), where=alpha > 0)
    return np.concatenate([np.clip(rgb, 0, 1), np.clip(alpha, 0, 1)], -1).astype(np.float32)
