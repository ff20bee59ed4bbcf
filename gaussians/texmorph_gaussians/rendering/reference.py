"""The slow, obviously correct twin of :func:`.rasterize.rasterize_fast`.

Dense: every pixel against every Gaussian (``[H*W, N]`` tensors), transmittance by a
plain cumulative product. Same semantics (see :mod:`.rasterize`); used by the tests to
check the fast path in value and gradient. Memory is ``O(H W N)``: tiny scenes only.
"""

from __future__ import annotations

import torch

from ..errors import GaussianError
from .rasterize import ALPHA_MAX, ALPHA_MIN, SIGMA_EXTENT, T_MIN, Projected, RasterOutput, check_raster_inputs

__all__ = ["rasterize_reference", "MAX_DENSE_ELEMENTS"]

MAX_DENSE_ELEMENTS = 60_000_000  # H * W * N above this is refused (several GB with autograd)


def rasterize_reference(
    proj: Projected, colors: torch.Tensor, opacities: torch.Tensor, background: torch.Tensor, width: int, height: int
) -> RasterOutput:
    """Dense compositing: ``colors`` ``[N, D]``, ``opacities`` ``[N]``, ``background`` ``[D]``."""
    n = check_raster_inputs(proj, colors, opacities, background, width, height)
    W, H = int(width), int(height)
    if H * W * n > MAX_DENSE_ELEMENTS:
        raise GaussianError(
            f"rasterize_reference: {H}x{W} pixels x {n} Gaussians = {H * W * n} elements "
            f"exceeds {MAX_DENSE_ELEMENTS}; the dense twin is for small scenes"
        )
    dt = colors.dtype
    order = torch.argsort(proj.depths.detach(), stable=True)  # front to back
    m = proj.means2d[order]
    con = proj.conics[order]
    op = opacities[order]
    ii, jj = torch.meshgrid(torch.arange(H, dtype=dt), torch.arange(W, dtype=dt), indexing="ij")
    px = (jj.reshape(-1) + 0.5)[:, None]  # [HW, 1]
    py = (ii.reshape(-1) + 0.5)[:, None]
    dx = px - m[None, :, 0]  # [HW, N]
    dy = py - m[None, :, 1]
    d2 = con[None, :, 0] * dx**2 + 2 * con[None, :, 1] * dx * dy + con[None, :, 2] * dy**2
    alpha = torch.clamp(op[None, :] * torch.exp(-0.5 * d2), max=ALPHA_MAX)
    drawn = proj.valid[order][None, :] & (d2 <= SIGMA_EXTENT**2) & (alpha >= ALPHA_MIN)
    alpha = torch.where(drawn, alpha, torch.zeros_like(alpha))
    # a pixel stops before the Gaussian that would take its transmittance below T_MIN
    t_after = torch.cumprod(1 - alpha, dim=1)
    alpha = torch.where(t_after.detach() < T_MIN, torch.zeros_like(alpha), alpha)
    t_before = torch.cumprod(torch.cat([torch.ones_like(alpha[:, :1]), 1 - alpha[:, :-1]], 1), dim=1)
    w = alpha * t_before  # [HW, N]
    t_final = torch.prod(1 - alpha, dim=1)  # [HW]
    rgb = w @ colors[order] + t_final[:, None] * background[None, :]
    acc = 1 - t_final
    depth = (w @ proj.depths[order].to(dt)) / acc.clamp_min(1e-10)
    n_pairs = int((alpha > 0).sum())
    D = colors.shape[1]
    touched = torch.zeros(n, dtype=torch.bool)
    touched[order] = drawn.any(0)
    return RasterOutput(
        rgb.reshape(H, W, D), acc.reshape(H, W), depth.reshape(H, W), n_pairs, int(drawn.sum()), touched
    )
