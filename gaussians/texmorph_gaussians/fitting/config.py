"""What a fit depends on: ``FitConfig`` (composed of the initialisation's, the optimisation's and
the density control's configs), the presets, and the hashes that key the cache (config and capture).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from typing import Any

from texmorph.errors import UnknownIdError
from texmorph.hashing import capture_sha256
from texmorph.types import Capture

from ..errors import GaussianError
from ..model import num_sh_bases
from ..rendering.frontend import RASTERIZE_MODES
from .init import InitConfig
from .optim import OptimConfig
from .strategy import DensifyConfig

__all__ = [
    "FitConfig",
    "PRESETS",
    "preset",
    "scaled",
    "config_hash",
    "capture_hash",
    "split_views",
    "FIT_VERSION",
    "FIT_STAGES",
]

#: Bumped when a change to the fitting code changes its results (part of the cache key).
#: 6: the tile rasterizer (compositing in float64) and OpenCV's box filter in the stereo
#: initialisation; the same method as 5, but the fits differ from 5's in the rounding.
#: 7: the compiled projection (float64 per Gaussian, :mod:`texmorph_gaussians.rendering.fused`) and float64 footprint
#: boxes; the same method, the rounding differs again. The config is composed (its JSON
#: nests ``init``, ``optim`` and ``densify``), so the config hashes changed too.
#: 8: the plane sweep's cost volume compiled (float64, only where the hull is) and
#: ``FitConfig.coarse_steps``; the same stereo, the rounding differs.
#: 9: a step's SSIM and its gradient in float64 (:func:`.losses.fused_ssim`), Adam compiled
#: (:mod:`.fused`), and torch's operations at one thread during the steps (:mod:`..threads`):
#: the same method, the rounding differs, and a fit no longer depends on the thread count.
FIT_VERSION = "9"

#: the stages whose seconds ``fit`` reports (``stage_seconds``): loading, downscaling and hashing
#: the training views; the initialisation's visual hull, stereo carving, photo carving and the
#: rest of it (sampling, colours, scales); the optimisation steps; reading and writing checkpoints
FIT_STAGES = ("views", "visual_hull", "stereo_carve", "photo_carve", "init_gaussians", "training", "checkpoints")


@dataclass(frozen=True)
class FitConfig:
    """Everything a fit depends on (its hash is part of the cache key), composed of the
    initialisation's, the optimisation's and the density control's configs.

    >>> cfg = FitConfig(iterations=500, densify=DensifyConfig(max_gaussians=8000))
    >>> cfg.init.kind, cfg.optim.lambda_dssim, cfg.densify.max_gaussians
    ('hull', 0.2, 8000)
    """

    name: str = "custom"  # preset name, for reports
    resolution: int = 128  # train and evaluate with the longer image side downscaled to this (0: native)
    iterations: int = 2000  # optimisation steps, one view each
    coarse_steps: int = 0  # the first this many steps train on the views at half the resolution (coarse to fine)
    seed: int = 0  # seeds torch (initialisation, view order, backgrounds, splits)
    sh_degree: int = 1  # final SH degree (0..3)
    sh_increase_every: int = 600  # raise the active SH degree by one every this many steps
    max_scale: float = 0.05  # scale clamp (world units) at the start and every step, bounds footprints and pairs
    holdout_every: int = 0  # hold out views i with i % k == 0 for evaluation (0: train on all)
    checkpoint_every: int = 250  # write a resumable checkpoint every this many steps (with checkpoint_dir)
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)  # evaluation background (the split's)
    backend: str = "auto"  # render back end: auto | cpu | gsplat
    rasterize_mode: str = "antialiased"  # antialiased (Mip-Splatting's 2D filter) | classic (3DGS); render the
    # fitted Gaussians in the same mode (docs/gaussians.md)
    init: InitConfig = InitConfig()  # where the fit starts (module init)
    optim: OptimConfig = OptimConfig()  # loss weights and learning rates (module optim)
    densify: DensifyConfig = DensifyConfig()  # adaptive density control (module strategy)

    def __post_init__(self) -> None:
        num_sh_bases(self.sh_degree)
        if self.rasterize_mode not in RASTERIZE_MODES:
            raise GaussianError(
                f"FitConfig.rasterize_mode must be one of {', '.join(RASTERIZE_MODES)}, got {self.rasterize_mode!r}"
            )
        if self.iterations < 0 or self.coarse_steps < 0:
            raise GaussianError(
                f"FitConfig.iterations and coarse_steps must be >= 0, got {self.iterations} and {self.coarse_steps}"
            )
        for name, kind in (("init", InitConfig), ("optim", OptimConfig), ("densify", DensifyConfig)):
            if not isinstance(getattr(self, name), kind):
                raise GaussianError(f"FitConfig.{name} must be a {kind.__name__}, got {getattr(self, name)!r}")

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def scaled(config: FitConfig, iterations: int) -> FitConfig:
    """``config`` with ``iterations`` steps and its schedule scaled by the same factor: the coarse
    steps, the SH increases, the densification window and interval and the opacity resets (each
    rounded, the intervals to at least 1); the position learning rate's decay already follows the
    step count.

    >>> c = scaled(FitConfig(iterations=2000, densify=DensifyConfig(opacity_reset_every=500)), 1000)
    >>> c.iterations, c.sh_increase_every, c.densify.densify_until, c.densify.opacity_reset_every
    (1000, 300, 700, 250)
    """
    if iterations < 1:
        raise GaussianError(f"scaled: iterations must be >= 1, got {iterations}")
    f = iterations / max(1, config.iterations)
    d = config.densify

    def every(k: int) -> int:  # an interval: 0 stays off
        return max(1, round(k * f)) if k else 0

    return dataclasses.replace(
        config,
        iterations=iterations,
        coarse_steps=round(config.coarse_steps * f),
        sh_increase_every=every(config.sh_increase_every),
        densify=dataclasses.replace(
            d,
            densify_from=round(d.densify_from * f),
            densify_until=round(d.densify_until * f),
            densify_every=every(d.densify_every),
            opacity_reset_every=every(d.opacity_reset_every),
        ),
    )


PRESETS: dict[str, FitConfig] = {
    # CI: 64 px, a few hundred steps, under a minute on 2 CPU cores
    "test": FitConfig(
        name="test",
        resolution=64,
        iterations=300,
        sh_degree=0,
        max_scale=0.08,
        checkpoint_every=100,
        init=InitConfig(points=2000, stereo_planes=64),
        optim=OptimConfig(lr_means=3e-3, lr_means_final=1e-4),
        densify=DensifyConfig(densify_from=100, densify_until=250, densify_every=50, max_gaussians=6000),
    ),
    # the benchmark's own fits: 128 px, at most 10 minutes per object on 2 CPU cores (shorter
    # schedules, fitting.scaled, lose more than 0.3 dB on some object: benchmarks/logs/fit-schedule-2026-12-21.md)
    "default": FitConfig(name="default", densify=DensifyConfig(opacity_reset_every=500)),
    # GPU (gsplat): native resolution, the 3DGS schedule
    "quality": FitConfig(
        name="quality",
        resolution=0,
        iterations=30_000,
        sh_degree=3,
        sh_increase_every=1000,
        max_scale=0.1,
        checkpoint_every=2000,
        init=InitConfig(points=20_000),
        optim=OptimConfig(lr_means=1.6e-4, lr_means_final=1.6e-6),
        densify=DensifyConfig(
            densify_from=500, densify_until=15_000, densify_every=100, max_gaussians=1_000_000, opacity_reset_every=3000
        ),
    ),
}


def preset(name: str) -> FitConfig:
    if name not in PRESETS:
        raise UnknownIdError("fit preset", name, PRESETS)
    return PRESETS[name]


def config_hash(config: FitConfig) -> str:
    doc = {"fit_version": FIT_VERSION, "config": config.to_json()}
    doc["config"].pop("checkpoint_every", None)  # does not change the result
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def capture_hash(capture: Capture) -> str:
    """The capture's content identity (:func:`texmorph.hashing.capture_sha256`: its transforms
    files and images), part of a cached fit's key."""
    return capture_sha256(capture)


def split_views(n: int, holdout_every: int) -> tuple[list[int], list[int]]:
    """(train, held-out) view indices: every ``holdout_every``-th view (0, k, 2k, ...) is held out."""
    if holdout_every <= 0:
        return list(range(n)), []
    held = [i for i in range(n) if i % holdout_every == 0]
    train = [i for i in range(n) if i % holdout_every != 0]
    if not train:
        raise GaussianError(f"holdout_every={holdout_every} leaves no training view out of {n}")
    return train, held
