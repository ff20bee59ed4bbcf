"""Spec of the cross-fade baseline (image-pair track)."""

from __future__ import annotations

from dataclasses import dataclass

from texmorph import MethodSpec


@dataclass(frozen=True)
class CrossFadeConfig:
    space: str = "srgb"  # blend the stored sRGB values ("srgb") or linear-light values ("linear")


spec = MethodSpec(
    id="crossfade",
    name="Cross-fade",
    version="1",
    description="Per evaluation view, alpha-premultiplied linear blend of the two endpoint images.",
    track="image-pair",
    implementation="texmorph_methods.image_pair:CrossFade",
    inputs=("endpoints",),
    outputs=("rgba",),
    config=CrossFadeConfig,
    license="Apache-2.0",
)
