"""The cheap part: imported by `texmorph ls`, so it imports only texmorph."""

from dataclasses import dataclass

from texmorph import MethodSpec


@dataclass(frozen=True)
class NearestViewConfig:
    blend: bool = True  # cross-fade the two nearest views; False: cut at t = 0.5


spec = MethodSpec(
    id="nearest-view",
    name="Nearest view",
    version="0.1",
    description="Multiview baseline: at each camera, the nearest input view of A and of B, blended over t.",
    track="multiview",  # sees input views only, never the evaluation endpoints
    implementation="texmorph_nearest_view.method:NearestView",
    inputs=("source_views", "target_views"),
    outputs=("rgba",),
    config=NearestViewConfig,
    url="https://example.org/texmorph-nearest-view",
    license="Apache-2.0",
)
