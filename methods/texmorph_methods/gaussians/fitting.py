"""Fit 3D Gaussians to a multi-view capture (3DGS optimisation, CPU or gsplat).

``fit(capture, config)`` initialises Gaussians from the capture's alpha masks (visual
hull, :mod:`.init`) or at random, then optimises L1 + 0.2 D-SSIM + an alpha loss with Adam
(a learning rate per parameter, :mod:`.optim`), with 3DGS adaptive density control (clone /
split / prune, opacity reset, :mod:`.strategy`) under a hard cap on the count, the SH degree
raised over time and a clamp on the scales. ``fit_cached`` (:mod:`.cache`) stores the result
per capture content hash and config hash; ``fit_and_evaluate`` (:mod:`.evaluation`) reports
PSNR / SSIM on views never trained on. This module keeps the configs, the views and ``fit``;
the others' public names are importable from here too.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from texmorph.errors import TexmorphError, UnknownIdError
from texmorph.hashing import capture_sha256
from texmorph.types import Camera, Capture

from .fpstate import pinned_float_state
from .init import STEREO_MAX_SIDE, InitConfig, hull_points, photo_carve, stereo_carve, visual_hull
from .losses import psnr, ssim
from .model import Gaussians, num_sh_bases
from .optim import OptimConfig, GaussianAdam, trainable
from .render import render
from .strategy import DensifyConfig, DensityStrategy
from .views import prepare_views

__all__ = [
    "FitConfig",
    "InitConfig",
    "OptimConfig",
    "DensifyConfig",
    "PRESETS",
    "preset",
    "fit",
    "fit_cached",
    "fit_and_evaluate",
    "evaluate",
    "FitReport",
    "EvalResult",
    "capture_hash",
    "config_hash",
    "prepare_views",
    "hull_points",
    "visual_hull",
    "photo_carve",
    "stereo_carve",
    "split_views",
    "STEREO_MAX_SIDE",
    "FIT_VERSION",
    "FIT_STAGES",
]

#: Bumped when a change to the fitting code changes its results (part of the cache key).
#: 6: the tile rasterizer (compositing in float64) and OpenCV's box filter in the stereo
#: initialisation; the same method as 5, but the fits differ from 5's in the rounding.
#: 7: the compiled projection (float64 per Gaussian, :mod:`.fused`) and float64 footprint
#: boxes; the same method, the rounding differs again. The config is composed (its JSON
#: nests ``init``, ``optim`` and ``densify``), so the config hashes changed too.
#: 8: the plane sweep's cost volume compiled (float64, only where the hull is) and
#: ``FitConfig.coarse_steps``; the same stereo, the rounding differs.
FIT_VERSION = "8"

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
        from .render import RASTERIZE_MODES

        if self.rasterize_mode not in RASTERIZE_MODES:
            raise TexmorphError(
                f"FitConfig.rasterize_mode must be one of {', '.join(RASTERIZE_MODES)}, got {self.rasterize_mode!r}"
            )
        if self.iterations < 0 or self.coarse_steps < 0:
            raise TexmorphError(
                f"FitConfig.iterations and coarse_steps must be >= 0, got {self.iterations} and {self.coarse_steps}"
            )
        for name, kind in (("init", InitConfig), ("optim", OptimConfig), ("densify", DensifyConfig)):
            if not isinstance(getattr(self, name), kind):
                raise TexmorphError(f"FitConfig.{name} must be a {kind.__name__}, got {getattr(self, name)!r}")

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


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
    # the benchmark's own fits: 128 px, at most 10 minutes per object on 2 CPU cores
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


# --- data ---------------------------------------------------------------------------


def _initial_gaussians(
    cfg: FitConfig,
    cameras: Sequence[Camera],
    images: np.ndarray,
    gen: torch.Generator,
    stage_seconds: dict[str, float] | None = None,
    progress: Callable[[str], None] | None = None,
) -> Gaussians:
    """The Gaussians a fit starts from: isotropic, at the hull points or at random in the unit
    ball, scaled by the distance to their 3 nearest neighbours (``stage_seconds``, ``progress``:
    as :func:`hull_points`)."""
    ic = cfg.init
    if ic.kind == "hull":
        pts, cols = hull_points(
            cameras,
            images,
            ic.points,
            ic.hull_grid,
            gen,
            ic.hull_volume,
            ic.carve_tau,
            ic.stereo_planes,
            ic.stereo_patch_in_mask,
            stage_seconds,
            progress,
        )
    else:
        d = torch.randn(ic.points, 3, generator=gen, dtype=torch.float64)
        r = torch.rand(ic.points, 1, generator=gen, dtype=torch.float64) ** (1 / 3)
        pts = (d / d.norm(dim=1, keepdim=True) * r).numpy()
        cols = torch.rand(ic.points, 3, generator=gen, dtype=torch.float64).numpy()
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(pts).query(pts, k=4)
    scale = np.sqrt(np.mean(dist[:, 1:] ** 2, axis=1))
    scale = np.clip(scale, 1e-4, cfg.max_scale)
    g = Gaussians.from_points(
        torch.as_tensor(pts, dtype=torch.float32),
        torch.as_tensor(cols, dtype=torch.float32),
        torch.as_tensor(scale, dtype=torch.float32),
        opacity=ic.opacity,
        sh_degree=cfg.sh_degree,
    )
    return g


def split_views(n: int, holdout_every: int) -> tuple[list[int], list[int]]:
    """(train, held-out) view indices: every ``holdout_every``-th view (0, k, 2k, ...) is held out."""
    if holdout_every <= 0:
        return list(range(n)), []
    held = [i for i in range(n) if i % holdout_every == 0]
    train = [i for i in range(n) if i % holdout_every != 0]
    if not train:
        raise TexmorphError(f"holdout_every={holdout_every} leaves no training view out of {n}")
    return train, held


# --- fitting --------------------------------------------------------------------------


def _gt_tensors(images: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    t = torch.as_tensor(images, dtype=torch.float32)
    a = t[..., 3]
    return t[..., :3] * a[..., None], a  # premultiplied colour, alpha


def _lr_means(cfg: FitConfig, it: int) -> float:
    f = min(1.0, it / max(1, cfg.iterations))
    return math.exp((1 - f) * math.log(cfg.optim.lr_means) + f * math.log(cfg.optim.lr_means_final))


#: ``progress(done, total, message)``, the form of progress texmorph's methods, builders and runner
#: pass around; ``fit`` reports its initialisation's stages and its steps through one
Progress = Callable[[int, int, str], None]


class _FitProgress:
    """What a fit shows while it runs: a tqdm bar (``progress=True``), messages to a
    :data:`Progress` callable (the stages of the initialisation, then every
    ``iterations / 200``-th step with its PSNR and count), or nothing."""

    def __init__(self, progress: bool | Progress, cfg: FitConfig):
        self.fn = progress if callable(progress) else None
        self.total = cfg.iterations
        self.every = max(1, cfg.iterations // 200)
        self.bar = None
        self.psnr: list[float] = []
        self.desc = f"fit[{cfg.name}]"

    def stage(self, msg: str) -> None:
        if self.fn is not None:
            self.fn(0, self.total, msg)

    def start(self, step: int, progress: bool | Progress) -> None:
        if progress is True:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.total, initial=step, desc=self.desc, unit="step", dynamic_ncols=True)

    def step(self, step: int, stats: dict[str, float], n_views: int) -> None:
        self.psnr = (self.psnr + [stats["psnr"]])[-n_views:]  # the mean over the last pass over the views
        if self.bar is not None:
            self.bar.set_postfix(loss=f"{stats['loss']:.4f}", psnr=f"{stats['psnr']:.2f}", n=stats["n"], refresh=False)
            self.bar.update(1)
        if self.fn is not None and (step % self.every == 0 or step == self.total):
            self.fn(
                step,
                self.total,
                f"step {step}/{self.total}, PSNR {np.mean(self.psnr):.2f} dB, {int(stats['n'])} Gaussians",
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@pinned_float_state(flush_denormal=False)  # the same bits whatever ran before in the process (module fpstate)
def fit(
    capture: Capture,
    config: FitConfig,
    progress: bool | Progress = True,
    checkpoint_dir: str | os.PathLike | None = None,
    callback: Callable[[int, dict[str, float]], None] | None = None,
    views: tuple[Sequence[Camera], np.ndarray] | None = None,
    stage_seconds: dict[str, float] | None = None,
) -> Gaussians:
    """Fit Gaussians to ``capture`` (its training views: all but the held-out ones).

    ``progress``: ``True``, a tqdm bar with loss, PSNR and count; a callable
    ``progress(done, total, message)`` (:data:`Progress`) hears of the initialisation's
    stages (visual hull, each view's stereo sweep, the carving passes) and of every
    ``iterations / 200``-th step (``"step 120/2000, PSNR 24.31 dB, 7512 Gaussians"``: the
    training views' PSNR averaged over the last pass over them). ``checkpoint_dir``: resumable
    checkpoints are written there every ``config.checkpoint_every`` steps and a fit
    restarts from the last one (same capture and config). ``callback(step, stats)`` runs
    after every step. ``views`` replaces the capture's (cameras, images) if given.
    ``stage_seconds``, if given, gets the seconds of each of :data:`FIT_STAGES` (0 for a stage
    that did not run, e.g. the initialisation of a resumed fit); timing changes nothing else.
    Deterministic for a seed on the CPU (same torch version and thread count). Runs on CUDA
    through gsplat when ``config.backend`` resolves to it; returns CPU tensors either way.

    >>> g = fit(Capture.load("capture/"), PRESETS["test"])  # doctest: +SKIP
    """
    cfg = config
    shown = _FitProgress(progress, cfg)
    times = stage_seconds if stage_seconds is not None else {}
    times.update(dict.fromkeys(FIT_STAGES, 0.0))
    t0 = time.perf_counter()
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    if views is None:
        cams_all, imgs_all = list(capture.cameras), capture.load_images()
    else:
        cams_all, imgs_all = list(views[0]), np.asarray(views[1])
    cams_all, imgs_all = prepare_views(cams_all, imgs_all, cfg.resolution)
    train, _ = split_views(len(cams_all), cfg.holdout_every)
    cams = [cams_all[i] for i in train]
    imgs = imgs_all[train]
    from .render import resolve_backend

    dev = torch.device("cuda" if resolve_backend(cfg.backend) == "gsplat" else "cpu")
    prem, alpha = (t.to(dev) for t in _gt_tensors(imgs))
    if cfg.coarse_steps:  # the same views at half the resolution, for the first steps
        half = max(1, max(max(c.width, c.height) for c in cams) // 2)
        cams_c, imgs_c = prepare_views(cams, imgs, half)
        prem_c, alpha_c = (t.to(dev) for t in _gt_tensors(imgs_c))
    key = hashlib.sha256((config_hash(cfg) + _views_hash(cams, imgs)).encode()).hexdigest()
    times["views"] = time.perf_counter() - t0

    ckpt_path = Path(checkpoint_dir) / "checkpoint.pt" if checkpoint_dir is not None else None
    start = 0
    order: list[int] = []
    t0 = time.perf_counter()
    state = _load_checkpoint(ckpt_path, key)
    times["checkpoints"] = time.perf_counter() - t0
    strategy = DensityStrategy.from_config(cfg.densify)
    if state is not None:
        g = trainable(Gaussians.from_state_dict(state["gaussians"]).to(dev))
        adam = GaussianAdam(g, {})
        adam.load_state_dict(state["adam"])
        strategy.load_state_dict({k: state[k].to(dev) for k in ("grad_acc", "count")})
        gen.set_state(state["gen"])
        torch.set_rng_state(state["torch_rng"])
        start, order = int(state["step"]), list(state["order"])
    else:
        t0 = time.perf_counter()
        g = trainable(_initial_gaussians(cfg, cams, imgs, gen, times, progress=shown.stage).to(dev))
        adam = GaussianAdam(g, {})
        strategy.reset_state(g.n, dev)
        times["init_gaussians"] = (
            time.perf_counter() - t0 - times["visual_hull"] - times["stereo_carve"] - times["photo_carve"]
        )
    k = num_sh_bases(cfg.sh_degree)
    oc = cfg.optim
    lr_sh = torch.full((1, k, 1), oc.lr_shN, device=dev)
    lr_sh[0, 0, 0] = oc.lr_sh0
    adam.lrs = {
        "means": _lr_means(cfg, start),
        "quats": oc.lr_quats,
        "log_scales": oc.lr_scales,
        "logit_opacities": oc.lr_opacity,
        "sh": lr_sh,
    }
    shown.start(start, progress)
    fixed_bg = torch.tensor(cfg.background, dtype=torch.float32, device=dev)
    max_log_scale = math.log(cfg.max_scale)
    t_loop, t_ckpt = time.perf_counter(), 0.0
    for it in range(start, cfg.iterations):
        if not order:
            order = torch.randperm(len(cams), generator=gen).tolist()
        v = order.pop()
        bg = torch.rand(3, generator=gen).to(dev) if oc.random_background else fixed_bg
        deg = min(cfg.sh_degree, it // max(1, cfg.sh_increase_every))
        cam, pm, am = (cams_c[v], prem_c[v], alpha_c[v]) if it < cfg.coarse_steps else (cams[v], prem[v], alpha[v])
        out = render(g, cam, background=bg, sh_degree=deg, backend=cfg.backend, rasterize_mode=cfg.rasterize_mode)
        strategy.step_pre_backward(out)
        gt = pm + (1 - am)[..., None] * bg
        l1 = (out.rgb - gt).abs().mean()
        loss = (
            (1 - oc.lambda_dssim) * l1
            + oc.lambda_dssim * (1 - ssim(out.rgb, gt))
            + oc.lambda_alpha * (out.alpha - am).abs().mean()
        )
        loss.backward()
        strategy.step_post_backward(out, cam)
        with torch.no_grad():
            adam.lrs["means"] = _lr_means(cfg, it)
            adam.step(g)
            g.log_scales.clamp_(max=max_log_scale)
        step = it + 1
        stats = {"loss": float(loss.detach()), "psnr": psnr(out.rgb, gt), "n": g.n, "pairs": out.n_pairs}
        g, dstats = strategy.step_post_optimizer(g, adam, step, gen)
        stats.update(dstats)
        shown.step(step, stats, len(cams))
        if ckpt_path is not None and (step % cfg.checkpoint_every == 0 or step == cfg.iterations):
            t0 = time.perf_counter()
            _save_checkpoint(
                ckpt_path,
                {
                    "key": key,
                    "step": step,
                    "gaussians": g.state_dict(),
                    "adam": adam.state_dict(),
                    **strategy.state_dict(),
                    "gen": gen.get_state(),
                    "torch_rng": torch.get_rng_state(),
                    "order": list(order),
                },
            )
            t_ckpt += time.perf_counter() - t0
        if callback is not None:
            callback(step, stats)
    times["training"] = time.perf_counter() - t_loop - t_ckpt
    times["checkpoints"] += t_ckpt
    shown.close()
    return g.detach().to("cpu")


def _views_hash(cams: Sequence[Camera], imgs: np.ndarray) -> str:
    h = hashlib.sha256()
    for c in cams:
        h.update(json.dumps(c.to_json(), sort_keys=True).encode())
    h.update(np.ascontiguousarray(imgs, dtype=np.float32).tobytes())
    return h.hexdigest()


def _save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def _load_checkpoint(path: Path | None, key: str) -> dict[str, Any] | None:
    if path is None or not path.is_file():
        return None
    state = torch.load(path, weights_only=False)
    if state.get("key") != key:  # another capture or config: start afresh
        return None
    return state


#: the public names of the cache and the evaluation, importable from here as they always were
#: (lazily: those modules import this one)
_ELSEWHERE = {
    "default_cache_dir": "cache",
    "fit_cached": "cache",
    "cache_path": "cache",
    "ply_comments_for": "cache",
    "evaluate": "evaluation",
    "EvalResult": "evaluation",
    "fit_and_evaluate": "evaluation",
    "FitReport": "evaluation",
}


def __getattr__(name: str) -> Any:
    if name in _ELSEWHERE:
        import importlib

        return getattr(importlib.import_module(f".{_ELSEWHERE[name]}", __package__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
