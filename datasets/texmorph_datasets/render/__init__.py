"""Mitsuba 3 rendering of textured meshes (RGBA + depth + normals per view).

``RenderSettings`` / ``Lighting`` are plain records; :class:`ObjectRenderer` (which
imports Mitsuba, after :func:`choose_variant` picked a variant that works here) is
loaded on first use.
"""

from __future__ import annotations

from typing import Any

from .colour import linear_to_srgb, srgb_to_linear
from .settings import AMBIENT, STUDIO, DirectionalLight, Lighting, RenderResult, RenderSettings
from .variant import VariantChoice, activate, choose_variant

__all__ = [
    "ObjectRenderer",
    "RenderSettings",
    "RenderResult",
    "Lighting",
    "DirectionalLight",
    "STUDIO",
    "AMBIENT",
    "choose_variant",
    "activate",
    "VariantChoice",
    "linear_to_srgb",
    "srgb_to_linear",
]


def __getattr__(name: str) -> Any:
    if name == "ObjectRenderer":
        from .mitsuba_renderer import ObjectRenderer

        return ObjectRenderer
    raise AttributeError(name)
