"""The training loop of a fit (3DGS optimisation, CPU or gsplat).

``fit(capture, config)`` initialises Gaussians from the capture's alpha masks (visual
hull, :mod:`.init`) or at random, then optimises L1 + 0.2 D-SSIM + an alpha loss with Adam
(a learning rate per parameter, :mod:`.optim`), with 3DGS adaptive density control (clone /
split / prune, opacity reset, :mod:`.strategy`) under a hard cap on the count, the SH degree
raised over time and a clamp on the scales; resumable checkpoints on the way.
"""

from __future__ import annotations

import contextlib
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

from texmorph.types import Camera, Capture

from ..fpstate import pinned_float_state
from ..model import Gaussians, num_sh_bases
from ..rendering.frontend import RenderOutput, render, resolve_backend
from ..threads import serial_torch_ops
from .config import FIT_STAGES, FitConfig, config_hash, split_views
from .init import initial_gaussians
from .losses import fused_ssim, psnr, ssim
from .optim import GaussianAdam, OptimConfig, trainable
from .strategy import DensityStrategy
from .views import prepare_views

__all__ = ["fit", "Progress"]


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
    Deterministic for a seed on the CPU (same torch version), at any thread count: torch's
    operations run at one thread during a fit and the compiled kernels' results do not depend on
    theirs (:func:`~texmorph_gaussians.threads.serial_torch_ops`). Runs on CUDA
    through gsplat when ``config.backend`` resolves to it; returns CPU tensors either way.

    >>> g = fit(Capture.load("capture/"), PRESETS["test"])  # doctest: +SKIP
    """
    # on the CPU, torch's operations at one thread and the rasterizer's kernels at torch's count (module threads)
    serial = serial_torch_ops() if resolve_backend(config.backend) != "gsplat" else contextlib.nullcontext()
    with serial:
        return _fit(capture, config, progress, checkpoint_dir, callback, views, stage_seconds)


def _fit(
    capture: Capture,
    config: FitConfig,
    progress: bool | Progress,
    checkpoint_dir: str | os.PathLike | None,
    callback: Callable[[int, dict[str, float]], None] | None,
    views: tuple[Sequence[Camera], np.ndarray] | None,
    stage_seconds: dict[str, float] | None,
) -> Gaussians:
    """:func:`fit`'s body, in the floating-point state and thread policy ``fit`` sets."""
    cfg = config
    shown = _FitProgress(progress, cfg)
    times = stage_seconds if stage_seconds is not None else {}
    times.update(dict.fromkeys(FIT_STAGES, 0.0))
    t0 = time.perf_counter()
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    dev = torch.device("cuda" if resolve_backend(cfg.backend) == "gsplat" else "cpu")
    tv = _TrainingViews.of(capture, cfg, views, dev)
    times["views"] = time.perf_counter() - t0
    ckpt_path = Path(checkpoint_dir) / "checkpoint.pt" if checkpoint_dir is not None else None
    g, adam, strategy, start, order = _start(cfg, tv, ckpt_path, gen, dev, times, shown)
    adam.lrs = _learning_rates(cfg, start, dev)
    shown.start(start, progress)
    oc = cfg.optim
    fixed_bg = torch.tensor(cfg.background, dtype=torch.float32, device=dev)
    max_log_scale = math.log(cfg.max_scale)
    t_loop, t_ckpt = time.perf_counter(), 0.0
    for it in range(start, cfg.iterations):
        if not order:
            order = torch.randperm(len(tv.cameras), generator=gen).tolist()
        v = order.pop()
        bg = torch.rand(3, generator=gen).to(dev) if oc.random_background else fixed_bg
        deg = min(cfg.sh_degree, it // max(1, cfg.sh_increase_every))
        cam, pm, am = tv.view(v, coarse=it < cfg.coarse_steps)
        out = render(g, cam, background=bg, sh_degree=deg, backend=cfg.backend, rasterize_mode=cfg.rasterize_mode)
        strategy.step_pre_backward(out)
        gt = pm + (1 - am)[..., None] * bg
        loss = _loss(oc, out, gt, am)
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
        shown.step(step, stats, len(tv.cameras))
        if ckpt_path is not None and (step % cfg.checkpoint_every == 0 or step == cfg.iterations):
            t0 = time.perf_counter()
            _save_checkpoint(ckpt_path, _checkpoint(tv.key, step, g, adam, strategy, gen, order))
            t_ckpt += time.perf_counter() - t0
        if callback is not None:
            callback(step, stats)
    times["training"] = time.perf_counter() - t_loop - t_ckpt
    times["checkpoints"] += t_ckpt
    shown.close()
    return g.detach().to("cpu")


@dataclass(eq=False)
class _TrainingViews:
    """A fit's training views on its device: the cameras, premultiplied colours ``[N, H, W, 3]`` and
    alphas ``[N, H, W]``, their half-resolution copies for the coarse steps, and the key a
    checkpoint must match (config hash and views hash)."""

    cameras: list[Camera]
    images: np.ndarray  # [N, H, W, 4] straight alpha, what the initialisation reads
    prem: torch.Tensor
    alpha: torch.Tensor
    coarse: tuple[list[Camera], torch.Tensor, torch.Tensor] | None
    key: str

    @classmethod
    def of(
        cls, capture: Capture, cfg: FitConfig, views: tuple[Sequence[Camera], np.ndarray] | None, dev: torch.device
    ) -> "_TrainingViews":
        if views is None:
            cams_all, imgs_all = list(capture.cameras), capture.load_images()
        else:
            cams_all, imgs_all = list(views[0]), np.asarray(views[1])
        cams_all, imgs_all = prepare_views(cams_all, imgs_all, cfg.resolution)
        train, _ = split_views(len(cams_all), cfg.holdout_every)
        cams = [cams_all[i] for i in train]
        imgs = imgs_all[train]
        prem, alpha = (t.to(dev) for t in _gt_tensors(imgs))
        coarse = None
        if cfg.coarse_steps:  # the same views at half the resolution, for the first steps
            half = max(1, max(max(c.width, c.height) for c in cams) // 2)
            cams_c, imgs_c = prepare_views(cams, imgs, half)
            prem_c, alpha_c = (t.to(dev) for t in _gt_tensors(imgs_c))
            coarse = (cams_c, prem_c, alpha_c)
        key = hashlib.sha256((config_hash(cfg) + _views_hash(cams, imgs)).encode()).hexdigest()
        return cls(cams, imgs, prem, alpha, coarse, key)

    def view(self, v: int, coarse: bool) -> tuple[Camera, torch.Tensor, torch.Tensor]:
        """(camera, premultiplied colour, alpha) of training view ``v``, at half resolution if ``coarse``."""
        if coarse and self.coarse is not None:
            cams_c, prem_c, alpha_c = self.coarse
            return cams_c[v], prem_c[v], alpha_c[v]
        return self.cameras[v], self.prem[v], self.alpha[v]


def _start(
    cfg: FitConfig,
    tv: _TrainingViews,
    ckpt_path: Path | None,
    gen: torch.Generator,
    dev: torch.device,
    times: dict[str, float],
    shown: _FitProgress,
) -> tuple[Gaussians, GaussianAdam, DensityStrategy, int, list[int]]:
    """Where the training loop starts: the checkpoint of this fit if there is one (its Gaussians,
    optimiser, density statistics, random states, step and view order), else the initial Gaussians."""
    t0 = time.perf_counter()
    state = _load_checkpoint(ckpt_path, tv.key)
    times["checkpoints"] = time.perf_counter() - t0
    strategy = DensityStrategy.from_config(cfg.densify)
    if state is not None:
        g = trainable(Gaussians.from_state_dict(state["gaussians"]).to(dev))
        adam = GaussianAdam(g, {})
        adam.load_state_dict(state["adam"])
        strategy.load_state_dict({k: state[k].to(dev) for k in ("grad_acc", "count")})
        gen.set_state(state["gen"])
        torch.set_rng_state(state["torch_rng"])
        return g, adam, strategy, int(state["step"]), list(state["order"])
    t0 = time.perf_counter()
    ic = cfg.init
    g0 = initial_gaussians(ic, cfg.max_scale, cfg.sh_degree, tv.cameras, tv.images, gen, times, progress=shown.stage)
    g = trainable(g0.to(dev))
    adam = GaussianAdam(g, {})
    strategy.reset_state(g.n, dev)
    carving = times["visual_hull"] + times["stereo_carve"] + times["photo_carve"]
    times["init_gaussians"] = time.perf_counter() - t0 - carving
    return g, adam, strategy, 0, []


def _learning_rates(cfg: FitConfig, start: int, dev: torch.device) -> dict[str, Any]:
    """The optimiser's learning rate per tensor at step ``start`` (SH: one for the base colour, one for the rest)."""
    oc = cfg.optim
    lr_sh = torch.full((1, num_sh_bases(cfg.sh_degree), 1), oc.lr_shN, device=dev)
    lr_sh[0, 0, 0] = oc.lr_sh0
    return {
        "means": _lr_means(cfg, start),
        "quats": oc.lr_quats,
        "log_scales": oc.lr_scales,
        "logit_opacities": oc.lr_opacity,
        "sh": lr_sh,
    }


def _loss(oc: OptimConfig, out: RenderOutput, gt: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """What a step minimises: ``(1 - l) L1 + l (1 - SSIM)`` of the colour and ``lambda_alpha`` L1 of the alpha
    (SSIM compiled on the CPU, :func:`.losses.fused_ssim`; its PyTorch twin elsewhere)."""
    l1 = (out.rgb - gt).abs().mean()
    s = fused_ssim(out.rgb, gt) if out.rgb.device.type == "cpu" else ssim(out.rgb, gt)
    return (1 - oc.lambda_dssim) * l1 + oc.lambda_dssim * (1 - s) + oc.lambda_alpha * (out.alpha - alpha).abs().mean()


def _checkpoint(
    key: str,
    step: int,
    g: Gaussians,
    adam: GaussianAdam,
    strategy: DensityStrategy,
    gen: torch.Generator,
    order: list[int],
) -> dict[str, Any]:
    """Everything a resumed fit needs to continue bit for bit (plain tensors, numbers and lists)."""
    return {
        "key": key,
        "step": step,
        "gaussians": g.state_dict(),
        "adam": adam.state_dict(),
        **strategy.state_dict(),
        "gen": gen.get_state(),
        "torch_rng": torch.get_rng_state(),
        "order": list(order),
    }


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
