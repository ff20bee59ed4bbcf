"""The compiled parts of a fit's step: SSIM with its gradient, and the Adam update.

What the rasterizer's :mod:`~texmorph_gaussians.rendering.fused` is to the projection, this is
to the loss and the optimiser: each is one compiled pass (numba, ``cache=True``, the GIL
released) instead of tens of PyTorch operations, with the PyTorch code it replaces kept as its
readable twin and a test comparing the two (:func:`.losses.ssim` through autograd;
:meth:`.optim.GaussianAdam.step_reference`).

* :func:`ssim_kernel` / :func:`ssim_grad_kernel`: the mean SSIM of :func:`.losses.ssim` (a
  separable Gaussian window with zero padding, C1 = 0.01^2, C2 = 0.03^2) in float64, and its
  gradient in the first image. At 128 x 128 x 3 the grouped ``conv2d`` of the twin and its
  backward took about 10 ms of a step (2000 steps: 20 s of a fit); this takes about 3.
* :func:`adam_kernel`: one Adam update of a flat parameter in place, in float32 as the twin.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["ssim_kernel", "ssim_grad_kernel", "adam_kernel"]


#: the blurs may reassociate and contract (FMA) their sums: vectorised, several times faster; the
#: result is the same for a machine (the compiled code is), within rounding of the twin's
_SUMS = {"reassoc", "contract"}


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=_SUMS)
def _blur(src, g, tmp, dst):  # pragma: no cover - compiled
    """``dst = G_h * (G_w * src)`` for planes ``src`` ``[K, H, W]`` with the 1D window ``g`` (odd
    length, zero padding), through ``tmp`` of the same shape: along a row through a zero-padded
    copy of it, then down the columns a row at a time (both vectorised)."""
    K, H, W = src.shape
    n = g.shape[0]
    r = n // 2
    pad = np.zeros(W + 2 * r)
    for m in range(K):
        for i in range(H):
            pad[r : r + W] = src[m, i]
            for j in range(W):
                acc = 0.0
                for k in range(n):
                    acc += g[k] * pad[j + k]
                tmp[m, i, j] = acc
        for i in range(H):
            d = dst[m, i]
            d[:] = 0.0
            for k in range(max(-r, -i), min(r, H - 1 - i) + 1):
                w = g[k + r]
                t = tmp[m, i + k]
                for j in range(W):
                    d[j] += w * t[j]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def ssim_kernel(x, y, g, c1, c2, partials):  # pragma: no cover - compiled
    """Mean SSIM of image planes ``x``, ``y`` ``[C, H, W]`` (float64) with the window ``g``;
    writes the derivatives of the SSIM map in the blurred moments, ``partials``
    ``[3 C, H, W]``: in ``mu_x``, ``E[x^2]`` and ``E[xy]`` (what :func:`ssim_grad_kernel` blurs
    back)."""
    C, H, W = x.shape
    maps = np.empty((5 * C, H, W))
    for c in range(C):
        for i in range(H):
            for j in range(W):
                u, w = x[c, i, j], y[c, i, j]
                maps[c, i, j], maps[C + c, i, j], maps[2 * C + c, i, j] = u, w, u * u
                maps[3 * C + c, i, j], maps[4 * C + c, i, j] = w * w, u * w
    bl = np.empty_like(maps)
    _blur(maps, g, np.empty_like(maps), bl)
    total = 0.0
    for c in range(C):
        for i in range(H):
            for j in range(W):
                mx, my = bl[c, i, j], bl[C + c, i, j]
                sxx = bl[2 * C + c, i, j] - mx * mx
                syy = bl[3 * C + c, i, j] - my * my
                sxy = bl[4 * C + c, i, j] - mx * my
                a1, a2 = 2.0 * mx * my + c1, 2.0 * sxy + c2
                b1, b2 = mx * mx + my * my + c1, sxx + syy + c2
                den = b1 * b2
                s = a1 * a2 / den
                total += s
                # S = a1 a2 / (b1 b2): through a1, a2 (-2 my via sxy), b1 and b2 (-2 mx via sxx)
                partials[c, i, j] = 2.0 * my * (a2 - a1) / den + 2.0 * mx * s * (1.0 / b2 - 1.0 / b1)
                partials[C + c, i, j] = -s / b2
                partials[2 * C + c, i, j] = 2.0 * a1 / den
    return total / (H * W * C)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def ssim_grad_kernel(x, y, g, partials, scale, out):  # pragma: no cover - compiled
    """``out`` ``[C, H, W]`` = ``scale`` x d(mean SSIM)/dx from :func:`ssim_kernel`'s
    ``partials`` (``scale``: the incoming gradient over C H W). A zero-padded blur with a
    symmetric window is its own adjoint, so the moments' derivatives are blurred back with
    the same window, then ``dx = G dmu + 2 x G dE[x^2] + y G dE[xy]``."""
    C, H, W = x.shape
    back = np.empty_like(partials)
    _blur(partials, g, np.empty_like(partials), back)
    for c in range(C):
        for i in range(H):
            for j in range(W):
                out[c, i, j] = scale * (
                    back[c, i, j] + 2.0 * x[c, i, j] * back[C + c, i, j] + y[c, i, j] * back[2 * C + c, i, j]
                )


@numba.njit(cache=True, nogil=True, error_model="numpy")
def adam_kernel(p, grad, m, v, lr, b1, b2, bc1, bc2, eps):  # pragma: no cover - compiled
    """One Adam step in place on flat float32 arrays ``p``, ``grad``, ``m``, ``v`` ``[L]`` with the
    learning rates ``lr`` ``[P]`` repeating along them (``lr[k % P]``: ``[1]`` for one rate, a
    row's pattern for SH): ``m = b1 m + (1 - b1) g``, ``v = b2 v + (1 - b2) g^2``,
    ``p -= lr (m / bc1) / (sqrt(v / bc2) + eps)``."""
    P = lr.shape[0]
    f1, f2 = np.float32(1.0 - b1), np.float32(1.0 - b2)
    b1f, b2f, bc1f, bc2f, epsf = np.float32(b1), np.float32(b2), np.float32(bc1), np.float32(bc2), np.float32(eps)
    for k in range(p.shape[0]):
        gk = grad[k]
        mk = m[k] * b1f + f1 * gk
        vk = v[k] * b2f + f2 * gk * gk
        m[k], v[k] = mk, vk
        p[k] -= lr[k % P] * ((mk / bc1f) / (np.sqrt(vk / bc2f) + epsf))
