"""Image losses and metrics used by the fitter: L1, SSIM (Gaussian window), PSNR.

:func:`ssim` is written in PyTorch (any device, autograd); :func:`fused_ssim` is the same
value and gradient in one compiled pass on the CPU (:mod:`.fused`), what a fit's step uses
there (its twin test: tests/gaussians/test_fit_fused.py)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from texmorph.imageops import psnr_from_mse

from ..errors import GaussianError

__all__ = ["ssim", "fused_ssim", "psnr", "gaussian_window"]


def gaussian_window(size: int = 11, sigma: float = 1.5, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Normalised 1D Gaussian ``[size]`` (the SSIM window of Wang et al. and of 3DGS)."""
    x = torch.arange(size, dtype=dtype) - (size - 1) / 2
    w = torch.exp(-(x**2) / (2 * sigma**2))
    return w / w.sum()


def ssim(a: torch.Tensor, b: torch.Tensor, window: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """Mean SSIM of images ``a``, ``b`` ``[H, W, C]`` in [0, 1] (separable Gaussian window,
    zero padding as in 3DGS's ``ssim``; C1 = 0.01^2, C2 = 0.03^2)."""
    if a.shape != b.shape or a.ndim != 3:
        raise GaussianError(
            f"ssim: need two [H, W, C] images of the same shape, got {list(a.shape)} and {list(b.shape)}"
        )
    C = a.shape[2]
    g = gaussian_window(window, sigma, a.dtype).to(a.device)
    k = 5 * C  # the five blurred maps of every channel in one grouped convolution
    kx = g.reshape(1, 1, 1, -1).expand(k, 1, 1, window)
    ky = g.reshape(1, 1, -1, 1).expand(k, 1, window, 1)
    p = window // 2
    x, y = a.permute(2, 0, 1), b.permute(2, 0, 1)
    maps = torch.cat([x, y, x * x, y * y, x * y], 0)[None]
    maps = F.conv2d(F.conv2d(maps, kx, padding=(0, p), groups=k), ky, padding=(p, 0), groups=k)[0]
    mu_x, mu_y, exx, eyy, exy = maps.split(C, 0)
    sxx, syy, sxy = exx - mu_x**2, eyy - mu_y**2, exy - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    m = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x**2 + mu_y**2 + c1) * (sxx + syy + c2))
    return m.mean()


class _FusedSSIM(torch.autograd.Function):
    """Mean SSIM (:func:`ssim`'s) with its gradient in the first image, both from :mod:`.fused`."""

    @staticmethod
    def forward(ctx, a, b, window, sigma):
        from . import fused

        x = a.detach().permute(2, 0, 1).double().contiguous().numpy()  # planes [C, H, W]
        y = b.detach().permute(2, 0, 1).double().contiguous().numpy()
        g = gaussian_window(window, sigma, torch.float64).numpy()
        partials = np.empty((3 * x.shape[0], *x.shape[1:]))
        value = fused.ssim_kernel(x, y, g, 0.01**2, 0.03**2, partials)
        ctx.saved = (x, y, g, partials)
        ctx.dtype = a.dtype
        return torch.tensor(value, dtype=a.dtype)

    @staticmethod
    def backward(ctx, grad):
        from . import fused

        x, y, g, partials = ctx.saved
        out = np.empty_like(x)
        fused.ssim_grad_kernel(x, y, g, partials, float(grad) / x.size, out)
        return torch.from_numpy(out).permute(1, 2, 0).to(ctx.dtype), None, None, None


def fused_ssim(a: torch.Tensor, b: torch.Tensor, window: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """:func:`ssim` of CPU images ``a``, ``b`` ``[H, W, C]``, differentiable in ``a`` only (``b`` is
    the target), computed in float64 by one compiled pass and its hand-written backward.

    >>> a, b = torch.rand(16, 16, 3), torch.rand(16, 16, 3)
    >>> bool(torch.isclose(fused_ssim(a, b), ssim(a, b), atol=1e-6))
    True
    """
    if a.shape != b.shape or a.ndim != 3:
        raise GaussianError(
            f"fused_ssim: need two [H, W, C] images of the same shape, got {list(a.shape)} and {list(b.shape)}"
        )
    if a.device.type != "cpu" or b.device.type != "cpu":
        raise GaussianError(f"fused_ssim runs on the CPU; the images are on {a.device} and {b.device} (use ssim)")
    if b.requires_grad:
        raise GaussianError("fused_ssim: differentiable in the first image only; the second requires grad (use ssim)")
    return _FusedSSIM.apply(a, b, int(window), float(sigma))


def psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    """PSNR in dB for images in [0, 1]: ``-10 log10(mean((a - b)^2))``, capped at 100 (texmorph.imageops)."""
    return psnr_from_mse(float(torch.mean((a.detach().double() - b.detach().double()) ** 2)))
