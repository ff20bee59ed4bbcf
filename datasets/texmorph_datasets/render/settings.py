"""Render settings and results: plain records, importable without Mitsuba."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

__all__ = ["DirectionalLight", "Lighting", "STUDIO", "AMBIENT", "RenderSettings", "RenderResult"]


@dataclass(frozen=True)
class DirectionalLight:
    direction: tuple[float, float, float]  # world direction the light travels (points away from the light)
    irradiance: float  # W/m^2 on a surface facing the light, same in R, G and B


@dataclass(frozen=True)
class Lighting:
    """Fixed world-space lighting: a constant white environment plus directional lights.

    The environment is hidden from the camera (it only lights the object), so the
    background is transparent (alpha 0).
    """

    name: str
    environment: float  # radiance of the constant environment (white)
    lights: tuple[DirectionalLight, ...] = ()


#: Default: soft white environment, a warm-white key light from the front-left above the
#: +X side and a weaker fill from the opposite side, so shapes read in every view.
STUDIO = Lighting(
    "studio",
    environment=0.55,
    lights=(
        DirectionalLight((-0.45, -0.35, -0.82), 1.6),
        DirectionalLight((0.6, 0.7, -0.38), 0.5),
    ),
)
#: Only a constant environment of radiance 1: a diffuse convex surface then reflects
#: exactly its albedo, which makes a known-pixel test of the whole colour pipeline.
AMBIENT = Lighting("ambient", environment=1.0, lights=())


@dataclass(frozen=True)
class RenderSettings:
    """How an object is rendered. Same settings and view index -> same pixels."""

    spp: int = 64  # samples per pixel
    seed: int = 0  # base seed; each view's sampler seed is a hash of (seed, view index)
    max_depth: int = 4  # path length (2 = direct light only); 4 gives some interreflection
    lighting: Lighting = field(default=STUDIO)
    variant: str = ""  # Mitsuba variant; "" = probe (llvm_ad_rgb if usable, else scalar_rgb)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class RenderResult:
    """One rendered view.

    * ``rgba`` ``[H, W, 4]`` float32: straight-alpha sRGB in [0, 1]; alpha is pixel coverage.
    * ``depth`` ``[H, W]`` float32: z-depth, the distance along the camera's viewing axis
      (OpenGL -Z) to the surface, averaged over the covered part of the pixel; 0 where
      alpha is 0.
    * ``normals`` ``[H, W, 3]`` float32: unit world-space shading normals; 0 where alpha is 0.
    * ``linear`` ``[H, W, 4]`` float32: the film's linear, premultiplied RGBA (for EXR).
    """

    rgba: np.ndarray
    depth: np.ndarray
    normals: np.ndarray
    linear: np.ndarray | None = None  # [H, W, 4] float32 linear RGB, premultiplied by alpha (the raw film)
