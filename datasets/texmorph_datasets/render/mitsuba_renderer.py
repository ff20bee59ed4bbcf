"""Render a textured trimesh mesh with Mitsuba 3: RGBA, depth and normals per view.

The scene (mesh, texture, lights, integrator) is loaded once per object; each view only
moves a sensor (its ``to_world`` is updated through ``mi.traverse``), so Dr.Jit reuses
its compiled kernel from the second view on.

Conventions handled here (each one is tested in tests/datasets/test_render.py):

* Camera: texmorph cameras are OpenGL (look down -Z, +Y up, +X right). Mitsuba's
  perspective sensor looks down +Z with +Y up and +X to the *left* of the image, so
  ``to_world = c2w @ diag(-1, 1, -1, 1)``; ``fov`` is the horizontal field of view.
* Texture coordinates: trimesh/OBJ ``v`` points up, Mitsuba's bitmap lookup has ``v``
  pointing down the image, so the mesh is given ``(u, 1 - v)``.
* Colour: the texture is handed over as 8-bit sRGB (``raw=False``), so Mitsuba
  linearises it; the film is linear with *premultiplied* RGB. The result is
  un-premultiplied (rgb / alpha where alpha > 0) and encoded to sRGB.
* Alpha: the path integrator hides the emitters, so alpha is real pixel coverage.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from texmorph.errors import TexmorphError
from texmorph.types import Camera

from .colour import linear_to_srgb
from .normals import smooth_vertex_normals
from .settings import RenderResult, RenderSettings
from .variant import activate

__all__ = ["ObjectRenderer", "view_seed", "smooth_vertex_normals", "mitsuba_to_world"]

_GL_TO_MITSUBA = np.diag([-1.0, 1.0, -1.0, 1.0])


def view_seed(base_seed: int, index: int) -> int:
    """A 31-bit sampler seed from (settings seed, view index), stable across runs."""
    h = hashlib.sha256(f"texmorph-view:{int(base_seed)}:{int(index)}".encode()).digest()
    return int.from_bytes(h[:4], "little") & 0x7FFFFFFF


def mitsuba_to_world(camera: Camera) -> np.ndarray:
    """[4, 4] Mitsuba sensor ``to_world`` for an OpenGL camera-to-world matrix."""
    return np.asarray(camera.c2w, dtype=np.float64) @ _GL_TO_MITSUBA


def _texture_array(mesh: Any) -> tuple[np.ndarray, np.ndarray]:
    """(uv [V, 2], 8-bit sRGB image [H, W, 3]) of a trimesh mesh with TextureVisuals."""
    visual = getattr(mesh, "visual", None)
    uv = getattr(visual, "uv", None)
    material = getattr(visual, "material", None)
    image = getattr(material, "image", None) if material is not None else None
    if image is None and material is not None:
        image = getattr(material, "baseColorTexture", None)
    if uv is None or image is None:
        raise TexmorphError(
            f"ObjectRenderer needs a mesh with a UV texture (trimesh TextureVisuals with uv and an image); "
            f"got visual={type(visual).__name__}, uv={'present' if uv is not None else 'missing'}, "
            f"image={'present' if image is not None else 'missing'}"
        )
    uv = np.asarray(uv, dtype=np.float64)
    if uv.shape != (len(mesh.vertices), 2):
        raise TexmorphError(f"mesh uv must have shape [V, 2] = [{len(mesh.vertices)}, 2], got {list(uv.shape)}")
    return uv, np.array(image.convert("RGB"), dtype=np.uint8, order="C")


class ObjectRenderer:
    """Renders one textured mesh from any number of cameras.

    >>> from texmorph_datasets.shapes import make
    >>> r = ObjectRenderer(make("apple").mesh, RenderSettings(spp=16))
    >>> res = r.render(Camera.look_at([2.7, 0, 1], width=64, height=64, fov_x_deg=45), index=0)
    >>> res.rgba.shape, res.depth.shape, res.normals.shape
    ((64, 64, 4), (64, 64), (64, 64, 3))
    """

    def __init__(self, mesh: Any, settings: RenderSettings = RenderSettings()):
        self.settings = settings
        self.variant = activate(settings.variant)
        import mitsuba as mi

        self._mi = mi
        uv, image = _texture_array(mesh)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        normals = smooth_vertex_normals(vertices, faces)
        bitmap = mi.Bitmap(image)  # uint8 -> flagged sRGB; raw=False makes Mitsuba linearise it
        bitmap.set_srgb_gamma(True)
        props = mi.Properties()
        props["bsdf"] = mi.load_dict(
            {
                "type": "diffuse",
                "reflectance": {
                    "type": "bitmap",
                    "bitmap": bitmap,
                    "raw": False,
                    "filter_type": "bilinear",
                    "wrap_mode": "repeat",
                },
            }
        )
        mmesh = mi.Mesh(
            "object", len(vertices), len(faces), props=props, has_vertex_normals=True, has_vertex_texcoords=True
        )
        p = mi.traverse(mmesh)
        flipped = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=-1)  # OBJ v-up -> Mitsuba v-down
        for key, arr, dtype in (
            ("vertex_positions", vertices, np.float32),
            ("faces", faces, np.uint32),
            ("vertex_normals", normals, np.float32),
            ("vertex_texcoords", flipped, np.float32),
        ):
            p[key] = type(p[key])(np.ascontiguousarray(arr, dtype=dtype).reshape(-1))
        p.update()
        scene: dict[str, Any] = {
            "type": "scene",
            "object": mmesh,
            "environment": {
                "type": "constant",
                "radiance": {"type": "rgb", "value": float(settings.lighting.environment)},
            },
            "integrator": {
                "type": "aov",
                "aovs": "depth:depth,normal:sh_normal",
                "shading": {"type": "path", "max_depth": int(settings.max_depth), "hide_emitters": True},
            },
        }
        for i, light in enumerate(settings.lighting.lights):
            scene[f"light{i}"] = {
                "type": "directional",
                "direction": list(map(float, light.direction)),
                "irradiance": {"type": "rgb", "value": float(light.irradiance)},
            }
        self.scene = mi.load_dict(scene)
        self._sensors: dict[tuple[int, int, float], tuple[Any, Any]] = {}

    def _sensor(self, camera: Camera) -> tuple[Any, Any]:
        if abs(camera.fx - camera.fy) > 1e-6 * camera.fx:
            raise TexmorphError(f"ObjectRenderer needs square pixels, got fx={camera.fx}, fy={camera.fy}")
        if (
            abs(camera.cx - camera.width / 2) > 1e-6 * camera.width
            or abs(camera.cy - camera.height / 2) > 1e-6 * camera.height
        ):
            raise TexmorphError(
                f"ObjectRenderer needs a centred principal point (cx, cy) = ({camera.width / 2}, "
                f"{camera.height / 2}), got ({camera.cx}, {camera.cy})"
            )
        key = (camera.width, camera.height, round(camera.fx, 9))
        if key not in self._sensors:
            mi = self._mi
            sensor = mi.load_dict(
                {
                    "type": "perspective",
                    "fov": camera.fov_x_deg,
                    "fov_axis": "x",
                    "near_clip": 1e-3,
                    "far_clip": 1e4,
                    "film": {
                        "type": "hdrfilm",
                        "width": camera.width,
                        "height": camera.height,
                        "pixel_format": "rgba",
                        "component_format": "float32",
                        "rfilter": {"type": "box"},
                    },
                    "sampler": {"type": "independent", "sample_count": int(self.settings.spp)},
                }
            )
            self._sensors[key] = (sensor, mi.traverse(sensor))
        return self._sensors[key]

    def render(self, camera: Camera, index: int = 0) -> RenderResult:
        """Render ``camera``; ``index`` (the view number) picks the sampler seed."""
        mi = self._mi
        sensor, params = self._sensor(camera)
        params["to_world"] = mi.ScalarTransform4f(mitsuba_to_world(camera).tolist())
        params.update()
        raw = np.array(
            mi.render(self.scene, sensor=sensor, seed=view_seed(self.settings.seed, index), spp=int(self.settings.spp)),
            dtype=np.float64,
        )
        h, w = camera.height, camera.width
        if raw.shape != (h, w, 8):
            raise TexmorphError(f"unexpected Mitsuba output shape {list(raw.shape)}, expected [{h}, {w}, 8]")
        alpha = np.clip(raw[..., 3], 0.0, 1.0)
        covered = alpha > 0
        inv = np.where(covered, 1.0 / np.maximum(raw[..., 3], 1e-12), 0.0)
        rgb = linear_to_srgb(raw[..., :3] * inv[..., None]) * covered[..., None]
        # AOVs are averaged over the whole pixel with 0 where rays miss: divide by coverage
        ray_dist = raw[..., 4] * inv
        jj, ii = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        dir_len = np.sqrt(1.0 + ((jj - camera.cx) / camera.fx) ** 2 + ((ii - camera.cy) / camera.fy) ** 2)
        depth = ray_dist / dir_len
        n = raw[..., 5:8] * inv[..., None]
        nlen = np.linalg.norm(n, axis=-1, keepdims=True)
        n = np.where(nlen > 1e-12, n / np.maximum(nlen, 1e-12), 0.0)
        rgba = np.concatenate([rgb, alpha[..., None]], axis=-1)
        linear = np.concatenate([np.clip(raw[..., :3], 0.0, None), alpha[..., None]], axis=-1)
        return RenderResult(
            rgba.astype(np.float32), depth.astype(np.float32), n.astype(np.float32), linear.astype(np.float32)
        )

    def render_all(self, cameras: list[Camera], start_index: int = 0, progress=None) -> list[RenderResult]:
        """Render cameras in order; view ``k`` uses seed index ``start_index + k``."""
        out = []
        for k, cam in enumerate(cameras):
            out.append(self.render(cam, start_index + k))
            if progress is not None:
                progress(k + 1, len(cameras))
        return out
