"""Spec of the flow-morph baseline (image-pair track): the classical 2D morph, one view at a time."""

from __future__ import annotations

from dataclasses import dataclass

from texmorph import MethodSpec


@dataclass(frozen=True)
class FlowMorphConfig:
    flow: str = "dis"  # dense optical flow between the endpoints: "dis" (OpenCV DIS) or "farneback"
    preset: str = "medium"  # DIS preset: "ultrafast", "fast" or "medium" (ignored by farneback)
    # weight of the silhouette (the mask's distance transform) against the grey image in the
    # picture the flow is computed on: 0 = texture only, 1 = shape only. Objects A and B share
    # little texture, so the silhouette carries most of the correspondence
    shape_weight: float = 0.6
    upscale: int = 2  # the flow is computed on endpoints upscaled by this integer factor (small images)


spec = MethodSpec(
    id="flow-morph",
    name="Flow morph (2D)",
    version="1",
    description="Per evaluation view, dense bidirectional optical flow between the two endpoint images "
    "(alpha-aware: silhouette distance + grey), both warped to t and blended: a classical 2D "
    "morph, plausible per view, not 3D-consistent.",
    track="image-pair",
    implementation="texmorph_methods.image_pair:FlowMorph",
    inputs=("endpoints",),
    outputs=("rgba",),
    config=FlowMorphConfig,
    license="Apache-2.0",
)
