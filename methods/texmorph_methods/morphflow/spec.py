"""Spec of the MorphFlow-like baseline (cheap: imports only texmorph).

Tsai, Sun and Chen, "Multiview Regenerative Morphing with Dual Flows" (ECCV 2022; the
paper's "MorphFlow"): optimal transport between the density fields of two radiance fields,
flows in both directions, both fields rendered along their flows and blended over t.
Ours runs the same idea on the benchmark's Gaussian fits; docs/methods.md lists where it
departs from the original.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from texmorph import MethodSpec, TexmorphError

__all__ = ["MorphFlowConfig", "MORPHFLOW", "check_transport_fields"]


def check_transport_fields(cfg: Any, method: str) -> None:
    """The transport's fields (support, neighbours, blur, scaling, colour_weight, min_opacity) of a config
    that solves morphflow's transport: morphflow's own and semmorph3d-no-mesh's."""
    if cfg.support < 16 or cfg.neighbours < 1:
        raise TexmorphError(f"{method}: need support >= 16 and neighbours >= 1, got {cfg.support}, {cfg.neighbours}")
    if cfg.blur <= 0 or not 0.0 < cfg.scaling < 1.0 or cfg.colour_weight < 0:
        raise TexmorphError(
            f"{method}: need blur > 0, 0 < scaling < 1 and colour_weight >= 0, got "
            f"{cfg.blur}, {cfg.scaling}, {cfg.colour_weight}"
        )
    if not 0.0 <= cfg.min_opacity < 1.0:
        raise TexmorphError(f"{method}: min_opacity must be in [0, 1), got {cfg.min_opacity}")


@dataclass(frozen=True)
class MorphFlowConfig:
    fit_preset: str = "default"  # Gaussian fits of A and B (texmorph_gaussians.fitting.PRESETS), cached per object
    support: int = 4096  # Gaussians per side the transport is solved between (a seeded, mass-weighted pick)
    blur: float = 0.02  # geomloss's blur: the entropic scale in object units (epsilon = blur^2)
    scaling: float = 0.9  # geomloss's epsilon-scaling ratio (closer to 1: more Sinkhorn iterations, more exact)
    colour_weight: float = 0.25  # weight of colour (RGB in [0, 1]) against position in the transport cost
    min_opacity: float = 0.05  # Gaussians fainter than this carry no mass (they still follow the flow)
    neighbours: int = 4  # support points whose flow each other Gaussian follows (inverse-distance weights)
    handover_start: float = 0.0  # B's Gaussians fade in (and A's out) with a smoothstep over [start, end] of t
    handover_end: float = 1.0
    seed: int = 0  # seeds the support pick

    def __post_init__(self) -> None:
        check_transport_fields(self, "morphflow")
        if not 0.0 <= self.handover_start < self.handover_end <= 1.0:
            raise TexmorphError(
                f"morphflow: need 0 <= handover_start < handover_end <= 1, got "
                f"{self.handover_start}, {self.handover_end}"
            )


MORPHFLOW = MethodSpec(
    id="morphflow",
    name="MorphFlow-like",
    version="1",
    description="Debiased Sinkhorn transport between the two Gaussian fits (position + colour, mass from opacity "
    "and size), dual flows, both sets rendered along their flows with opacities handed over",
    track="multiview",
    implementation="texmorph_methods.morphflow.method:MorphFlow",
    inputs=("source_views", "target_views"),
    outputs=("rgba", "geometry", "gaussians"),
    config=MorphFlowConfig,
    paper="Tsai, Sun and Chen, Multiview Regenerative Morphing with Dual Flows, ECCV 2022",
    license="Apache-2.0",
)
