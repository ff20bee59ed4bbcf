"""Mesh-bound Gaussians refined against the input views (paper Sec. 3.1, read as GaMeS / SuGaR do).

The paper binds each Gaussian to a face of the extracted mesh (Eq. 1) and then morphs the
bound Gaussians; a fit made freely (plain 3DGS) and bound afterwards keeps Gaussians far
off their faces and oriented in world space, which the morph then swings about. Here the
bound model itself is optimised on the input views for a bounded number of steps, at the
fit's resolution and with the fit's loss, in the parametrisation the morph uses:

* the face and the barycentric coordinates of each Gaussian are fixed (the binding);
* its normal offset d is free, with a penalty ``lambda (d / h)^2`` (h: the mesh's mean edge
  length), which pulls Gaussians onto the surface where the images allow it;
* its rotation is a quaternion in its face's frame (world rotation = face frame * q_local),
  so that it turns with its face when the mesh deforms;
* scales, opacity and SH colours are free.

:func:`refine_binding` returns the refined Gaussians (in the world frame, as a fit) and their
binding, which reproduces them exactly at the rest vertices (:meth:`BoundModel.gaussians`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import torch

from texmorph.errors import TexmorphError
from texmorph.types import Camera
from texmorph_gaussians.geometry.mesh import Mesh
from texmorph_gaussians.model import Gaussians

from .binding import Binding, bind, face_frames, quat_multiply, rotmat_to_quat

__all__ = ["BoundModel", "refine_binding", "offset_histogram", "REFINE_VERSION", "REFINE_FIELDS"]

#: Bumped when a change here changes what refinement produces (part of the cache key).
REFINE_VERSION = "1"
#: The config fields the refined binding depends on.
REFINE_FIELDS = ("refine_steps", "refine_offset_weight", "refine_lr_offset", "binding")


def _conj(q: torch.Tensor) -> torch.Tensor:
    return q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


@dataclass(eq=False)
class BoundModel:
    """Gaussians parametrised on a mesh: binding (face, barycentric fixed; offset d), rotation in
    the face frame, scales, opacity, SH."""

    binding: Binding
    q_local: torch.Tensor  # [N, 4] wxyz, rotation relative to the face frame at rest
    log_scales: torch.Tensor  # [N, 3]
    logit_opacities: torch.Tensor  # [N]
    sh: torch.Tensor  # [N, K, 3]

    @classmethod
    def from_gaussians(cls, g: Gaussians, mesh: Mesh, mode: str = "projection") -> "BoundModel":
        """Bind ``g`` to ``mesh`` (:func:`~.binding.bind` with ``mode``) and express its rotations in the
        face frames."""
        b = bind(mesh, g.means.detach().double().numpy(), mode)
        v = torch.as_tensor(mesh.vertices, dtype=torch.float32)
        q_face = rotmat_to_quat(face_frames(v, b.faces)[b.face])
        q = g.quats.detach() / g.quats.detach().norm(dim=1, keepdim=True).clamp_min(1e-12)
        return cls(
            b,
            quat_multiply(_conj(q_face), q),
            g.log_scales.detach().clone(),
            g.logit_opacities.detach().clone(),
            g.sh.detach().clone(),
        )

    def gaussians(self, vertices: torch.Tensor) -> Gaussians:
        """The Gaussians for mesh vertices ``[V, 3]`` (rotations carried by their faces)."""
        q_face = rotmat_to_quat(face_frames(vertices, self.binding.faces)[self.binding.face])
        return Gaussians(
            self.binding.positions(vertices),
            quat_multiply(q_face, self.q_local),
            self.log_scales,
            self.logit_opacities,
            self.sh,
        )

    def state(self) -> dict[str, torch.Tensor]:
        return {
            **self.binding.state(),
            "q_local": self.q_local,
            "log_scales": self.log_scales,
            "logit_opacities": self.logit_opacities,
            "sh": self.sh,
        }

    @classmethod
    def from_state(cls, d: dict[str, torch.Tensor]) -> "BoundModel":
        return cls(
            Binding.from_state(d),
            d["q_local"],
            d["log_scales"],
            d["logit_opacities"],
            d["sh"],
        )


def offset_histogram(
    offset: torch.Tensor, edge: float, edges_in_h: Sequence[float] = (0.1, 0.25, 0.5, 1, 2, 4)
) -> dict[str, float]:
    """Share of Gaussians by |d| / h, h the mean edge length: ``{"<0.1h": .., "0.1-0.25h": .., ..., ">4h": ..}``."""
    r = (offset.abs().double() / max(edge, 1e-12)).numpy()
    bounds = [0.0, *edges_in_h, np.inf]
    out = {}
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        key = f"<{hi:g}h" if lo == 0 else (f">{lo:g}h" if np.isinf(hi) else f"{lo:g}-{hi:g}h")
        out[key] = round(float(((r >= lo) & (r < hi)).mean()), 4)
    return out


@dataclass(frozen=True, eq=False)
class _Views:
    """The input views the refinement trains on: the fit's training split at its resolution."""

    cameras: list[Camera]
    prem: torch.Tensor  # [N, H, W, 3] premultiplied colours
    alpha: torch.Tensor  # [N, H, W]

    @classmethod
    def of(cls, cameras: Sequence[Camera], images: np.ndarray, fit_config: Any) -> "_Views":
        from texmorph_gaussians.fitting import prepare_views, split_views

        cams, imgs = prepare_views(list(cameras), np.asarray(images), fit_config.resolution)
        train, _ = split_views(len(cams), fit_config.holdout_every)
        gt = torch.as_tensor(imgs[train], dtype=torch.float32)
        return cls([cams[i] for i in train], gt[..., :3] * gt[..., 3:], gt[..., 3])

    def psnr(self, gs: Gaussians, rasterize_mode: str) -> float:
        """Mean PSNR of ``gs`` over the views, on a white background."""
        from texmorph_gaussians.fitting import psnr
        from texmorph_gaussians.rendering import render

        white = torch.ones(3)
        with torch.no_grad():
            vals = [
                psnr(
                    render(gs, c, background=white, rasterize_mode=rasterize_mode).rgb,
                    self.prem[i] + (1 - self.alpha[i])[..., None],
                )
                for i, c in enumerate(self.cameras)
            ]
        return float(np.mean(vals))


