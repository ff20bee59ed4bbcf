"""Scores of a fit on views never trained on: ``evaluate`` renders Gaussians and reports PSNR
/ SSIM against straight-alpha images; ``fit_and_evaluate`` fits (through the cache if asked)
and scores on held-out views or a separate set.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import torch

from texmorph.imageops import over_background, psnr
from texmorph.types import Camera, Capture

from ..errors import GaussianError
from ..model import Gaussians
from ..rendering.frontend import render, resolve_backend
from . import train as training
from .cache import fit_cached_with_hit
from .config import FitConfig, split_views
from .views import prepare_views

__all__ = ["evaluate", "EvalResult", "fit_and_evaluate", "FitReport"]


@dataclass(frozen=True, eq=False)
class EvalResult:
    psnr: float  # mean over views, dB, RGB over the background
    ssim: float  # mean over views (skimage, Gaussian window 11, sigma 1.5)
    per_view: tuple[tuple[float, float], ...]  # (psnr, ssim) per view
    renders: np.ndarray  # [N, H, W, 3] renders over the background
    truth: np.ndarray  # [N, H, W, 3] ground truth over the background


@torch.no_grad()
def evaluate(
    gaussians: Gaussians,
    cameras: Sequence[Camera],
    images: np.ndarray,
    background: Sequence[float] = (1.0, 1.0, 1.0),
    backend: str = "auto",
    rasterize_mode: str = "antialiased",
) -> EvalResult:
    """PSNR / SSIM of renders against straight-alpha ``images`` ``[N, H, W, 4]`` composited over
    ``background`` (the cameras must match the images' sizes)."""
    from skimage.metrics import structural_similarity

    images = np.asarray(images, dtype=np.float32)
    if images.ndim != 4 or images.shape[0] != len(cameras) or images.shape[-1] != 4:
        raise GaussianError(
            f"evaluate: need images [N, H, W, 4] for N = {len(cameras)} cameras, got {list(images.shape)}"
        )
    bg = np.asarray(background, dtype=np.float32)
    if resolve_backend(backend) == "gsplat":
        gaussians = gaussians.to("cuda")
    dev = gaussians.device
    renders, truth, per = [], [], []
    for cam, img in zip(cameras, images):
        out = render(
            gaussians, cam, background=torch.as_tensor(bg, device=dev), backend=backend, rasterize_mode=rasterize_mode
        )
        r = out.rgb.clamp(0, 1).cpu().numpy().astype(np.float64)
        t = over_background(img, bg)
        p = psnr(r, t)
        s = float(
            structural_similarity(
                r, t, channel_axis=-1, data_range=1.0, gaussian_weights=True, sigma=1.5, use_sample_covariance=False
            )
        )
        renders.append(r.astype(np.float32))
        truth.append(t.astype(np.float32))
        per.append((p, s))
    return EvalResult(
        float(np.mean([p for p, _ in per])),
        float(np.mean([s for _, s in per])),
        tuple(per),
        np.stack(renders),
        np.stack(truth),
    )


@dataclass(frozen=True, eq=False)
class FitReport:
    gaussians: Gaussians
    eval: EvalResult | None  # on held-out views (None if there are none)
    seconds: float  # wall time of the fit (0 on a cache hit)
    eval_source: str  # "holdout every k-th view" or "separate eval views"
    n_train: int
    n_eval: int
    extra: dict[str, Any] = field(default_factory=dict)
    #: seconds per stage of this call: the fit's (config.FIT_STAGES) and ``cache_write`` when it
    #: fitted, ``cache_read`` on a cache hit, ``evaluation`` (preparing and scoring the views) always
    stage_seconds: dict[str, float] = field(default_factory=dict)


def fit_and_evaluate(
    capture: Capture,
    config: FitConfig,
    eval_views: tuple[Sequence[Camera], np.ndarray] | Capture | None = None,
    progress: bool | training.Progress = True,
    checkpoint_dir: str | os.PathLike | None = None,
    cache_dir: str | os.PathLike | None = None,
) -> FitReport:
    """Fit and score on views never trained on.

    With ``eval_views`` (a Capture, or (cameras, straight-alpha images)), train on all the
    capture's views and evaluate on those; otherwise hold out every
    ``config.holdout_every``-th view (8 if the config says 0). With ``cache_dir`` the fit
    goes through :func:`fit_cached` (``seconds`` is then 0 on a cache hit).
    """
    stages: dict[str, float] = {}
    t0 = time.perf_counter()
    if eval_views is None:
        cfg = config if config.holdout_every > 0 else dataclasses.replace(config, holdout_every=8)
        cams_all, imgs_all = prepare_views(list(capture.cameras), capture.load_images(), cfg.resolution)
        train, held = split_views(len(cams_all), cfg.holdout_every)
        ev_c, ev_i = [cams_all[i] for i in held], imgs_all[held]
        source = f"every {cfg.holdout_every}th input view held out"
    else:
        cfg = dataclasses.replace(config, holdout_every=0)
        if isinstance(eval_views, Capture):
            ev_c, ev_i = list(eval_views.cameras), eval_views.load_images()
        else:
            ev_c, ev_i = list(eval_views[0]), np.asarray(eval_views[1])
        ev_c, ev_i = prepare_views(ev_c, ev_i, cfg.resolution)
        train, held = list(range(len(capture))), list(range(len(ev_c)))
        source = "separate evaluation views"
    t_views = time.perf_counter() - t0
    t0 = time.perf_counter()
    if cache_dir is not None:
        g, hit = fit_cached_with_hit(capture, cfg, cache_dir, progress, stages)
    else:
        g = training.fit(capture, cfg, progress=progress, checkpoint_dir=checkpoint_dir, stage_seconds=stages)
        hit = False
    seconds = 0.0 if hit else time.perf_counter() - t0
    t0 = time.perf_counter()
    ev = evaluate(g, ev_c, ev_i, cfg.background, cfg.backend, cfg.rasterize_mode) if ev_c else None
    stages["evaluation"] = t_views + time.perf_counter() - t0
    return FitReport(g, ev, seconds, source, len(train), len(held), stage_seconds=stages)
