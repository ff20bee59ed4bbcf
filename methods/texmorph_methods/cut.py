"""Spec of the hard-cut baseline (image-pair track)."""

from __future__ import annotations

from dataclasses import dataclass

from texmorph import MethodSpec


@dataclass(frozen=True)
class CutConfig:
    switch: float = 0.5  # show the source while t < switch, the target from then on


spec = MethodSpec(
    id="cut",
    name="Hard cut",
    version="1",
    description="Shows the source endpoint image until t = 0.5, then the target's: the no-morph reference.",
    track="image-pair",
    implementation="texmorph_methods.image_pair:Cut",
    inputs=("endpoints",),
    outputs=("rgba",),
    config=CutConfig,
    license="Apache-2.0",
)