def _trainable(model: BoundModel, fit_config: Any, lr_offset: float) -> tuple[dict[str, torch.Tensor], Any]:
    """The bound model's fields as leaf tensors and their Adam optimiser (the fit's learning rates)."""
    oc = fit_config.optim
    params = {
        "offset": model.binding.offset.clone().requires_grad_(True),
        "q_local": model.q_local.clone().requires_grad_(True),
        "log_scales": model.log_scales.clone().requires_grad_(True),
        "logit_opacities": model.logit_opacities.clone().requires_grad_(True),
        "sh0": model.sh[:, :1].clone().requires_grad_(True),
        "shN": model.sh[:, 1:].clone().requires_grad_(True),
    }
    lrs = {
        "offset": lr_offset,
        "q_local": oc.lr_quats,
        "log_scales": oc.lr_scales,
        "logit_opacities": oc.lr_opacity,
        "sh0": oc.lr_sh0,
        "shN": oc.lr_shN,
    }
    opt = torch.optim.Adam([{"params": [params[k]], "lr": lrs[k]} for k in params], eps=1e-15)
    return params, opt


def _optimised(
    model: BoundModel,
    v: torch.Tensor,
    views: _Views,
    fit_config: Any,
    steps: int,
    offset_weight: float,
    lr_offset: float,
    h: float,
    seed: int,
    progress: Any,
) -> BoundModel:
    """``steps`` Adam steps of the bound model on the views (the fit's loss and learning rates, the offsets
    at ``lr_offset`` with the penalty ``offset_weight * mean((d / h)^2)``), random view order and backgrounds."""
    from texmorph_gaussians.fitting import ssim
    from texmorph_gaussians.rendering import render

    oc = fit_config.optim
    mode = fit_config.rasterize_mode
    cams, prem, alpha = views.cameras, views.prem, views.alpha
    params, opt = _trainable(model, fit_config, lr_offset)
    gen = torch.Generator().manual_seed(seed)
    b0 = model.binding
    q_face = rotmat_to_quat(face_frames(v, b0.faces)[b0.face])
    max_log_scale = float(np.log(fit_config.max_scale))
    order: list[int] = []
    for it in range(steps):
        if not order:
            order = torch.randperm(len(cams), generator=gen).tolist()
        i = order.pop()
        bg = (
            torch.rand(3, generator=gen)
            if oc.random_background
            else torch.as_tensor(fit_config.background, dtype=torch.float32)
        )
        b = b0.with_offset(params["offset"])
        gs = Gaussians(
            b.positions(v),
            quat_multiply(q_face, params["q_local"]),
            params["log_scales"],
            params["logit_opacities"],
            torch.cat([params["sh0"], params["shN"]], 1),
        )
        out = render(gs, cams[i], background=bg, rasterize_mode=mode)
        target = prem[i] + (1 - alpha[i])[..., None] * bg
        l1 = (out.rgb - target).abs().mean()
        loss = (
            (1 - oc.lambda_dssim) * l1
            + oc.lambda_dssim * (1 - ssim(out.rgb, target))
            + oc.lambda_alpha * (out.alpha - alpha[i]).abs().mean()
            + offset_weight * ((params["offset"] / h) ** 2).mean()
        )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        with torch.no_grad():
            params["log_scales"].clamp_(max=max_log_scale)
        if progress is not None and (it % 25 == 0 or it == steps - 1):
            progress(it + 1, steps, f"refine binding {it + 1}/{steps} loss {float(loss.detach()):.4f}")
    with torch.no_grad():
        q = params["q_local"] / params["q_local"].norm(dim=1, keepdim=True).clamp_min(1e-12)
        return BoundModel(
            b0.with_offset(params["offset"].detach().clone()),
            q.detach(),
            params["log_scales"].detach().clone(),
            params["logit_opacities"].detach().clone(),
            torch.cat([params["sh0"], params["shN"]], 1).detach().clone(),
        )


