"""The optimiser of a fit: Adam over the Gaussians' tensors, with a learning rate per tensor
and moments that follow the density control's clone / split / prune (:mod:`.strategy`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..model import Gaussians

__all__ = ["OptimConfig", "GaussianAdam", "trainable"]


@dataclass(frozen=True)
class OptimConfig:
    """What a training step minimises, and how fast each tensor moves (``FitConfig.optim``)."""

    lr_means: float = 1.6e-3  # position learning rate at the start (world units; objects fit the unit sphere)
    lr_means_final: float = 1.6e-5  # ... decayed exponentially to this at the last step
    lr_sh0: float = 2.5e-3  # degree-0 SH (base colour)
    lr_shN: float = 2.5e-3 / 20  # higher SH degrees
    lr_opacity: float = 5e-2  # logit opacity
    lr_scales: float = 5e-3  # log scales
    lr_quats: float = 1e-3  # quaternions
    lambda_dssim: float = 0.2  # loss = (1 - l) L1 + l (1 - SSIM) + lambda_alpha L1(alpha)
    lambda_alpha: float = 0.1  # weight of the L1 loss between rendered and captured alpha
    random_background: bool = True  # composite each training view over a random colour (learns clean alpha)


class GaussianAdam:
    """Adam over the Gaussians' tensors, with a learning rate per tensor (SH: per degree) and
    state that follows clone / split / prune (new Gaussians start with zero moments)."""

    def __init__(self, g: Gaussians, lrs: dict[str, Any], betas=(0.9, 0.999), eps: float = 1e-15):
        self.lrs, self.betas, self.eps = lrs, betas, eps
        self.m = {k: torch.zeros_like(t) for k, t in zip(Gaussians.FIELDS, g.tensors())}
        self.v = {k: torch.zeros_like(t) for k, t in zip(Gaussians.FIELDS, g.tensors())}
        self.step_count = 0

    @torch.no_grad()
    def step(self, g: Gaussians) -> None:
        """One Adam update of every tensor of ``g`` that has a gradient (then cleared): compiled
        (:func:`.fused.adam_kernel`) for contiguous float32 CPU tensors, else the PyTorch
        operations of :meth:`step_reference`, its twin."""
        self._step(g, fused=True)

    @torch.no_grad()
    def step_reference(self, g: Gaussians) -> None:
        """:meth:`step` in PyTorch operations (any device and dtype; the compiled step's twin)."""
        self._step(g, fused=False)

    def _step(self, g: Gaussians, fused: bool) -> None:
        self.step_count += 1
        b1, b2 = self.betas
        bc1, bc2 = 1 - b1**self.step_count, 1 - b2**self.step_count
        for k in Gaussians.FIELDS:
            p = getattr(g, k)
            if p.grad is None:
                continue
            m, v, lr = self.m[k], self.v[k], self.lrs[k]
            ts = (p, p.grad, m, v)
            if fused and all(t.device.type == "cpu" and t.dtype == torch.float32 and t.is_contiguous() for t in ts):
                from .fused import adam_kernel

                if isinstance(lr, torch.Tensor):  # one rate per SH coefficient ([1, K, 1]): its pattern along a row
                    lr_row = torch.broadcast_to(lr, (1, *p.shape[1:])).reshape(-1).float().contiguous().numpy()
                else:
                    lr_row = np.array([lr], np.float32)
                adam_kernel(*(t.detach().view(-1).numpy() for t in ts), lr_row, b1, b2, bc1, bc2, self.eps)
            else:
                m.mul_(b1).add_(p.grad, alpha=1 - b1)
                v.mul_(b2).addcmul_(p.grad, p.grad, value=1 - b2)
                upd = (m / bc1) / ((v / bc2).sqrt_().add_(self.eps))
                p.sub_(upd * lr)
            p.grad = None

    def select(self, keep: torch.Tensor) -> None:
        for k in Gaussians.FIELDS:
            self.m[k], self.v[k] = self.m[k][keep], self.v[k][keep]

    def append(self, n: int) -> None:
        for k in Gaussians.FIELDS:
            for st in (self.m, self.v):
                st[k] = torch.cat([st[k], st[k].new_zeros((n, *st[k].shape[1:]))])

    def reset(self, key: str) -> None:
        self.m[key].zero_()
        self.v[key].zero_()

    def state_dict(self) -> dict[str, Any]:
        return {"m": self.m, "v": self.v, "step": self.step_count}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        self.m, self.v, self.step_count = d["m"], d["v"], int(d["step"])


def trainable(g: Gaussians) -> Gaussians:
    """Fresh leaf tensors of ``g`` that require grad: what the optimiser updates in place."""
    return g.detach().requires_grad_(True)
