"""3DGS adaptive density control as a strategy object, in the spirit of gsplat's
``DefaultStrategy``: :class:`DensityStrategy` holds the view-space gradient statistics
between densifications and, on its schedule, clones / splits / prunes under a cap on the
count and resets the opacities, keeping the optimiser's moments in step.

In a training step (what :func:`~.train.fit` does)::

    out = render(g, cam, ...)
    strategy.step_pre_backward(out)
    loss.backward()
    strategy.step_post_backward(out, cam)
    adam.step(g)
    g, stats = strategy.step_post_optimizer(g, adam, step, gen)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import torch

from texmorph.types import Camera

from ..errors import GaussianError
from ..model import Gaussians, quat_to_rotmat
from .optim import GaussianAdam, trainable

if TYPE_CHECKING:
    from ..rendering.frontend import RenderOutput

__all__ = ["DensifyConfig", "DensityStrategy"]


@dataclass(frozen=True)
class DensifyConfig:
    """The density control's schedule and thresholds (``FitConfig.densify``; 3DGS's names)."""

    densify_from: int = 300  # first step of adaptive density control
    densify_until: int = 1400  # no density control from this step on
    densify_every: int = 100  # clone / split / prune every this many steps
    grad_threshold: float = 2e-4  # mean view-space positional gradient (NDC units, as 3DGS) to densify
    percent_dense: float = 0.01  # clone if max scale <= this (x scene extent 1), else split
    max_gaussians: int = 40_000  # hard cap on the count
    prune_opacity: float = 0.005  # prune below this opacity
    prune_scale: float = 0.1  # prune Gaussians whose largest scale exceeds this (world units)
    opacity_reset_every: int = 0  # reset opacities to <= 0.01 every this many steps (0: never)

    def __post_init__(self) -> None:
        if self.max_gaussians < 1:
            raise GaussianError(f"DensifyConfig.max_gaussians must be >= 1, got {self.max_gaussians}")


@dataclass(eq=False)
class DensityStrategy:
    """3DGS adaptive density control (the :class:`DensifyConfig` fields of the same names): every
    ``densify_every`` steps in ``[densify_from, densify_until)`` clone small / split large
    Gaussians whose mean view-space positional gradient is >= ``grad_threshold``, then prune
    the transparent and the too large ones; every ``opacity_reset_every`` steps (0: never)
    before ``densify_until`` clamp the opacities to <= 0.01."""

    grad_threshold: float  # mean positional gradient (NDC units, as 3DGS) to densify
    percent_dense: float  # clone if the largest scale is <= this, else split
    max_gaussians: int  # hard cap on the count
    prune_opacity: float  # prune below this opacity
    prune_scale: float  # prune Gaussians whose largest scale exceeds this (world units)
    densify_from: int
    densify_until: int
    densify_every: int
    opacity_reset_every: int = 0
    grad_acc: torch.Tensor = field(default_factory=lambda: torch.zeros(0), repr=False)  # [N] summed gradient norms
    count: torch.Tensor = field(default_factory=lambda: torch.zeros(0), repr=False)  # [N] views that saw each one

    @classmethod
    def from_config(cls, cfg: DensifyConfig) -> DensityStrategy:
        return cls(**{f.name: getattr(cfg, f.name) for f in fields(cfg)})  # the fields of the same names

    def reset_state(self, n: int, device: torch.device | str = "cpu") -> None:
        """Zero the statistics for ``n`` Gaussians (at the start, and after each densification)."""
        self.grad_acc, self.count = torch.zeros(n, device=device), torch.zeros(n, device=device)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"grad_acc": self.grad_acc, "count": self.count}

    def load_state_dict(self, d: dict[str, Any]) -> None:
        missing = [k for k in ("grad_acc", "count") if k not in d]
        if missing:
            raise GaussianError(f"DensityStrategy state is missing {missing}; has {sorted(d)}")
        self.grad_acc, self.count = d["grad_acc"], d["count"]

    # --- the hooks of a training step ----------------------------------------------------
    def step_pre_backward(self, out: RenderOutput) -> None:
        """Keep the gradient of the projected centres, which the statistics are made of."""
        out.means2d.retain_grad()

    @torch.no_grad()
    def step_post_backward(self, out: RenderOutput, camera: Camera) -> None:
        """Add the view-space positional gradient norm of each Gaussian visible in ``out`` (rendered
        with ``camera``) to its statistics."""
        if out.means2d.grad is None:
            return
        # pixels -> NDC units, as the 3DGS threshold expects (gsplat's means2d: [1, N, 2])
        gr = out.means2d.grad.reshape(-1, 2).float() * torch.tensor(
            [camera.width / 2, camera.height / 2], device=self.grad_acc.device
        )
        vis = out.visible.to(self.grad_acc.dtype)  # as a factor: the same sums as a masked update, fewer operations
        self.grad_acc += gr.norm(dim=1) * vis
        self.count += vis

    def step_post_optimizer(
        self, g: Gaussians, adam: GaussianAdam, step: int, gen: torch.Generator
    ) -> tuple[Gaussians, dict[str, int]]:
        """After the optimiser's ``step``-th step (1-based): densify and prune, then reset the
        opacities, where the schedule says. Returns the Gaussians (new leaf tensors after a
        densification) and the densification's counts (empty if none ran)."""
        stats: dict[str, int] = {}
        if self.densify_from <= step < self.densify_until and step % self.densify_every == 0:
            g, stats = self.densify_and_prune(g, adam, gen)
        if self.opacity_reset_every and step % self.opacity_reset_every == 0 and step < self.densify_until:
            self.reset_opacities(g, adam)
        return g, stats

    # --- the operations --------------------------------------------------------------------
    @torch.no_grad()
    def densify_and_prune(
        self, g: Gaussians, adam: GaussianAdam, gen: torch.Generator
    ) -> tuple[Gaussians, dict[str, int]]:
        """Clone / split under ``max_gaussians`` (the largest gradients first), then prune;
        ``adam``'s moments follow and the statistics restart at zero. Returns the new Gaussians
        (leaf tensors) and the counts ``cloned``, ``split``, ``pruned`` and ``n``."""
        n0 = g.n
        if self.grad_acc.shape != (n0,) or self.count.shape != (n0,):
            raise GaussianError(
                f"DensityStrategy: statistics for {list(self.grad_acc.shape)} Gaussians, got {n0} "
                "(call reset_state after changing the Gaussians)"
            )
        avg = self.grad_acc / self.count.clamp_min(1)
        cand = avg >= self.grad_threshold
        smax = g.log_scales.exp().max(1).values
        budget = max(0, self.max_gaussians - n0)  # each clone or split adds one Gaussian
        ci = torch.nonzero(cand).squeeze(1)
        if ci.numel() > budget:
            ci = ci[torch.argsort(avg[ci], descending=True, stable=True)[:budget]]
        big = smax[ci] > self.percent_dense
        clone_i, split_i = ci[~big], ci[big]
        # clones: copies (3DGS); splits: two samples of N(mean, Sigma), scales / 1.6, original removed
        reps = split_i.repeat(2)
        s = g.log_scales[reps].exp()
        samples = torch.randn(reps.numel(), 3, generator=gen, dtype=g.dtype).to(g.device) * s
        new_means = (quat_to_rotmat(g.quats[reps]) @ samples[:, :, None])[:, :, 0] + g.means[reps]
        split_g = Gaussians(
            new_means, g.quats[reps], g.log_scales[reps] - math.log(1.6), g.logit_opacities[reps], g.sh[reps]
        )
        keep = torch.ones(n0, dtype=torch.bool, device=g.device)
        keep[split_i] = False
        g2 = Gaussians.cat([g.index(keep), g.index(clone_i), split_g])
        adam.select(keep)
        adam.append(clone_i.numel() + split_g.n)
        # prune
        op = torch.sigmoid(g2.logit_opacities)
        alive = (op >= self.prune_opacity) & (g2.log_scales.exp().max(1).values <= self.prune_scale)
        if not bool(alive.any()):  # never prune everything
            alive[torch.argmax(op)] = True
        g3 = g2.index(alive)
        adam.select(alive)
        self.reset_state(g3.n, self.grad_acc.device)
        stats = {
            "cloned": int(clone_i.numel()),
            "split": int(split_i.numel()),
            "pruned": int((~alive).sum()),
            "n": g3.n,
        }
        return trainable(g3), stats

    @torch.no_grad()
    def reset_opacities(self, g: Gaussians, adam: GaussianAdam) -> None:
        """Clamp the opacities to <= 0.01 in place (3DGS: floaters must earn theirs back) and
        zero their moments."""
        g.logit_opacities.clamp_(max=math.log(0.01 / 0.99))
        adam.reset("logit_opacities")