def refine_binding(
    g: Gaussians,
    mesh: Mesh,
    cameras: Sequence[Camera],
    images: np.ndarray,
    fit_config: Any,
    steps: int,
    offset_weight: float,
    lr_offset: float,
    seed: int = 0,
    progress: Any = None,
    mode: str = "projection",
) -> tuple[BoundModel, dict[str, Any]]:
    """Bind ``g`` to ``mesh`` and optimise the bound model on the input views (module docstring).

    ``cameras``, ``images [N, H, W, 4]``: the capture's input views (downscaled to
    ``fit_config.resolution``, the fit's training split); the loss is the fit's (L1, D-SSIM,
    alpha) over random backgrounds, plus ``offset_weight * mean((d / h)^2)``; ``mode`` that of
    :func:`~.binding.bind` (the closest-point binding's in-plane offsets stay fixed). Returns the
    model and statistics: PSNR on the views (white background) before and after, the |d|
    histograms before and after, seconds.
    """
    if steps < 0:
        raise TexmorphError(f"refine_binding: steps must be >= 0, got {steps}")
    t0 = time.perf_counter()
    model = BoundModel.from_gaussians(g, mesh, mode)
    v = torch.as_tensor(mesh.vertices, dtype=torch.float32)
    e = mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    h = float(np.linalg.norm(mesh.vertices[e[:, 0]] - mesh.vertices[e[:, 1]], axis=1).mean())
    views = _Views.of(cameras, images, fit_config)
    mode = fit_config.rasterize_mode
    stats: dict[str, Any] = {
        "mean_edge": round(h, 5),
        "gaussians": g.n,
        "steps": steps,
        "offset_hist_before": offset_histogram(model.binding.offset, h),
    }
    stats["psnr_free_fit"] = round(views.psnr(g, mode), 3)
    stats["psnr_bound_before"] = round(views.psnr(model.gaussians(v), mode), 3)
    if steps > 0:
        model = _optimised(model, v, views, fit_config, steps, offset_weight, lr_offset, h, seed, progress)
    stats["psnr_bound_after"] = round(views.psnr(model.gaussians(v), mode), 3)
    stats["offset_hist_after"] = offset_histogram(model.binding.offset, h)
    stats["seconds"] = round(time.perf_counter() - t0, 2)
    return model, stats
